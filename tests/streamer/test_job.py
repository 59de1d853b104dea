"""The job state machine as plain data: Inputs in, Outputs out (no bus, no clock)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ductpaint.plans.synthetic import synthetic_plan
from ductpaint.streamer.interface import VERBS, Command, Inputs, State
from ductpaint.streamer.job import Job
from ductpaint.streamer.prepared import prepare_plan


@dataclass
class Ev:
    node: int
    joint: str | None
    kind: str
    text: str


class Harness:
    """Feeds a job the feedback of drives that follow exactly (what a test of the core needs)."""

    def __init__(self, cell, plan):
        self.job = Job(cell)
        self.prepared = prepare_plan(plan, cell)
        self.q = np.array([0.5 * (j.position_min + j.position_max) for j in cell.joints]) + 0.01
        self.enabled = False
        self.t = 0.0
        self.dt = cell.period_s
        self.outs = []

    def step(self, *commands, events=(), n=1):
        out = None
        for i in range(n):
            out = self.job.update(Inputs(self.t, self.q.copy(), np.zeros_like(self.q), self.enabled, False,
                                         events if i == 0 else (), commands if i == 0 else ()))
            for req, _ in out.requests:
                if req == "enable":
                    self.enabled = True
                elif req == "disable":
                    self.enabled = False
            self.q = out.positions.copy()
            self.outs.append(out)
            self.t += self.dt
        return out

    def run_until(self, state, limit_s=120.0):
        for _ in range(int(limit_s / self.dt)):
            if self.job.state == state:
                return
            self.step()
        raise AssertionError(f"never reached {state}; in {self.job.state}")

    def cmd(self, verb, **args):
        if verb == "load":
            args = {"prepared": self.prepared}
        out = self.step(Command(verb, args, token=7))
        (reply,) = out.replies
        return reply


@pytest.fixture(scope="module")
def plan(cell):
    return synthetic_plan(cell, duration_s=12.0, rings=2)


def to_state(h: Harness, target: str) -> None:
    """Drive the job into ``target`` by the legal route."""
    route = {
        "idle": [],
        "ready": [("load",), ("enable",), ("~", "ready")],
        "running": [("load",), ("enable",), ("~", "ready"), ("start",), ("~", "running")],
        "paused": [("load",), ("enable",), ("~", "ready"), ("start",), ("~", "running"), ("pause",), ("~", "paused")],
        "stopped": [("load",), ("enable",), ("~", "ready"), ("start",), ("~", "running"), ("stop",),
                    ("~", "stopped")],
        "done": [("load",), ("enable",), ("~", "ready"), ("start",), ("~", "done")],
    }[target]
    for step in route:
        if step[0] == "~":
            h.run_until(step[1])
        else:
            assert h.cmd(step[0]).ok
    assert h.job.state == target


ALLOWED = {
    "idle": {"enable", "load", "speed", "status", "home", "jog"},  # home: only through the service
    "ready": {"disable", "load", "start", "speed", "status", "jog"},
    "running": {"pause", "stop", "speed", "status"},
    "paused": {"resume", "stop", "retract", "disable", "speed", "status"},
    "stopped": {"retract", "disable", "speed", "status", "jog"},
    "done": {"start", "load", "disable", "reset", "speed", "status"},
}


@pytest.mark.parametrize("state", sorted(ALLOWED))
def test_each_command_that_does_not_fit_is_refused_and_changes_nothing(cell, plan, state):
    for verb in VERBS:
        if verb in ALLOWED[state]:
            continue
        h = Harness(cell, plan)
        to_state(h, state)
        before = (h.job.state, h.job.speed, h.q.copy(), h.job.ts.state.s if h.job.ts else None)
        args = {"percent": 50} if verb == "speed" else {}
        r = h.cmd(verb, **args) if verb != "load" else h.step(Command("load", {}, 7)).replies[0]
        assert not r.ok and r.token == 7 and r.error, (state, verb)
        assert r.state == state
        if verb != "load":
            assert f"{verb} is not possible in state {state}" in r.error
        after = (h.job.state, h.job.speed, h.q.copy(), h.job.ts.state.s if h.job.ts else None)
        assert after[0] == before[0] and after[1] == before[1]
        if state not in ("running",):  # at rest: not a count moved
            assert np.array_equal(after[2], before[2])


def test_unknown_verb_and_bad_speed(cell, plan):
    h = Harness(cell, plan)
    r = h.step(Command("fly", {}, 3)).replies[0]
    assert not r.ok and "unknown command 'fly'" in r.error
    for bad in (5, 121, "50", None, float("nan"), True):
        r = h.cmd("speed", percent=bad)
        assert not r.ok and h.job.speed == 1.0
    assert h.cmd("speed", percent=10).ok and h.job.speed == pytest.approx(0.1)


def test_a_whole_job_passes_every_working_state(cell, plan):
    h = Harness(cell, plan)
    to_state(h, "running")
    assert h.cmd("pause").ok
    h.run_until("paused")
    assert h.cmd("resume").ok
    assert h.job.state == "resuming"
    h.run_until("running")
    assert h.cmd("stop").ok
    h.run_until("stopped")
    assert h.cmd("retract").ok and h.job.state == "retracting"
    h.run_until("done")
    assert h.job.ts.state.s == 0.0
    assert h.cmd("start").ok
    h.run_until("done")
    seen = {e["state"] for o in h.outs for e in o.events if e["kind"] == "state"}
    # rewinding: only after a restore (service); homing and jogging: tests/streamer/test_homing.py, test_jog.py
    assert seen >= set(State) - {"fault", "idle", "rewinding", "homing", "jogging"}


def test_a_fault_closes_the_gun_at_once_and_stops_along_the_path(cell, plan):
    h = Harness(cell, plan)
    to_state(h, "running")
    ring = plan.rings[0]
    for _ in range(int(20 / h.dt)):
        if h.outs[-1].gun_on:
            break
        h.step()
    assert h.outs[-1].gun_on and ring.t_start - 0.1 <= h.job.ts.state.s <= ring.t_end
    out = h.step(events=[Ev(5, "j5", "emcy", "0x2310 continuous over-current")])
    assert h.job.state == "fault" and not out.gun_on and out.flux_l_min == 0.0
    assert ("quick_stop", ("j5",)) in out.requests
    traj = h.prepared.traj
    for _ in range(int(5 / h.dt)):
        o = h.step()
        assert not o.gun_on
        assert np.array_equal(o.positions, traj.position(h.job.ts.state.s))  # on the path
    assert h.job.ts.at_rest
    for verb in ("start", "resume", "retract", "pause"):
        assert not h.cmd(verb).ok and h.job.state == "fault"
    assert h.cmd("reset").ok
    h.run_until("stopped")
    assert h.cmd("retract").ok


def test_overrun_streak_from_the_cycle_is_a_fault(cell, plan):
    h = Harness(cell, plan)
    to_state(h, "running")
    out = h.job.update(Inputs(h.t, h.q, np.zeros_like(h.q), True, False, (), (), "cycle overrun: 5 in a row"))
    assert h.job.state == "fault" and not out.gun_on
    assert h.job.faults[0]["source"] == "cycle"


def test_following_error_beyond_the_window(cell, plan):
    h = Harness(cell, plan)
    to_state(h, "running")
    fe = np.zeros(len(cell.joints))
    fe[2] = cell.joints[2].following_error_window * 1.5
    h.job.update(Inputs(h.t, h.q, fe, True, False))
    assert h.job.state == "fault" and h.job.faults[0]["joint"] == "j3"


@settings(max_examples=30, deadline=None)
@given(st.lists(st.sampled_from((*VERBS, "noise")), min_size=1, max_size=25), st.integers(0, 400))
def test_any_command_sequence_keeps_the_machine_consistent(cell, plan, verbs, gap):
    """Whatever arrives, the state stays a known one, a refused command changes nothing, the gun is closed
    outside the painting states and the setpoints stay within the position limits."""
    h = Harness(cell, plan)
    lo = np.array([j.position_min for j in cell.joints])
    hi = np.array([j.position_max for j in cell.joints])
    for v in verbs:
        before = h.job.state
        if v == "load":
            out = h.step(Command("load", {"prepared": h.prepared}, 1))
        else:
            out = h.step(Command(v, {"percent": 60} if v == "speed" else {}, 1))
        r = out.replies[0]
        if not r.ok:
            assert r.state == before or h.job.state == before
        for _ in range(gap // 40):
            out = h.step()
        assert h.job.state in set(State)
        if h.job.state not in ("running", "pausing", "resuming", "stopping"):
            assert not out.gun_on
        assert (out.positions >= lo - 1e-12).all() and (out.positions <= hi + 1e-12).all()


def test_reported_drive_events_that_are_not_faults(cell, plan):
    """A garbage frame the drivers counted, a heartbeat that came back: reported, the job runs on."""
    h = Harness(cell, plan)
    to_state(h, "running")
    out = h.step(events=[Ev(0, None, "bad_frame", "unknown COB-ID 0x555"), Ev(4, "j4", "heartbeat", "heartbeat back")])
    assert h.job.state == "running" and not h.job.faults
    drive = [e for e in out.events if e["kind"] == "drive"]
    assert [e["event"] for e in drive] == ["bad_frame", "heartbeat"] and drive[1]["joint"] == "j4"


def test_a_setpoint_beyond_a_position_limit_is_held_and_faults(cell, plan):
    """The last guard: the plan (made for the cell) runs on a job whose cell has j3's upper limit just below
    the plan's path; the setpoint that would cross it is held at the limit, the job faults naming j3, the gun
    closes, and no setpoint ever leaves the limits."""
    import dataclasses

    q3 = plan.q[:, 2]
    mid = 0.5 * (q3[0] + q3.max())  # above the plan's start: a start outside is refused (test_freemove)
    tight = dataclasses.replace(cell, joints=tuple(
        dataclasses.replace(j, position_max=mid) if i == 2 else j for i, j in enumerate(cell.joints)))
    assert q3.max() > mid > q3[0]
    h = Harness(tight, plan)
    h.q = np.clip(h.q, [j.position_min for j in tight.joints], [j.position_max for j in tight.joints])
    h.prepared = prepare_plan(plan, cell)
    assert h.cmd("load").ok and h.cmd("enable").ok
    h.run_until("ready")
    assert h.cmd("start").ok
    h.run_until("fault", limit_s=60.0)
    f = h.job.faults[0]
    assert f["source"] == "limit_guard" and "j3" in f["text"], f
    assert not h.outs[-1].gun_on
    q = np.array([o.positions for o in h.outs])
    assert q[:, 2].max() <= mid  # held at the limit, never beyond
