"""Paint resumes where it stopped (issue 15, item 5): decoded from the bus, the valve of a mid-ring pause
reopens within 0.5 mm of where it closed, at the ring's speed."""

from __future__ import annotations

import numpy as np
import pytest

from ductpaint.plans.process import Process
from ductpaint.plans.robot import load_robot
from ductpaint.streamer.resume import PaintStop, run_up_s
from tests.streamer.test_frames import run_scripted

PAUSE = "5.2 pause\n6.4 resume\n"  # mid-ring 0 of the short plan (test_ring_count)


def valve_changes(dec, cell):
    """(job cycle index as a float, on) of every valve change: the gun command of a SYNC plus the valve delay."""
    g = dec.gun_on.astype(int)
    k = np.flatnonzero(np.diff(g)) + 1
    return [(float(i) + (cell.gun.valve_on_delay_s if dec.gun_on[i] else cell.gun.valve_off_delay_s)
             / cell.period_s, bool(dec.gun_on[i])) for i in k]


def spray_centre(robot, dec, x: float, standoff: float) -> tuple[np.ndarray, np.ndarray]:
    """The spray centre (the point the spray axis reaches at the standoff) at fractional cycle ``x``, and the
    nozzle there: the decoded setpoints linear between SYNCs."""
    i = int(np.floor(x))
    q = dec.q[i] + (x - i) * (dec.q[i + 1] - dec.q[i])
    m = robot.nozzle(q)
    return m.translation + standoff * m.rotation[:, 2], m.translation.copy()


def test_a_paused_ring_reopens_where_it_closed(cell, short_plan, tmp_path):
    _, plan = short_plan
    summary, dec, st = run_scripted(cell, plan, tmp_path, script=PAUSE)
    assert summary["state"] == "done" and not summary["faults"]
    robot = load_robot(None)
    h0 = Process().standoff_m
    changes = valve_changes(dec, cell)
    events = st.io.events
    rewind = [e for e in events if e["kind"] == "rewind"]
    assert len(rewind) == 1 and rewind[0]["ring"] == plan.rings[0].ring
    paused_at = next(e["t"] for e in events if e["kind"] == "state" and e["state"] == "paused")
    t0 = summary["_t0"]
    # the close the pause caused (the last valve change before the rest) and the reopening after it
    k_rest = (paused_at - t0) / cell.period_s
    close = max(x for x, on in changes if not on and x < k_rest)
    reopen = min(x for x, on in changes if on and x > k_rest)
    c_close, _ = spray_centre(robot, dec, close, h0)
    c_open, n_open = spray_centre(robot, dec, reopen, h0)
    gap = float(np.linalg.norm(c_open - c_close))
    assert gap <= 0.5e-3, f"the paint reopens {gap * 1e3:.2f} mm from where it closed"
    # at the ring's speed: the nozzle moves there as the plan has it, not from rest
    i = int(reopen)
    v_exec = float(np.linalg.norm(robot.nozzle(dec.q[i + 1]).translation - robot.nozzle(dec.q[i]).translation))
    traj = plan.trajectory()
    k = np.argmin([np.linalg.norm(robot.nozzle(traj.position(s)).translation - n_open)
                   for s in np.linspace(plan.rings[0].t_start, plan.rings[0].t_end, 2000)])
    s_plan = np.linspace(plan.rings[0].t_start, plan.rings[0].t_end, 2000)[k]
    v_plan = float(np.linalg.norm(robot.nozzle(traj.position(s_plan + cell.period_s)).translation
                                  - robot.nozzle(traj.position(s_plan)).translation))
    assert abs(v_exec - v_plan) <= 0.02 * v_plan, (v_exec, v_plan)
    # the ring interrupted by the pause still counts as incomplete (as a stop's does: test_ring_count)
    assert summary["rings_incomplete"] == 1


def test_without_the_back_up_the_gun_would_reopen_millimetres_on(cell, short_plan, tmp_path, monkeypatch):
    """The measurement can fail: with the resume as before (no back-up, the gun opening once the flux is back
    in range) the same decoding finds the gap of issue 15."""
    from ductpaint.streamer import job as job_module

    monkeypatch.setattr(job_module.Job, "_back_up_to_reopen",
                        lambda self: (self._forget_paint_stop(), self.ts.set_rate(self.speed),
                                      self._goto(job_module.State.RESUMING)))
    _, plan = short_plan
    summary, dec, st = run_scripted(cell, plan, tmp_path, script=PAUSE)
    robot = load_robot(None)
    h0 = Process().standoff_m
    changes = valve_changes(dec, cell)
    paused_at = next(e["t"] for e in st.io.events if e["kind"] == "state" and e["state"] == "paused")
    k_rest = (paused_at - summary["_t0"]) / cell.period_s
    close = max(x for x, on in changes if not on and x < k_rest)
    reopen = min(x for x, on in changes if on and x > k_rest)
    gap = float(np.linalg.norm(spray_centre(robot, dec, reopen, h0)[0] - spray_centre(robot, dec, close, h0)[0]))
    assert gap > 1e-3


def test_paint_stop_interpolates_the_valve_between_cycles():
    p = PaintStop()
    p.closed(1.000, 10.0, 0.006)  # commanded closed at t = 1 s, path at 10 s of plan time; shuts 6 ms later
    p.follow(1.004, 10.004)
    assert p.s == 10.004
    p.follow(1.008, 10.008)  # the valve shut at 1.006: half way between the cycles
    assert abs(p.s - 10.006) < 1e-12
    p.follow(1.012, 10.012)  # known: it stays
    assert abs(p.s - 10.006) < 1e-12


def test_run_up_distance_of_the_jerk_limited_ramp():
    # constant-jerk phases only (rate below a²/j): 2√(u/j) long, mean rate u/2
    assert abs(run_up_s(0.5, 10.0, 10.0) - 0.5 * 0.5 * 2 * np.sqrt(0.05)) < 1e-12
    # with a constant-acceleration phase: u/a + a/j long
    assert abs(run_up_s(1.0, 0.5, 5.0) - 0.5 * (1.0 / 0.5 + 0.5 / 5.0)) < 1e-12
    assert run_up_s(0.0, 1.0, 1.0) == 0.0


def _pause_in_ring(cell, resume_while_pausing: bool):
    """A job in lock-step (drives that follow exactly): paused 40 % into ring 0 of a short plan, resumed at rest or,
    once the gun has closed, while still braking. Returns the harness, the rewind event and the (s, ṡ) of the
    cycle that opened the gun again."""
    from ductpaint.plans.synthetic import synthetic_plan
    from tests.streamer.test_job import Harness, to_state

    plan = synthetic_plan(cell, duration_s=12.0, rings=2)
    h = Harness(cell, plan)
    to_state(h, "running")
    ring = plan.rings[0]
    while h.job.ts.state.s < ring.t_start + 0.4 * (ring.t_end - ring.t_start):
        h.step()
    assert h.job.gun_on and h.cmd("pause").ok
    while h.job.gun_on:
        h.step()
    if resume_while_pausing:
        n0 = len(h.outs)
        assert h.job.state == "pausing" and h.cmd("resume").ok and h.job.state == "pausing"
    else:
        h.run_until("paused")
        n0 = len(h.outs)
        assert h.cmd("resume").ok
    opened = None
    for _ in range(int(30 / h.dt)):
        out = h.step()
        if out.gun_on and opened is None:
            opened = (h.job.ts.state.s, h.job.ts.state.sd)
        if h.job.state == "running" and opened is not None:
            break
    events = [e for o in h.outs[n0:] for e in o.events]
    states = [e["state"] for e in events if e["kind"] == "state"]
    (rewind,) = [e for e in events if e["kind"] == "rewind"]
    assert states[-3:] == ["rewinding", "resuming", "running"] and opened is not None
    return h, rewind, opened


@pytest.mark.parametrize("while_pausing", [False, True])
def test_the_job_reopens_the_valve_at_the_close_point_at_full_rate(cell, while_pausing):
    h, rewind, (s, sd) = _pause_in_ring(cell, while_pausing)
    d_on = cell.gun.valve_on_delay_s
    assert rewind["to_plan_time"] < rewind["reopen_plan_time"]
    # the valve opens d_on after the command, the path then at s + ṡ·d_on: within half a cycle of the point
    assert abs(s + sd * d_on - rewind["reopen_plan_time"]) <= 0.5 * sd * h.dt + 1e-6
    assert sd == pytest.approx(1.0, abs=1e-6)  # at the plan's own rate: the run-up was over


def test_the_executed_film_takes_the_flux_the_gun_was_commanded_while_a_pause_brakes(cell, short_plan, tmp_path):
    """The report's executed poses carry each cycle's commanded flux (it follows the speed while braking): the paint
    the poses put out is the paint the job booked, not the opening flux held through the braking."""
    from ductpaint.service.recordread import executed_poses, load_record

    _, plan = short_plan
    summary, _, st = run_scripted(cell, plan, tmp_path, script=PAUSE)
    rec = load_record(st.record.folder)
    poses, _ = executed_poses(rec, load_robot(None), len(cell.joints))
    booked_m3 = summary["paint_l"] / 1000.0
    assert poses.paint_m3() == pytest.approx(booked_m3, rel=0.01)
    assert poses.flux_l_min.min() < 0.5 * poses.flux_l_min.max()  # the braking's flux is in them
