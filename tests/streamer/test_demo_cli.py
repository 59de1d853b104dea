"""``ductpaint demo``: the README's first command, end to end, and its refusals of bad input."""

from __future__ import annotations

import json

import pytest

from streamer.cli import main
from streamer.runrecord import read_journal
from tests.streamer.conftest import free_port


def test_demo_until_with_a_script(tmp_path, capsys):
    script = tmp_path / "s.txt"
    script.write_text("3 speed 60\n")
    can_log = tmp_path / "copy.log"
    rc = main(["demo", "--json", "--until", "5", "--script", str(script), "--run-dir", str(tmp_path / "runs"),
               "--can-log", str(can_log), "--listen", f"tcp/127.0.0.1:{free_port()}"])
    out = capsys.readouterr().out.strip().splitlines()
    assert rc == 0 and len(out) == 1
    s = json.loads(out[0])
    assert s["ok"] and s["state"] == "stopped" and 5.0 <= s["plan_time_s"] < 7.0
    assert s["limit_violations"] == 0 and s["faults"] == []
    run = tmp_path / "runs"
    (folder,) = [p for p in run.iterdir() if p.is_dir()]
    for name in ("events.jsonl", "state.jsonl", "can.log", "journal.jsonl", "summary.json", "plan"):
        assert (folder / name).exists(), name
    assert can_log.read_bytes() == (folder / "can.log").read_bytes()
    journal = read_journal(folder / "journal.jsonl")
    assert journal[0]["kind"] == "job" and journal[-1]["kind"] == "end"
    events = [json.loads(x) for x in (folder / "events.jsonl").read_text().splitlines()]
    assert any(e["kind"] == "speed" and e["percent"] == 60.0 for e in events)


@pytest.mark.parametrize("argv, message", [
    (["--until", "-1"], "--until -1: must be a positive number"),
    (["--listen", "tcp/0.0.0.0:7447"], "listens on loopback only"),
    (["--script", "/nonexistent/script.txt"], "cannot read the script"),
    (["--cell", "/nonexistent/cell.yaml"], "/nonexistent/cell.yaml"),
])
def test_demo_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, message):
    rc = main(["demo", "--run-dir", str(tmp_path), *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and message in err[0], err
    assert not any(tmp_path.iterdir())  # nothing started, nothing written
