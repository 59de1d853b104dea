"""Ring paths: count and spacing on a straight duct, direction and hose limit, the gun on the wall normal."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ductpaint.plans.duct import load_duct
from ductpaint.plans.errors import PlanError
from ductpaint.plans.process import Process
from ductpaint.plans.rings import ring_path, ring_planes, ring_span, wall_pitch_ratio
from ductpaint.plans.tasks import plan_tasks
from tests.plans.p1_ducts import DUCT_YAML, straight


@pytest.fixture(scope="module")
def duct():
    return load_duct(DUCT_YAML)


@pytest.fixture(scope="module")
def plan(duct):
    return plan_tasks(duct, Process())


@pytest.mark.parametrize("method", ["normal", "parallel"])
def test_ring_count_and_spacing_on_a_straight_duct(method):
    d = straight(0.4, 2.0)
    pitch, offset = 0.16, 0.04
    a, b = ring_planes(d, pitch, offset, method)
    assert len(a) == math.floor(2.0 / pitch) + 1  # from the inlet edge to the last that fits
    s_a = np.array([p.s_centre for p in a])
    np.testing.assert_allclose(np.diff(s_a), pitch, atol=1e-9)
    np.testing.assert_allclose([p.s_centre for p in b], s_a[: len(b)] + offset, atol=1e-9)
    for p in a + b:
        np.testing.assert_allclose(p.normal, [1, 0, 0], atol=1e-9)  # normal planes on a straight duct
        lo, hi = ring_span(d, p)
        assert hi - lo < 1e-9


def test_wall_pitch_in_the_bends_by_method(duct):
    pitch, offset = 0.231 * 0.7, 0.04
    spreads, offsets = {}, {}
    for method in ("normal", "parallel", "offset"):
        a, b = ring_planes(duct, pitch, offset, method)
        worst = worst_b = 0.0
        for k in range(len(a) - 1):
            path = ring_path(duct, a[k], 200, 1)
            r = wall_pitch_ratio(duct, path, pitch, None, a[k + 1])
            worst = max(worst, float(np.max(np.abs(r - 1))))
            if k < len(b):
                rb = wall_pitch_ratio(duct, path, offset, None, b[k])
                worst_b = max(worst_b, float(np.max(np.abs(rb - 1))))
        spreads[method], offsets[method] = worst, worst_b
    assert spreads["normal"] > 0.08  # rings normal to the centreline: about ±8 % or more in the bends
    assert spreads["parallel"] < 0.03
    assert spreads["offset"] < 0.025  # ±0.1 % in the S, up to ±2 % on the last rings (the ring is smoothed)
    assert offsets["parallel"] < 0.03 and offsets["offset"] < 0.02  # pass B sits C on from A (to < 1 mm)
    a, _ = ring_planes(duct, pitch, offset, "parallel")
    angles = [math.degrees(math.atan2(p.normal[2], p.normal[0])) for p in a]
    assert max(abs(x) for x in angles) < 3.0  # planes stay (nearly) parallel to the inlet across the S


def test_wall_offset_rings_are_closed_smooth_curves(duct):
    a, _ = ring_planes(duct, 0.16, 0.04, "offset")
    assert a[0].table is None  # the first ring is the inlet's normal plane
    for ring in a[1:]:
        assert ring.table is not None and ring.table.min() >= 0.0 and ring.table.max() <= duct.length_m
        path = ring_path(duct, ring, 400, 1)
        np.testing.assert_allclose(path.wall[0], path.wall[-1], atol=1e-9)
        turn = np.degrees(np.arccos(np.clip(np.sum(path.tangent[1:] * path.tangent[:-1], axis=1), -1, 1)))
        assert turn.max() < 3.0  # no kinks: at most 3° between samples 6 mm apart


def test_bad_ring_parameters():
    d = straight()
    with pytest.raises(PlanError, match="pitch"):
        ring_planes(d, 0.0, 0.0)
    with pytest.raises(PlanError, match="offset"):
        ring_planes(d, 0.1, 0.2)
    with pytest.raises(PlanError, match="unknown ring method"):
        ring_planes(d, 0.1, 0.02, "spiral")


def test_rings_alternate_and_the_hose_stays_within_its_limit(plan):
    rings = plan.rings
    assert [r.direction for r in rings] == [1 if i % 2 == 0 else -1 for i in range(len(rings))]
    assert [r.pass_ for r in rings] == ["A"] * plan.figures["rings_pass_a"] + ["B"] * plan.figures["rings_pass_b"]
    roll = plan.roll
    assert roll.max() - roll.min() <= plan.process.hose_limit_rad
    assert np.max(np.abs(roll)) <= math.pi + 1e-9
    assert np.max(np.abs(np.diff(roll))) < math.radians(2.0)  # continuous: no unwinding jumps
    for r in rings:
        sweep = plan.roll[r.i_end] - plan.roll[r.i_start]
        assert sweep == pytest.approx(2 * math.pi * r.direction)  # one full turn, once


def test_a_hose_limit_below_one_turn_is_refused():
    with pytest.raises(PlanError, match="hose limit 300° is less than one turn"):
        plan_tasks(straight(), Process(hose_limit_rad=math.radians(300.0)))


def test_gun_axis_is_the_inward_wall_normal_at_the_standoff(plan, duct):
    """On the normal, or tilted from it across the stroke by the curvature tilt (at most the allowed angle;
    tests/plans/test_curvature_tilt.py has its size), the spray centre on the wall at the standoff."""
    on = plan.gun_on | np.isin(np.arange(plan.t.size), [r.i_end for r in plan.rings])
    spot, noz, axis = plan.spot[on], plan.nozzle[on], plan.axis[on]
    s, th, rho = duct.wall_coords(spot)
    np.testing.assert_allclose(rho, duct.radius(s, th)[0], atol=1e-7)  # the spray centre is on the wall
    np.testing.assert_allclose(np.linalg.norm(noz - spot, axis=1), plan.process.standoff_m, atol=1e-9)
    np.testing.assert_allclose(noz, spot - plan.process.standoff_m * axis, atol=1e-9)
    normal = duct.wall_normal(s, th)
    tilt = np.arccos(np.clip(-np.sum(axis * normal, axis=1), -1.0, 1.0))
    assert tilt.max() <= plan.process.tilt_max_rad + 1e-3
    # the tilt is across the stroke: the axis stays in the plane of the normal and the pattern's long axis
    across = plan.pattern[on] - np.sum(plan.pattern[on] * normal, axis=1)[:, None] * normal
    along = np.cross(normal, across / np.linalg.norm(across, axis=1)[:, None])
    assert np.abs(np.sum(axis * along, axis=1)).max() < 1e-3
    assert duct.inside(noz, margin_m=0.05).all()
    # the pattern's long axis lies in the wall, across the stroke
    np.testing.assert_allclose(np.sum(plan.pattern[on] * axis, axis=1), 0.0, atol=1e-6)


def test_ring_samples_are_dense_and_evenly_spaced(plan):
    for r in plan.rings:
        n = r.i_end - r.i_start
        assert n == plan.process.samples_per_ring
        step = np.linalg.norm(np.diff(plan.spot[r.i_start:r.i_end + 1], axis=0), axis=1)
        assert step.max() / step.min() < 1.02
        np.testing.assert_allclose(plan.spot[r.i_start], plan.spot[r.i_end], atol=1e-9)  # closed


def test_default_rings_are_smooth_in_the_wall(plan):
    assert plan.process.ring_method == "parallel-speed"
    for r in plan.rings:
        sl = plan.ring_samples(r.ring)
        T = np.diff(plan.spot[sl], axis=0)
        step = np.linalg.norm(T, axis=1)
        T /= step[:, None]
        dT = np.diff(T, axis=0)
        A = plan.axis[sl][1:-1]
        geodesic = np.linalg.norm(dT - np.sum(dT * A, axis=1)[:, None] * A, axis=1) / step[1:]
        assert geodesic.max() < 2.0  # [1/m]: the ring bends gently within the wall, seam included
