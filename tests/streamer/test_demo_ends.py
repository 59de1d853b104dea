"""``ductpaint demo --script`` always ends: at ``--until``, at done, or when the script leaves the job held
(a pause never resumed), whatever the script says; a step beyond the demo's horizon is listed as not run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ductpaint.cell import load_cell
from ductpaint.cli import demo, main
from ductpaint.plans.planwrite import save_plan
from ductpaint.plans.synthetic import synthetic_plan

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def plan12(tmp_path_factory):
    cell = load_cell(ROOT / "config" / "cell.yaml")
    return str(save_plan(synthetic_plan(cell, duration_s=12.0, rings=2), tmp_path_factory.mktemp("p") / "plan"))


def _demo(tmp_path, capsys, plan, script, *more):
    f = tmp_path / "script.txt"
    f.write_text(script)
    rc = main(["demo", "--json", "--no-zenoh", "--script", str(f), "--run-dir", str(tmp_path / "runs"),
               "--plan", plan, *more])
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1
    return rc, json.loads(out[0])


def test_a_step_beyond_until_does_not_keep_the_demo_waiting(tmp_path, capsys, plan12):
    rc, s = _demo(tmp_path, capsys, plan12, "2 speed 60\n500 pause\n", "--until", "4")
    assert rc == 0 and s["state"] == "stopped" and 4.0 <= s["plan_time_s"] < 6.0
    assert s["script_steps_not_run"] == ["500 pause"]
    assert s["job_s"] < 100  # ended at the stop, not at the step's time


def test_a_pause_never_resumed_ends_the_demo(tmp_path, capsys, plan12):
    rc, s = _demo(tmp_path, capsys, plan12, "2 pause\n")
    assert rc == 1 and s["state"] == "paused" and not s["ok"]  # the job did not finish: exit 1
    assert s["script_steps_not_run"] == [] and s["job_s"] < 30


def test_a_step_beyond_the_horizon_is_not_waited_for(tmp_path, capsys, plan12, monkeypatch):
    monkeypatch.setattr(demo, "horizon_s", lambda plan: 8.0)  # the horizon as such is 12 × plan + 60 s
    rc, s = _demo(tmp_path, capsys, plan12, "2 pause\n1000 resume\n")
    assert rc == 1 and s["state"] == "paused" and s["script_steps_not_run"] == ["1000 resume"]
    assert s["job_s"] == pytest.approx(8.0, abs=0.01)


def test_stopped_by_the_script_waits_for_its_retract(tmp_path, capsys, plan12):
    _, s = _demo(tmp_path, capsys, plan12, "3 stop\n6 retract\n")
    assert s["script_steps_not_run"] == [] and s["state"] in ("stopped", "idle", "done")
    events = [json.loads(x) for x in next((tmp_path / "runs").iterdir()).joinpath("events.jsonl").open()]
    assert any(e.get("kind") == "state" and e.get("state") == "retracting" for e in events)
