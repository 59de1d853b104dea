"""``ductpaint cmd`` finds the local service's cell file as the service was started: ``--cell``, else
``$DUCTPAINT_CELL``, else /etc/ductpaint/cell.yaml, else ./config/cell.yaml with a note on stderr."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from ductpaint.cli import cmd, main

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def checkout(tmp_path, monkeypatch):
    """A working directory with config/cell.yaml, no $DUCTPAINT_CELL and no installed cell file."""
    shutil.copytree(ROOT / "config", tmp_path / "config")
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv(cmd.CELL_ENV, raising=False)
    monkeypatch.setattr(cmd, "DEFAULT_CELL", str(tmp_path / "etc-ductpaint-cell.yaml"))
    return tmp_path


def test_the_order_of_the_lookup(checkout, monkeypatch, capsys):
    assert cmd.cell_path("given.yaml") == "given.yaml"
    assert cmd.cell_path(None) == str(Path("config") / "cell.yaml")
    assert "note: no --cell" in capsys.readouterr().err
    installed = Path(cmd.DEFAULT_CELL)
    installed.write_text("x")
    assert cmd.cell_path(None) == str(installed)
    monkeypatch.setenv(cmd.CELL_ENV, "from-env.yaml")
    assert cmd.cell_path(None) == "from-env.yaml"
    assert cmd.cell_path("given.yaml") == "given.yaml"
    assert capsys.readouterr().err == ""  # only the guess is noted


def test_cmd_without_cell_uses_the_checkouts_cell_and_says_so(checkout, capsys):
    # the reference cell's port is free in the test (nothing listens): the command reaches the connection
    # stage with the checkout's cell (exit 3, no service) instead of failing on /etc/ductpaint/cell.yaml
    rc = main(["cmd", "status", "--timeout", "2", "--connect", "tcp/127.0.0.1:9"])
    err = capsys.readouterr().err
    assert rc == 3, err
    assert "using config/cell.yaml" in err and "Traceback" not in err


def test_no_cell_anywhere_is_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv(cmd.CELL_ENV, raising=False)
    monkeypatch.setattr(cmd, "DEFAULT_CELL", str(tmp_path / "none.yaml"))
    rc = main(["cmd", "status"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "pass --cell CELL or set $DUCTPAINT_CELL" in err
