"""The spline between the knots stays within the joints' limits (plans/spline.py): a C2 spline through knots
that come to rest on a limit dips past it between them (the steep S's exit: the boom 2.2 µm below its
retracted end, which the cell's limit guard holds as a fault after the last ring). The planner makes the
joint hold still there (``hold_at_limits``), and a plan whose spline still leaves a limit is refused at load,
naming the joint and the interval, before anything moves."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ductpaint.cell import load_cell
from ductpaint.plans import spline
from ductpaint.plans.errors import PlanError
from ductpaint.plans.planfile import JointSpec, Plan, check_against_cell
from ductpaint.plans.timing import c2_spline

CELL = load_cell("config/cell.yaml")


def _coming_to_rest_on(lower: float, approach: list[float], rest: int, leave: list[float]):
    """Knots of one joint: decreasing to ``lower``, resting there ``rest`` knots, then leaving."""
    q = np.array([*approach, *([lower] * rest), *leave])[:, None]
    t = np.arange(q.shape[0], dtype=float) * 5.0
    return t, q


def test_a_c2_spline_resting_on_a_limit_dips_past_it_and_the_held_one_does_not():
    t, q = _coming_to_rest_on(0.0, [0.4, 0.25, 0.12, 0.04], 4, [0.05, 0.2])
    _, qd = c2_spline(t, q)
    lo, _ = spline.position_range(t, spline.coefficients(t, q, qd))
    assert lo.min() < -1e-4  # the C2 spline passes the limit between the resting knots
    held = spline.hold_at_limits(t, q, qd, np.array([0.0]), np.array([1.0]))
    lo, hi = spline.position_range(t, spline.coefficients(t, q, held))
    assert lo.min() >= -1e-12 and hi.max() <= 1.0
    assert np.all(held[4:8, 0] == 0.0)  # at rest on the limit
    assert np.array_equal(held[:3], qd[:3])  # away from the limit the spline is the C2 one
    # knots within the limits whose spline already stays within them are left alone
    t2, q2 = _coming_to_rest_on(0.0, [0.4, 0.3, 0.2], 1, [0.2, 0.4])
    _, qd2 = c2_spline(t2, q2)
    assert np.array_equal(spline.hold_at_limits(t2, q2, qd2, np.array([-1.0]), np.array([1.0])), qd2)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), rest=st.integers(0, 5))
def test_held_knots_never_leave_the_limits_and_the_range_is_the_splines(seed, rest):
    # random knots within [-1, 2], some resting on a limit or close to it, at random intervals
    rng = np.random.default_rng(seed)
    lo_lim, hi_lim, n = -1.0, 2.0, 3
    m = int(rng.integers(4, 14))
    Q = rng.uniform(lo_lim, hi_lim, size=(m, n))
    near = rng.random((m, n)) < 0.3
    Q[near] = np.where(rng.random(int(near.sum())) < 0.5, lo_lim, hi_lim) + rng.choice([0.0, 1e-3, -1e-3], near.sum())
    if rest:
        k = int(rng.integers(0, m))
        Q = np.insert(Q, k, np.tile(np.where(rng.random(n) < 0.5, lo_lim, hi_lim), (rest, 1)), axis=0)
    Q = np.clip(Q, lo_lim, hi_lim)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.05, 1.0, Q.shape[0] - 1))])
    _, qd = c2_spline(t, Q)
    held = spline.hold_at_limits(t, Q, qd, np.full(n, lo_lim), np.full(n, hi_lim))
    c = spline.coefficients(t, Q, held)
    lo, hi = spline.position_range(t, c)
    assert lo.min() >= lo_lim - 1e-8 and hi.max() <= hi_lim + 1e-8
    assert np.all(np.abs(held) <= np.abs(qd) + 1e-12)  # velocities only ever shrink
    # the analytic range is the sampled spline's
    x = np.linspace(0.0, 1.0, 401)
    for k in range(t.size - 1):
        xs = (x * (t[k + 1] - t[k]))[:, None]
        v = c.c0[k] + xs * (c.c1[k] + xs * (c.c2[k] + xs * c.c3[k]))
        assert np.all(v.min(axis=0) >= lo[k] - 1e-12) and np.all(v.max(axis=0) <= hi[k] + 1e-12)
        assert np.allclose(v.min(axis=0), lo[k], atol=1e-4) and np.allclose(v.max(axis=0), hi[k], atol=1e-4)


def test_a_plan_whose_spline_dips_past_a_limit_between_its_knots_is_refused_before_anything_moves():
    joints = tuple(JointSpec.from_cell(CELL))
    n = len(joints)
    j1 = CELL.joints[0]
    t, q1 = _coming_to_rest_on(j1.position_min, [j1.position_min + x for x in (0.4, 0.25, 0.12, 0.04)], 4, [])
    q = np.tile(np.array([0.5 * (j.position_min + j.position_max) for j in CELL.joints]), (t.size, 1))
    q[:, 0] = q1[:, 0]
    _, qd = c2_spline(t, q)
    assert np.all(q[:, 0] >= j1.position_min)  # every knot is within the limits
    with pytest.raises(PlanError, match=rf"joint {j1.name} between t = [0-9.]+ and [0-9.]+ s: the spline between "
                                        r"the knots reaches -[0-9.e-]+ m, outside its limits"):
        check_against_cell(Plan("dip", joints, t, q, qd), CELL)
    held = spline.hold_at_limits(t, q, qd, np.array([j.position_min for j in CELL.joints]),
                                 np.array([j.position_max for j in CELL.joints]))
    check_against_cell(Plan("held", joints, t, q, held), CELL)  # the same knots, held: accepted
    assert n == 10
