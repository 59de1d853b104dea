"""Every path the command line takes, given something that is not what it names: a 3 000-character path, a
folder, a FIFO (never waited on), a non-UTF-8 file, a missing file. One line on stderr, exit status 2, no
traceback, and the command never blocks."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.fuzz.damage import ROOT
from tests.fuzz.test_loaders import EXIT_REFUSED, ductpaint

pytestmark = pytest.mark.slow  # about 60 subprocesses

CELL = str(ROOT / "config" / "cell.yaml")
DUCT = str(ROOT / "config" / "duct-s.yaml")

# (label, arguments with {} where the damaged path goes)
COMMANDS = [
    ("check --cell", ["check", "--cell", "{}"]),
    ("check PLAN", ["check", "{}", "--cell", CELL]),
    ("demo --plan", ["demo", "--plan", "{}", "--no-zenoh", "--until", "1"]),
    ("demo --script", ["demo", "--script", "{}", "--no-zenoh", "--until", "1"]),
    ("demo --cell", ["demo", "--cell", "{}", "--no-zenoh", "--until", "1"]),
    ("plan --duct", ["plan", "--duct", "{}", "--cell", CELL, "-o", "{out}", "--tasks-only"]),
    ("plan --process", ["plan", "--duct", DUCT, "--process", "{}", "--cell", CELL, "-o", "{out}", "--tasks-only"]),
    ("plan --cell", ["plan", "--duct", DUCT, "--cell", "{}", "-o", "{out}", "--tasks-only"]),
    ("run --plan", ["run", "--cell", CELL, "--sim", "--plan", "{}"]),
    ("run --cell", ["run", "--cell", "{}", "--sim"]),
    ("cmd --credentials", ["cmd", "status", "--cell", CELL, "--credentials", "{}"]),
    ("cmd --cell", ["cmd", "status", "--cell", "{}"]),
    ("view PLAN", ["view", "{}", "--port", "0"]),
    ("hmi --credentials", ["hmi", "--cell", CELL, "--credentials", "{}", "--listen", "127.0.0.1:0"]),
    ("hmi --cell", ["hmi", "--cell", "{}", "--listen", "127.0.0.1:0"]),
]


def _bad(kind: str, tmp_path: Path) -> Path:
    if kind == "long":
        return tmp_path / ("a" * 3000)
    if kind == "folder":
        (tmp_path / "folder").mkdir()
        return tmp_path / "folder"
    if kind == "fifo":
        os.mkfifo(tmp_path / "fifo")
        return tmp_path / "fifo"
    if kind == "non-utf8":
        (tmp_path / "bin").write_bytes(b"name: \xff\xfe\n")
        return tmp_path / "bin"
    return tmp_path / "missing"


@pytest.mark.parametrize("kind", ["long", "folder", "fifo", "non-utf8", "missing"])
@pytest.mark.parametrize(("label", "args"), COMMANDS, ids=[c[0] for c in COMMANDS])
def test_a_bad_path_is_one_line(label, args, kind, tmp_path):
    bad = _bad(kind, tmp_path)
    argv = [a.replace("{}", str(bad)).replace("{out}", str(tmp_path / "out")) for a in args]
    r = ductpaint(*argv, timeout=60)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == EXIT_REFUSED, f"{label} {kind}: {r.returncode}: {r.stderr[-2000:]}"
    if label == "run --plan" and kind == "folder":
        # run checks only that the folder exists before it starts the service (its start-up notes come
        # first); the service then refuses the plan in one line
        lines = lines[-1:]
    assert len(lines) == 1 and lines[0].startswith("ductpaint: "), f"{label} {kind}: {r.stderr[-2000:]}"
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("args", [["plan", "--duct", DUCT, "--cell", CELL, "-o", "{}", "--tasks-only"]])
def test_an_output_path_too_long_is_one_line(args, tmp_path):
    argv = [a.replace("{}", str(tmp_path / ("o" * 3000))) for a in args]
    r = ductpaint(*argv)
    assert r.returncode == EXIT_REFUSED and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "the path is too long" in r.stderr
