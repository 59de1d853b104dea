"""Bad input to ``ductpaint cmd``, ``monitor``, ``run`` and ``report``: one clear line on stderr, exit status 2,
nothing sent (these fail before any session is opened; nothing listens on the cell's port)."""

from __future__ import annotations

import pytest
from svc_harness import Cell

from ductpaint.cli import main


@pytest.fixture
def cell(tmp_path):
    return Cell(tmp_path)


def _run(capsys, argv):
    rc = main(argv)
    err = capsys.readouterr().err
    return rc, err


@pytest.mark.parametrize(("argv", "message"), [
    (["cmd", "paint"], "unknown verb 'paint'"),
    (["cmd", "load"], "needs a plan folder"),
    (["cmd", "speed"], "needs a percentage"),
    (["cmd", "speed", "fast"], "'fast' is not a number"),
    (["cmd", "speed", "5"], "5 is outside 10-120 %"),
    (["cmd", "speed", "nan"], "outside 10-120 %"),
    (["cmd", "start", "now"], "takes no argument"),
    (["cmd", "status", "--timeout", "0"], "--timeout 0: must be a positive number"),
    (["monitor", "--duration", "-1"], "--duration -1: must be a positive number"),
    (["monitor", "--once", "--timeout", "0"], "--timeout 0: must be a positive number"),
])
def test_bad_arguments(cell, capsys, argv, message):
    rc, err = _run(capsys, [*argv, "--cell", str(cell.cell_file)])
    assert rc == 2 and message in err and err.count("\n") == 1 and "Traceback" not in err


def test_load_of_a_folder_without_a_plan(cell, capsys, tmp_path):
    rc, err = _run(capsys, ["cmd", "load", str(tmp_path), "--cell", str(cell.cell_file)])
    assert rc == 2 and "not a plan folder (no manifest.yaml)" in err


def test_credentials_readable_by_others_are_refused(cell, capsys):
    f = cell.cred["operator"]
    f.chmod(0o644)
    rc, err = _run(capsys, ["cmd", "status", "--cell", str(cell.cell_file), "--credentials", str(f)])
    assert rc == 2 and "readable by others (mode 0644)" in err and f"chmod 600 {f}" in err


@pytest.mark.parametrize("text", ["operator\n", ":pw\n", "operator:\n", "a:b\nc:d\n", ""])
def test_malformed_credentials(cell, capsys, tmp_path, text):
    f = tmp_path / "bad.cred"
    f.write_text(text)
    f.chmod(0o600)
    rc, err = _run(capsys, ["cmd", "status", "--cell", str(cell.cell_file), "--credentials", str(f)])
    assert rc == 2 and "expected one line 'user:password'" in err


def test_missing_credentials_file(cell, capsys, tmp_path):
    rc, err = _run(capsys, ["cmd", "status", "--cell", str(cell.cell_file), "--credentials",
                            str(tmp_path / "nope")])
    assert rc == 2 and "does not exist" in err


def test_bad_cell_file(capsys, tmp_path):
    rc, err = _run(capsys, ["cmd", "status", "--cell", str(tmp_path / "missing.yaml")])
    assert rc == 2 and "missing.yaml: cannot read" in err


def test_run_with_a_plan_folder_that_does_not_exist(cell, capsys, tmp_path):
    rc, err = _run(capsys, ["run", "--cell", str(cell.cell_file), "--sim", "--plan", str(tmp_path / "nope")])
    assert rc == 2 and "no such plan folder" in err


def test_report_of_a_record_without_states(capsys, tmp_path):
    (tmp_path / "state.jsonl").write_text('{"t": 0}\n')
    (tmp_path / "events.jsonl").write_text("")
    rc, err = _run(capsys, ["report", str(tmp_path)])
    assert rc == 2 and "fewer than 2 state records" in err
