"""Jobs driven through a real Zenoh client on loopback against the simulated cell."""

from __future__ import annotations

import json

from ductpaint.service.runrecord import completed_rings, read_journal
from ductpaint.service.zenoh_io import MAX_PAYLOAD


def _load_enable(live, short_plan) -> None:
    folder, _ = short_plan
    r = live.client.cmd("load", {"plan": str(folder)})
    assert r == {"ok": True, "state": "idle", "error": None}
    r = live.client.cmd("enable")
    assert r["ok"], r
    live.client.wait(lambda s: s["state"] == "ready", 20, "ready")


def test_whole_short_job(live, short_plan):
    assert live.client.alive() == [f"{live.rig.cell.zenoh.prefix}/alive"]
    _load_enable(live, short_plan)
    assert live.client.cmd("start")["ok"]
    s = live.client.wait(lambda s: s["state"] == "done", 60, "done")
    assert s["progress"] == 1.0 and s["plan"] == "short"
    for key in ("plan_time_s", "ring", "pass", "speed_percent", "q_cmd", "q_act", "following_error_max", "gun",
                "cycle", "faults"):
        assert key in s
    summary = live.close()
    assert summary["rings_painted"] == 2 and summary["limit_violations"] == 0 and not summary["faults"]
    kinds = [e["kind"] for e in live.client.events]
    assert kinds.count("ring_done") == 2
    # every event once, in order, the same on Zenoh as in the run record
    recorded = [json.loads(line) for line in (live.record.folder / "events.jsonl").read_text().splitlines()]
    assert live.client.events == recorded
    assert completed_rings(read_journal(live.record.folder / "journal.jsonl")) == [0, 1]


def test_pause_mid_ring_and_resume(live, short_plan):
    _load_enable(live, short_plan)
    _, plan = short_plan
    ring0 = plan.rings[0]
    assert live.client.cmd("start")["ok"]
    # pause as soon as ring 0 has started (its reliable event; the ring lasts seconds of plan time)
    live.client.wait_event(lambda e: e["kind"] == "ring_start" and e["ring"] == ring0.ring, 60, "ring 0 started")
    r = live.client.cmd("pause")
    assert r["ok"] and r["state"] == "pausing", r
    s = live.client.wait(lambda s: s["state"] == "paused", 30, "paused")
    assert ring0.t_start < s["plan_time_s"] < ring0.t_end and s["gun"]["on"] is False
    assert live.client.cmd("resume")["ok"]
    live.client.wait(lambda s: s["state"] == "done", 60, "done")
    summary = live.close()
    assert summary["rings_incomplete"] == 1 and summary["rings_painted"] == 1
    inc = [e for e in live.client.events if e["kind"] == "ring_done" and not e["complete"]]
    assert inc and inc[0]["ring"] == ring0.ring


def test_stop_and_retract(live, short_plan):
    _load_enable(live, short_plan)
    assert live.client.cmd("start")["ok"]
    live.client.wait(lambda s: (s["plan_time_s"] or 0) > 6.0, 60, "plan time 6 s")
    assert live.client.cmd("stop")["ok"]
    s = live.client.wait(lambda s: s["state"] == "stopped", 30, "stopped")
    assert s["gun"]["on"] is False
    r = live.client.cmd("start")
    assert not r["ok"] and r["state"] == "stopped" and "start is not possible in state stopped" in r["error"]
    assert live.client.cmd("retract")["ok"]
    s = live.client.wait(lambda s: s["state"] == "done", 60, "retracted")
    assert s["plan_time_s"] == 0.0
    live.close()
    retract = [x for x in live.client.states if x["state"] == "retracting"]
    assert retract and not any(x["gun"]["on"] for x in retract)


def test_speed_changes(live, short_plan):
    _load_enable(live, short_plan)
    assert live.client.cmd("start")["ok"]
    live.client.wait(lambda s: s["state"] == "running" and s["plan_time_s"] > 1.0, 60, "running")
    assert live.client.cmd("speed", {"percent": 50})["ok"]
    s = live.client.wait(lambda s: abs(s["rate"] - 0.5) < 1e-6, 30, "rate 0.5")
    assert s["speed_percent"] == 50.0
    assert live.client.cmd("speed", {"percent": 120})["ok"]
    live.client.wait(lambda s: s["rate"] > 1.0, 30, "rate above 1")
    live.client.wait(lambda s: s["state"] == "done", 60, "done")
    summary = live.close()
    assert summary["limit_violations"] == 0 and not summary["faults"]


def test_illegal_commands_are_refused_and_change_nothing(live, short_plan):
    c = live.client
    for verb, why in (("start", "start is not possible in state idle"), ("pause", "pause is not possible"),
                      ("resume", "resume is not possible"), ("retract", "retract is not possible"),
                      ("disable", "disable is not possible"), ("reset", "reset is not possible"),
                      ("stop", "stop is not possible")):
        r = c.cmd(verb)
        assert r["ok"] is False and r["state"] == "idle" and why in r["error"], (verb, r)
    r = c.cmd("speed", {"percent": 5})
    assert not r["ok"] and "outside 10–120 %" in r["error"]
    r = c.cmd("speed", {"percent": "fast"})
    assert not r["ok"] and "percent" in r["error"]
    _load_enable(live, short_plan)
    r = c.cmd("enable")
    assert not r["ok"] and r["state"] == "ready"
    r = c.cmd("load", {"plan": "/nonexistent/plan"})
    assert not r["ok"] and "/nonexistent/plan" in r["error"] and r["state"] == "ready"
    assert live.job.prepared.plan.name == "short" and live.job.state == "ready"
    assert c.cmd("status")["status"]["state"] == "ready"
    live.close()
    # nothing moved: every setpoint sent equals the position the arm held
    q = [s["q_cmd"] for s in c.states if s["state"] in ("ready",)]
    assert q and all(x == q[0] for x in q)


def test_malformed_unknown_and_oversized(live, short_plan):
    c = live.client
    _load_enable(live, short_plan)
    before = c.cmd("status")["status"]
    r = c.cmd("speed", b"{percent: 50")
    assert r["ok"] is False and r["state"] == "ready" and "not valid JSON" in r["error"]
    r = c.cmd("speed", b"[50]")
    assert not r["ok"] and "JSON object" in r["error"]
    r = c.cmd("speed", b"\xff\xfe")
    assert not r["ok"] and "not valid JSON" in r["error"]
    r = c.cmd("explode")
    assert not r["ok"] and "unknown command 'explode'" in r["error"] and r["state"] == "ready"
    r = c.cmd("speed", b'{"percent": 50, "pad": "' + b"x" * MAX_PAYLOAD + b'"}')
    assert not r["ok"] and "larger than" in r["error"]
    after = c.cmd("status")["status"]
    assert after["state"] == "ready" and after["speed_percent"] == before["speed_percent"] == 100.0
    assert after["q_cmd"] == before["q_cmd"]
