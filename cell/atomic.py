"""The project's one atomic file writer: the whole file or the old one, never a mix, after a crash at any instant.

``write_atomic`` writes ``<name>.tmp`` beside the file, fsyncs it, renames it over the file and fsyncs the
folder (so the rename itself survives a power cut). If anything fails on the way (a full disk, a folder
that went away) the ``.tmp`` is removed and the error is raised: the file keeps its old content.
A process killed mid-write (SIGKILL) may leave a ``.tmp`` behind; the next write of that file replaces it.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

TMP_SUFFIX = ".tmp"


def tmp_path(path: Path) -> Path:
    return path.with_name(path.name + TMP_SUFFIX)


def fsync_dir(folder: str | Path) -> None:
    """Make the entries of ``folder`` (files created, renamed or removed) durable."""
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_atomic(path: str | Path, data: bytes) -> None:
    """Replace ``path`` by ``data`` atomically and durably (see the module docstring)."""
    path = Path(path)
    tmp = tmp_path(path)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o666)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    fsync_dir(path.parent)
