"""The top-level error handling of ``ductpaint``: refusals one line, exit 2; bugs keep their traceback."""

from __future__ import annotations

import errno

import pytest

from ductpaint import cli
from ductpaint.cli import check


def _main_with(monkeypatch, exc: BaseException, *argv: str) -> int:
    def boom(args):
        raise exc

    monkeypatch.setattr(check, "run", boom)  # read by check.add_parser when main builds the parser
    return cli.main(["check", "--cell", "x.yaml", *argv])


@pytest.mark.parametrize(("exc", "line"), [
    (OSError(errno.ENOSPC, "No space left on device"), "ductpaint: cannot write: No space left on device"),
    (PermissionError(errno.EACCES, "Permission denied", "/var/x"), "ductpaint: /var/x: Permission denied"),
    (OSError(errno.ENAMETOOLONG, "File name too long", "/a" * 2000), "the path is too long"),
])
def test_os_errors_are_one_line(monkeypatch, capsys, exc, line):
    assert _main_with(monkeypatch, exc) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and line in err and "Traceback" not in err


def test_a_bug_keeps_its_traceback(monkeypatch):
    with pytest.raises(ZeroDivisionError):
        _main_with(monkeypatch, ZeroDivisionError("a bug"))
    with pytest.raises(OSError, match="connection reset"):  # an OSError about no file: not hidden either
        _main_with(monkeypatch, ConnectionResetError(errno.ECONNRESET, "connection reset"))


def test_debug_prints_the_traceback_of_a_refusal(monkeypatch, capsys):
    assert _main_with(monkeypatch, OSError(errno.ENOSPC, "No space left on device"), "--debug") == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and err.strip().splitlines()[-1] == "ductpaint: cannot write: No space left on device"
