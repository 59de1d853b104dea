"""Hold-to-run jog on the simulated cell, in virtual time: the deadman, the speed caps (the joint's and the
nozzle's 250 mm/s, checked with pinocchio's Jacobian of the shipped model), the position limits, the closed gun,
and the states jog is refused in."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ductpaint.plans.planfile import load_plan
from ductpaint.plans.robot import Robot
from ductpaint.service.runner import Streamer
from ductpaint.service.sim_rig import boot_sim
from ductpaint.streamer.interface import Command
from ductpaint.streamer.jog import HOLD_S, NOZZLE_MAX_M_S, jog_caps, nozzle_levers
from ductpaint.streamer.prepared import prepare_plan

REPEAT_S = 0.1  # the client's repeat: well inside the 0.2 s hold


class Pendant:
    """A script that acts as the operator: enable, then hold a jog key from ``t_from`` to ``t_to`` (repeating it
    every REPEAT_S), recording every cycle's setpoint and gun."""

    def __init__(self, joint="j4", direction=1, percent=100.0, hold_s=1.0, first=("enable",)):
        self.joint, self.direction, self.percent, self.hold_s = joint, direction, percent, hold_s
        self.first = list(first)
        self.t_from: float | None = None
        self.t_last = -1.0
        self.rows: list[tuple[float, np.ndarray, bool, str]] = []

    def jog(self) -> Command:
        return Command("jog", {"joint": self.joint, "direction": self.direction, "speed_percent": self.percent})

    def __call__(self, job, t):
        self.rows.append((t, job.q_cmd.copy(), job.gun_on, job.state))
        if self.first:
            return [Command(self.first.pop(0))]
        if self.t_from is None and job.state in ("ready", "stopped", "running"):
            self.t_from = t
        if self.t_from is not None and t <= self.t_from + self.hold_s and t - self.t_last >= REPEAT_S - 1e-9:
            self.t_last = t
            return [self.jog()]
        return []


@pytest.fixture
def rig(cell):
    r = boot_sim(cell)
    yield r
    r.close()


def _run(rig, script, until, max_s=60.0):
    st = Streamer(rig.cell, rig.drivers, sim=rig.sim, zenoh=False, script=script)
    st.run(until, max_job_s=max_s)
    st.io.flush()
    return st


def test_the_deadman_stops_the_axis_when_the_repeats_stop_and_the_gun_stays_closed(rig, cell):
    p = Pendant(hold_s=1.0)
    st = _run(rig, p, lambda job: p.t_from is not None and job.t > p.t_last + 1.0 and job.state == "ready")
    t = np.array([r[0] for r in p.rows])
    q = np.array([r[1][3] for r in p.rows])
    v = np.diff(q) / np.diff(t)
    cap = jog_caps(cell, nozzle_levers(cell))[3]
    assert cap == pytest.approx(0.12)  # j4's jog.max_velocity (10 % of 1.2 rad/s): under the nozzle's cap
    assert v.max() == pytest.approx(cap, rel=1e-3) and v.max() <= cap * (1 + 1e-9)  # reached, never exceeded
    moving = t[1:][np.abs(v) > 1e-9]
    # the last repeat holds for 0.2 s, then the brake (jerk-limited, a few tenths of a second at most)
    assert p.t_last + HOLD_S - 0.01 < moving.max() < p.t_last + HOLD_S + 0.5
    after = q[t > moving.max() + 0.01]
    assert after.size > 100 and np.ptp(after) == 0.0  # at rest once released
    others = np.array([np.delete(r[1], 3) for r in p.rows if r[0] >= p.t_from])
    assert np.ptp(others, axis=0).max() == 0.0  # only the jogged joint moved
    assert not any(r[2] for r in p.rows) and not rig.sim.gun.records  # the gun never opened
    states = [e for e in st.io.events if e["kind"] == "state"]
    assert states[-1]["state"] == "ready" and states[-1]["reason"].startswith("jog released")
    assert st.job.limit_violations == 0 and not st.job.faults


def test_the_position_limit_holds(rig, cell):
    j1 = cell.joint("j1")
    p = Pendant(joint="j1", hold_s=30.0)  # 0.03 m/s from 0.625 m: the limit 1.25 m after about 21 s
    at_limit = []

    def script(job, t):
        out = p(job, t)
        if not at_limit and job.q_cmd[0] >= j1.position_max - 1e-5 and job.jog.at_rest:
            at_limit.append(t)
        return out

    st = _run(rig, script, lambda job: p.t_from is not None and job.t > p.t_from + 31.0 and job.state == "ready")
    q = np.array([r[1][0] for r in p.rows if r[0] >= p.t_from])
    assert at_limit, "the jog never reached the limit"
    assert j1.position_max - 1e-5 < q.max() <= j1.position_max  # stopped at the limit, not beyond
    v = np.diff(q) / cell.period_s
    assert np.abs(np.diff(v)).max() / cell.period_s <= j1.acceleration_max  # braked within the limits
    assert not st.job.faults and st.job.limit_violations == 0
    # held at the limit: the repeats that came after it were refused with the reason
    refused = [e for e in st.io.events if e["kind"] == "command" and e["verb"] == "jog" and not e["ok"]]
    assert len(refused) == 1  # said once, though the repeats went on for seconds
    assert refused[0]["error"] == "jog j1: at its upper limit 1.25 m: jog the other way"
    assert rig.sim.drive(1).reported_position <= round(j1.position_max * j1.counts_per_unit)


def test_jog_is_refused_while_running_with_the_reason(rig, short_plan):
    folder, _ = short_plan
    prepared = prepare_plan(load_plan(folder, rig.cell), rig.cell, source=str(folder))
    p = Pendant(hold_s=0.0, first=())
    todo = ["load", "enable", "start"]

    def script(job, t):
        if todo and todo[0] == "load":
            todo.pop(0)
            return [Command("load", {"prepared": prepared})]
        if todo and (todo[0] == "enable" or job.state == "ready"):
            return [Command(todo.pop(0))]
        if job.state == "running":
            return p(job, t)
        return []

    st = _run(rig, script, lambda job: p.t_from is not None and job.t > p.t_from + 0.5)
    refused = [e for e in st.io.events if e["kind"] == "command" and e["verb"] == "jog"]
    assert refused and not refused[0]["ok"]
    assert refused[0]["error"] == "jog is not possible in state running (possible in: idle, ready, stopped)"
    assert st.job.state == "running" and not [e for e in st.io.events if e["kind"] == "jog"]


def test_a_jog_from_idle_enables_the_drives_first(rig):
    p = Pendant(joint="j6", direction=-1, percent=50.0, hold_s=0.5, first=())
    p.t_from = 0.0
    st = _run(rig, p, lambda job: job.t > 0.2 and job.state == "ready" and p.t_last > 0.4)
    q = np.array([r[1][5] for r in p.rows])
    assert q.min() < q[0] - 0.01  # moved the negative way
    seen = [e["state"] for e in st.io.events if e["kind"] == "state"]
    assert seen[:3] == ["enabling", "jogging", "ready"]


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=10, max_size=10))
def test_no_jog_moves_the_nozzle_faster_than_250_mm_s(cell, x):
    """The caps against pinocchio's nozzle Jacobian of the shipped model, anywhere within the joint limits."""
    robot = _robot()
    lo = np.array([j.position_min for j in cell.joints])
    hi = np.array([j.position_max for j in cell.joints])
    q = lo + (np.array(x) + 1.0) / 2.0 * (hi - lo)
    robot.update(q, jacobians=True)
    lin = robot.nozzle_jacobian()[:3]
    caps = jog_caps(cell, nozzle_levers(cell))
    speeds = np.linalg.norm(lin, axis=0) * caps
    assert speeds.max() <= NOZZLE_MAX_M_S


_ROBOT: list[Robot] = []


def _robot() -> Robot:
    if not _ROBOT:
        _ROBOT.append(Robot())
    return _ROBOT[0]


def test_a_fast_jog_max_velocity_is_held_to_the_nozzle_speed(cell):
    import dataclasses

    fast = dataclasses.replace(cell, joints=tuple(dataclasses.replace(j, jog_max_velocity=j.velocity_max)
                                                  for j in cell.joints))
    levers = nozzle_levers(fast)
    caps = jog_caps(fast, levers)
    assert caps[3] == pytest.approx(NOZZLE_MAX_M_S / levers[3]) and caps[3] < fast.joints[3].velocity_max
    assert caps[0] == NOZZLE_MAX_M_S  # the boom at 0.3 m/s would move the nozzle at 0.3 m/s: held to 0.25


@pytest.mark.parametrize("axis", ["spray", "boom"])
def test_a_nozzle_jog_moves_along_its_axis_with_the_orientation_held(cell, axis):
    q0 = [0.6, 0.6, 0.6, 0.4, -0.3, 0.2, 0.5, 0.1, 0.3, 0.0]  # bent: away from the straight arm's singularity
    rig = boot_sim(cell, initial_positions=q0)
    try:
        p = Pendant(hold_s=1.0)
        p.jog = lambda: Command("jog", {"axis": axis, "direction": 1, "speed_percent": 100})
        st = _run(rig, p, lambda job: p.t_from is not None and job.t > p.t_last + 1.0 and job.state == "ready")
    finally:
        rig.close()
    rows = [r for r in p.rows if r[0] >= p.t_from]
    robot = _robot()
    poses = [robot.nozzle(r[1]).copy() for r in rows]  # oMf is overwritten by each update
    x = np.array([m.translation for m in poses])
    axis_dir = poses[0].rotation[:, 2] if axis == "spray" else np.array([1.0, 0.0, 0.0])
    moved = x[-1] - x[0]
    assert np.linalg.norm(moved) > 0.08  # about 0.1 m/s for 1 s, and the brake
    assert moved @ axis_dir / np.linalg.norm(moved) > 0.99  # along the axis
    speed = np.linalg.norm(np.diff(x, axis=0), axis=1) / cell.period_s
    assert speed.max() <= NOZZLE_MAX_M_S and speed.max() > 0.09
    turn = np.degrees(np.arccos(np.clip((np.trace(poses[0].rotation.T @ poses[-1].rotation) - 1) / 2, -1, 1)))
    assert turn < 1.0  # the orientation held
    assert not any(r[2] for r in p.rows) and not st.job.faults and st.job.limit_violations == 0
    jogs = [e for e in st.io.events if e["kind"] == "jog"]
    assert jogs[0]["axis"] == axis and jogs[-1]["action"] == "stopped"


@pytest.mark.parametrize(("body", "error"), [
    ({"joint": "j4", "direction": 2}, "jog direction must be 1 or -1, got 2"),
    ({"joint": "j4", "direction": True}, "jog direction must be 1 or -1, got True"),
    ({"joint": "j4", "direction": 1, "speed_percent": 150}, "jog speed_percent must be a number in (0, 100], got 150"),
    ({"joint": "j4", "direction": 1, "speed_percent": "fast"}, "jog speed_percent must be a number"),
    ({"joint": "j11", "direction": 1}, "jog needs {\"joint\" or \"axis\""),
    ({"axis": "sideways", "direction": 1}, "axis one of spray, boom; got joint None, axis 'sideways'"),
    ({"joint": "j4", "axis": "spray", "direction": 1}, "jog needs {\"joint\" or \"axis\""),
])
def test_a_bad_jog_is_refused_with_the_reason_and_nothing_moves(cell, body, error):
    from ductpaint.streamer.interface import Inputs
    from ductpaint.streamer.job import Job

    job = Job(cell)
    q = np.array([0.5 * (j.position_min + j.position_max) for j in cell.joints])
    z = np.zeros(len(q))
    job.update(Inputs(0.0, q, z, False, False, (), [Command("enable")]))
    job.update(Inputs(0.004, q, z, True, False))
    out = job.update(Inputs(0.008, q, z, True, False, (), [Command("jog", body, 5)]))
    r = out.replies[0]
    assert not r.ok and error in r.error and r.state == "ready"
    for k in range(50):
        out = job.update(Inputs(0.012 + k * 0.004, q, z, True, False))
        assert np.array_equal(out.positions, q) and job.state == "ready"
