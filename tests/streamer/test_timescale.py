"""Time scaling along the path, as plain data: the joint motion q(s(t)) stays within every limit whatever
the operator does, and at 100 % it is the plan itself."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, example, given, settings
from hypothesis import strategies as st

from ductpaint.plans.synthetic import synthetic_plan
from ductpaint.streamer.timescale import PathBounds, TimeScale, joint_motion

DT = 0.004


@pytest.fixture(scope="module")
def tight(cell):
    """A plan that uses 90 % of the limits at 100 %: little room left for time scaling."""
    plan = synthetic_plan(cell, duration_s=30.0, fraction=0.9)
    lim = [np.array([getattr(j, k) for j in cell.joints]) for k in ("velocity_max", "acceleration_max", "jerk_max")]
    return plan, lim


def _run(plan, lim, events, steps, speed=1.0):
    ts = TimeScale(PathBounds(plan, *lim), DT)
    traj = plan.trajectory()
    ts.set_rate(speed)
    out_q, out_s, worst = [], [], np.zeros(3)
    pending = sorted(events)
    for k in range(steps):
        t = k * DT
        while pending and pending[0][0] <= t:
            _, what, value = pending.pop(0)
            if what == "rate":
                ts.set_rate(value)
            elif what == "goto":
                ts.goto(value)
        r = ts.step(speed)
        q, v, a, j = joint_motion(traj.sample(r.s), r)
        worst = np.maximum(worst, [np.max(np.abs(v) / lim[0]), np.max(np.abs(a) / lim[1]),
                                   np.max(np.abs(j) / lim[2])])
        out_q.append(q)
        out_s.append(r.s)
    return np.array(out_q), np.array(out_s), worst


def _fd_ratios(q, lim):
    v = np.abs(np.diff(q, axis=0)) / DT / lim[0]
    a = np.abs(np.diff(q, 2, axis=0)) / DT**2 / lim[1]
    j = np.abs(np.diff(q, 3, axis=0)) / DT**3 / lim[2]
    return v.max(), a.max(), j.max()


def test_at_100_percent_the_setpoints_are_the_plan(cell):
    plan = synthetic_plan(cell, duration_s=20.0)
    lim = [np.array([getattr(j, k) for j in cell.joints]) for k in ("velocity_max", "acceleration_max", "jerk_max")]
    ts = TimeScale(PathBounds(plan, *lim), DT)
    ts.state.sd = 1.0  # already at speed: steady state
    ts.set_rate(1.0)
    traj = plan.trajectory()
    for k in range(1, 3000):
        r = ts.step(1.0)
        assert r.s == pytest.approx(k * DT, abs=1e-9)
        assert np.allclose(traj.position(r.s), traj.position(k * DT), atol=1e-12)


@pytest.mark.slow
@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture],
          phases=(Phase.explicit, Phase.reuse, Phase.generate))  # no shrinking: each example takes 1 s
@given(pause_at=st.floats(1.0, 12.0), hold=st.floats(0.0, 3.0), speed=st.floats(0.1, 1.2),
       speed_at=st.floats(0.5, 10.0), stop_at=st.floats(14.0, 20.0))
# cases that once failed: a resume late in a stop, bounds loosening or tightening mid-stop
@example(pause_at=3.375, hold=0.0, speed=1.0, speed_at=3.75, stop_at=14.0)
@example(pause_at=1.5, hold=0.0, speed=1.0, speed_at=1.0, stop_at=14.0)
@example(pause_at=1.5, hold=1.780139594698877, speed=1.1, speed_at=1.887427853640761, stop_at=19.734462141763853)
def test_limits_hold_through_pause_resume_speed_and_stop(tight, pause_at, hold, speed, speed_at, stop_at):
    plan, lim = tight
    stop_at = max(stop_at, pause_at + 1.5 + hold + 1.0)  # the stop comes after the resume
    events = [(speed_at, "rate", speed), (pause_at, "rate", 0.0), (pause_at + 1.5 + hold, "rate", speed),
              (stop_at, "rate", 0.0)]
    q, s, worst = _run(plan, lim, events, int(24.0 / DT))
    assert (worst <= 1.01).all(), worst  # analytic derivatives of q(s(t))
    assert (np.array(_fd_ratios(q, lim)) <= 1.01).all()  # and what the drives receive
    assert (np.diff(s) >= -1e-12).all()  # forward only
    assert s[-1] == s[-2]  # stopped


def test_retract_runs_backwards_to_the_entry_within_limits(tight):
    plan, lim = tight
    q, s, worst = _run(plan, lim, [(6.0, "rate", 0.0), (8.0, "goto", 0.0)], int(20.0 / DT))
    assert s[-1] == 0.0 and s.max() > 4.0
    assert (worst <= 1.01).all()
    assert (np.array(_fd_ratios(q, lim)) <= 1.01).all()


def test_speed_above_the_plan_is_capped_by_the_limits(tight):
    """At 120 % a plan that already uses 90 % of the velocity limit runs at most at 1/0.9 of its speed."""
    plan, lim = tight
    _, s, worst = _run(plan, lim, [], int(25.0 / DT), speed=1.2)
    assert (worst <= 1.01).all()
    rate = np.diff(s) / DT
    assert rate.max() > 1.0  # it did go faster than planned where the limits allow


def test_pause_is_jerk_limited_and_on_the_path(tight):
    plan, lim = tight
    q, s, _ = _run(plan, lim, [(5.0, "rate", 0.0)], int(8.0 / DT))
    traj = plan.trajectory()
    for k in range(0, len(s), 50):  # every setpoint is the plan at its path parameter
        assert np.array_equal(q[k], traj.position(s[k]))
    rate = np.diff(s) / DT
    acc = np.diff(rate) / DT
    assert abs(acc).max() > 0  # a ramp, not a jump
    assert rate[-1] == 0.0
