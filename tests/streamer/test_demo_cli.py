"""``ductpaint demo``: the README's first command, end to end, and its refusals of bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ductpaint.cell import load_cell
from ductpaint.cli import main
from ductpaint.cli.report import VIRTUAL_TIME_NOTE
from ductpaint.plans.planwrite import save_plan
from ductpaint.plans.synthetic import synthetic_plan
from ductpaint.service.runrecord import read_journal
from tests.streamer.conftest import free_port

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def short_plan(tmp_path_factory):
    cell = load_cell(ROOT / "config" / "cell.yaml")
    return str(save_plan(synthetic_plan(cell, duration_s=12.0, rings=2), tmp_path_factory.mktemp("p") / "plan"))


def test_demo_plans_the_reference_duct_once_and_runs_it(tmp_path, capsys):
    runs = tmp_path / "runs"
    argv = ["demo", "--json", "--until", "3", "--run-dir", str(runs), "--listen", f"tcp/127.0.0.1:{free_port()}"]
    assert main(argv) == 0
    first = json.loads(capsys.readouterr().out)
    assert first["ok"] and first["plan"] == "reference" and first["rings_planned"] > 30
    manifest = (runs / "reference-plan" / "manifest.yaml").stat().st_mtime_ns
    assert main(argv) == 0  # the second run takes the cached plan
    assert json.loads(capsys.readouterr().out)["plan"] == "reference"
    assert (runs / "reference-plan" / "manifest.yaml").stat().st_mtime_ns == manifest


def test_demo_until_with_a_script(tmp_path, capsys, short_plan):
    script = tmp_path / "s.txt"
    script.write_text("3 speed 60\n")
    can_log = tmp_path / "copy.log"
    rc = main(["demo", "--json", "--until", "5", "--script", str(script), "--run-dir", str(tmp_path / "runs"),
               "--can-log", str(can_log), "--listen", f"tcp/127.0.0.1:{free_port()}", "--plan", short_plan])
    out = capsys.readouterr().out.strip().splitlines()
    assert rc == 0 and len(out) == 1
    s = json.loads(out[0])
    assert s["ok"] and s["state"] == "stopped" and 5.0 <= s["plan_time_s"] < 7.0
    assert s["limit_violations"] == 0 and s["faults"] == []
    run = tmp_path / "runs"
    (folder,) = [p for p in run.iterdir() if p.is_dir()]  # a given plan is not cached
    for name in ("events.jsonl", "state.jsonl", "can.log", "journal.jsonl", "summary.json"):
        assert (folder / name).exists(), name
    assert can_log.read_bytes() == (folder / "can.log").read_bytes()
    journal = read_journal(folder / "journal.jsonl")
    assert journal[0]["kind"] == "job" and journal[-1]["kind"] == "end"
    events = [json.loads(x) for x in (folder / "events.jsonl").read_text().splitlines()]
    assert any(e["kind"] == "speed" and e["percent"] == 60.0 for e in events)

    # the report of that virtual-time run says in words why it has no cycle times
    assert main(["report", str(folder), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["figures"]["cycle_ms"] == {"virtual_time": True, "note": VIRTUAL_TIME_NOTE}
    assert "cycle_times.png" not in [Path(f).name for f in rep["files"]]
    assert main(["report", str(folder), "--out", str(tmp_path / "printed")]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert f"cycle_ms: not measured: {VIRTUAL_TIME_NOTE}" in printed
    assert VIRTUAL_TIME_NOTE.startswith("the run was in virtual time") and "only in real time" in VIRTUAL_TIME_NOTE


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


def test_demo_with_its_zenoh_endpoint_taken(tmp_path, capsys, short_plan):
    import json as _json

    import zenoh

    port = free_port()
    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", _json.dumps([f"tcp/127.0.0.1:{port}"]))
    other = zenoh.open(conf)
    try:
        rc = main(["demo", "--until", "1", "--run-dir", str(tmp_path), "--listen", f"tcp/127.0.0.1:{port}",
                   "--plan", short_plan])
    finally:
        other.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "cannot open the Zenoh session" in err[0] and str(port) in err[0]
