"""The spline between the knots stays within the joints' limits. A C2 spline through knots that come to rest on
a limit dips past it between them (the steep S's exit: the boom 2.2 µm below its retracted end, which the cell's
limit guard held as a fault after the last ring). The planner keeps its knots LIMIT_INSET of each joint's range
inside the limits and checks the spline itself (``spline.position_range``); a plan whose spline leaves a limit
is refused at load, naming the joint and the interval, before anything moves."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ductpaint.cell import load_cell
from ductpaint.plans import spline
from ductpaint.plans.errors import PlanError
from ductpaint.plans.jointsolve import LIMIT_INSET
from ductpaint.plans.planfile import JointSpec, Plan, check_against_cell
from ductpaint.plans.timing import c2_spline

CELL = load_cell("config/cell.yaml")


def _resting_on(limit: float, approach: list[float], rest: int, n: int = 10):
    """Knots of the cell's joints, mid-range, but for j1: coming down to ``limit`` and resting there."""
    q1 = np.array([*approach, *([limit] * rest)])
    t = np.arange(q1.size, dtype=float) * 5.0
    q = np.tile(np.array([0.5 * (j.position_min + j.position_max) for j in CELL.joints]), (t.size, 1))
    q[:, 0] = q1
    return t, q


def test_a_plan_whose_spline_dips_past_a_limit_between_its_knots_is_refused_before_anything_moves():
    j1 = CELL.joints[0]
    lo_j = j1.position_min
    t, q = _resting_on(lo_j, [lo_j + x for x in (0.4, 0.25, 0.12, 0.04)], 4)
    _, qd = c2_spline(t, q)
    assert np.all(q[:, 0] >= lo_j)  # every knot is within the limits …
    lo, _ = spline.position_range(t, spline.coefficients(t, q, qd))
    assert lo[:, 0].min() < lo_j - 1e-5  # … the spline between them is not
    joints = JointSpec.from_cell(CELL)
    with pytest.raises(PlanError, match=rf"joint {j1.name} between t = [0-9.]+ and [0-9.]+ s: the spline between "
                                        r"the knots reaches -[0-9.e-]+ m, outside its limits"):
        check_against_cell(Plan("dip", joints, t, q, qd), CELL)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_the_range_of_each_interval_is_the_sampled_splines(seed):
    rng = np.random.default_rng(seed)
    m, n = int(rng.integers(3, 14)), 3
    Q = rng.uniform(-1.0, 2.0, size=(m, n))
    Q[rng.random((m, n)) < 0.3] = -1.0  # knots resting on a bound, as the IK leaves them
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.05, 1.0, m - 1))])
    _, qd = c2_spline(t, Q)
    c = spline.coefficients(t, Q, qd)
    lo, hi = spline.position_range(t, c)
    x = np.linspace(0.0, 1.0, 401)
    for k in range(m - 1):
        xs = (x * (t[k + 1] - t[k]))[:, None]
        v = c.c0[k] + xs * (c.c1[k] + xs * (c.c2[k] + xs * c.c3[k]))
        assert np.all(v.min(axis=0) >= lo[k] - 1e-12) and np.all(v.max(axis=0) <= hi[k] + 1e-12)
        assert np.allclose(v.min(axis=0), lo[k], atol=1e-4) and np.allclose(v.max(axis=0), hi[k], atol=1e-4)


def test_a_planned_arm_keeps_its_knots_inside_the_limits_and_its_spline_within_them():
    from ductpaint.plans.jointplan import JointPlanSettings, plan_joints
    from ductpaint.plans.process import load_process
    from ductpaint.plans.tasks import plan_tasks
    from tests.plans.p1_ducts import PROCESS_YAML, straight

    duct = straight(length=0.35)
    proc = load_process(PROCESS_YAML)
    # the boom base 1.7 m behind the inlet: on the way in and out the boom rests on its retracted end
    plan = plan_joints(plan_tasks(duct, proc), duct, CELL, proc, settings=JointPlanSettings(behind_m=1.7))
    lo, hi = plan.trajectory().position_range()
    for i, j in enumerate(CELL.joints):
        span = j.position_max - j.position_min
        assert plan.q[:, i].min() >= j.position_min + LIMIT_INSET * span * (1 - 1e-9)
        assert plan.q[:, i].max() <= j.position_max - LIMIT_INSET * span * (1 - 1e-9)
        assert lo[:, i].min() >= j.position_min and hi[:, i].max() <= j.position_max
    # the boom comes to rest on its (inset) retracted end: where a C2 spline through the limit itself would dip
    j1 = CELL.joints[0]
    assert plan.q[:, 0].min() == pytest.approx(j1.position_min + LIMIT_INSET * (j1.position_max - j1.position_min),
                                               abs=1e-9)
    check_against_cell(plan, CELL)
    assert math.isfinite(plan.duration_s)
