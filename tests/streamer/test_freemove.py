"""Position limits on free moves with the community Ruckig (which ignores min/max_position): a move whose
trajectory would pass a limit is refused before it starts and nothing moves; one that starts stays inside."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ruckig import InputParameter, Ruckig, Trajectory

from ductpaint.streamer.freemove import FreeMove, OutsideLimits
from tests.streamer.test_job import Harness


def _limits(cell):
    return np.array([j.position_min for j in cell.joints]), np.array([j.position_max for j in cell.joints])


def _overshooting(cell):
    """j1 0.05 m below its top limit, moving up at 0.29 m/s, to a target 0.02 m further up."""
    lo, hi = _limits(cell)
    q = 0.5 * (lo + hi)
    v = np.zeros_like(q)
    q[0], v[0] = hi[0] - 0.05, 0.29
    target = q.copy()
    target[0] = hi[0] - 0.03
    return q, v, target


def test_the_unconstrained_profile_would_pass_the_limit(cell):
    """The case below is a real one: Ruckig's own profile for it goes past j1's top limit."""
    q, v, target = _overshooting(cell)
    n = len(q)
    inp = InputParameter(n)
    inp.current_position, inp.current_velocity, inp.current_acceleration = list(q), list(v), [0.0] * n
    inp.target_position, inp.target_velocity, inp.target_acceleration = list(target), [0.0] * n, [0.0] * n
    inp.max_velocity = [j.velocity_max for j in cell.joints]
    inp.max_acceleration = [j.acceleration_max for j in cell.joints]
    inp.max_jerk = [j.jerk_max for j in cell.joints]
    traj = Trajectory(n)
    Ruckig(n, cell.period_s).calculate(inp, traj)
    assert traj.position_extrema[0].max > cell.joints[0].position_max


def test_a_move_that_would_pass_a_limit_is_refused_and_nothing_moves(cell):
    q, v, target = _overshooting(cell)
    free = FreeMove(cell, cell.period_s)
    with pytest.raises(OutsideLimits, match=r"joint j1 would reach 1\.2\d+ on the way, outside its limits \[0, 1\.25"):
        free.start(q, v, np.zeros_like(q), target)
    assert free.finished and np.array_equal(free.step(), np.zeros(len(q)))  # no move was started


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_a_free_move_that_starts_stays_within_the_limits(cell, data):
    """Any state within the limits (moving up to half the velocity limit), any target within them: the move is
    refused, or every setpoint it makes is within the position limits."""
    lo, hi = _limits(cell)
    n = len(lo)
    u = np.array(data.draw(st.lists(st.floats(0.0, 1.0), min_size=2 * n + n, max_size=2 * n + n)))
    q = lo + u[:n] * (hi - lo)
    target = lo + u[n:2 * n] * (hi - lo)
    vmax = np.array([j.velocity_max for j in cell.joints])
    v = (u[2 * n:] - 0.5) * vmax
    free = FreeMove(cell, cell.period_s)
    try:
        free.start(q, v, np.zeros(n), target)
    except OutsideLimits:
        return
    for _ in range(int(free.duration_s / cell.period_s) + 2):
        x = free.step()
        assert (x >= lo - 1e-9).all() and (x <= hi + 1e-9).all()
    # Ruckig's end state meets the target to its own numerical precision (2.4e-9 m seen after a long move)
    assert free.finished and np.allclose(free.q, target, atol=1e-8)


def test_a_move_that_ends_at_the_limits_never_samples_beyond_them(cell):
    """Found by the property test above: from the top of j1 and every other joint at its lower limit, moving up
    at half speed, to the lower limits. Ruckig's samples of that move lay up to a few 1e-9 beyond the limits,
    which the job's limit guard faults; a checked move's samples are held within them."""
    lo, hi = _limits(cell)
    vmax = np.array([j.velocity_max for j in cell.joints])
    q = lo.copy()
    q[0] = hi[0]
    v = np.full(len(lo), 0.5) * vmax
    v[0], v[8] = -0.5 * vmax[0], 0.25 * vmax[8]
    free = FreeMove(cell, cell.period_s)
    free.start(q, v, np.zeros(len(q)), lo)
    while not free.finished:
        x = free.step()
        assert (x >= lo).all() and (x <= hi).all()
    assert np.allclose(free.q, lo, atol=1e-9)


def test_start_of_a_plan_outside_the_limits_is_refused_and_changes_nothing(cell, plan):
    """The plan starts where the cell does not allow: start is refused naming the joint; still ready."""
    j1 = cell.joints[0]
    narrow = dataclasses.replace(cell, joints=(dataclasses.replace(j1, position_max=float(plan.q[0, 0]) - 0.01),
                                               *cell.joints[1:]))
    h = Harness(narrow, plan)
    h.q = np.minimum(h.q, narrow.joints[0].position_max)
    assert h.cmd("load").ok and h.cmd("enable").ok
    h.run_until("ready")
    before = h.job.q_cmd.copy()
    reply = h.cmd("start")
    assert not reply.ok and "joint j1" in reply.error and "outside its limits" in reply.error, reply
    assert h.job.state == "ready" and h.job.free.finished
    h.step(n=20)
    assert np.array_equal(h.job.q_cmd, before)
    assert not [e for o in h.outs for e in o.events if e["kind"] == "job"]


@pytest.fixture(scope="module")
def plan(cell):
    from ductpaint.plans.synthetic import synthetic_plan

    return synthetic_plan(cell, duration_s=12.0, rings=2)
