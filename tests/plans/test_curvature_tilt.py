"""Curvature compensation by a tilt of the spray axis (issue 15, item 2; plans/tasks.py spray_pose): on a plate,
interlaced rings that curve within the wall get the straight rings' film back by the 3-D model; on the
reference duct the tilt follows the rings' geodesic curvature, about the spray centre, within the allowed
angle."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ductpaint.plans import spray3d
from ductpaint.plans.duct import load_duct
from ductpaint.plans.errors import PlanError
from ductpaint.plans.interlacing import choose
from ductpaint.plans.process import Process, parse_process
from ductpaint.plans.rings import RingPath, geodesic_curvature
from ductpaint.plans.tasks import plan_tasks, spray_pose
from tests.plans.p1_ducts import straight

PROC = Process()
WIDTH_Y = 0.5  # the plate's extent along the rings [m]
START_X = 0.3  # the first ring's distance from the plate's edge [m]


def _arc_path(r: float, kappa: float, proc: Process) -> RingPath:
    """A ring on the plate z = 0 at distance r from the first edge line: straight (κ = 0) or an arc about a centre
    1/κ upstream of the first ring, the spray centre sampled every cycle at the base speed."""
    y = np.arange(-0.1, WIDTH_Y + 0.1, proc.base_speed_m_s * spray3d.CYCLE_S)
    if kappa:
        radius = 1.0 / kappa + r
        phi = (y - WIDTH_Y / 2) / radius
        wall = np.column_stack([-1.0 / kappa + radius * np.cos(phi), WIDTH_Y / 2 + radius * np.sin(phi), 0 * y])
    else:
        wall = np.column_stack([np.full_like(y, r), y, 0 * y])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(wall, axis=0), axis=1))])
    tangent = np.gradient(wall, arc, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.tile([0.0, 0.0, 1.0], (y.size, 1))
    across = np.cross(tangent, normal)
    across *= np.sign(across[:, :1])  # downstream: away from the centre of curvature
    return RingPath(None, 1, wall[:, 0], y, wall, normal, tangent, across, arc)


def interlaced_film_on_a_plate(kappa: float, tilt_max_deg: float, rings: int = 5) -> tuple[float, float]:
    """The 3-D film of interlaced rings (the planner's pair) that curve by κ within a plate: the largest
    deviations above and below its mean along the line through the rings' middles, the outer rings left out."""
    proc = dataclasses.replace(PROC, tilt_max_rad=math.radians(tilt_max_deg))
    c, d = choose()
    pitch, offset = proc.width_m * (1 - d), proc.width_m * c
    wall = spray3d.Wall.flat(START_X + (rings - 1) * pitch + offset + 0.3, WIDTH_Y, 0.6)
    t, origin, rot = [], [], []
    t0 = 0.0
    for r in sorted([START_X + k * pitch for k in range(rings)] + [START_X + k * pitch + offset for k in range(rings)]):
        path = _arc_path(r, kappa, proc)
        noz, axis, pattern = spray_pose(path, proc)
        t.append(t0 + path.arc / proc.base_speed_m_s)
        t0 = t[-1][-1] + 1.0
        origin.append(noz)
        rot.append(np.stack([pattern, np.cross(axis, pattern), axis], axis=2))
    k = sum(len(x) for x in t)
    poses = spray3d.Poses(np.concatenate(t), np.concatenate(origin), np.concatenate(rot),
                          np.full(k, proc.flux_l_min), np.full(k, spray3d.CYCLE_S))
    h = spray3d.deposit(wall, poses, proc)
    g = wall.grid
    x = g.s
    f = h[(x > START_X + pitch) & (x < START_X + (rings - 2) * pitch), round(WIDTH_Y / 2 / g.dtheta)]
    m = f.mean()
    return float(f.max() / m - 1), float(1 - f.min() / m)


def test_the_tilt_gives_curved_rings_the_film_of_straight_ones():
    """At κg = 1.2 /m (the reference's fillets) the curved rings' film is 1.6 points thinner than straight
    rings' (their profiles skew); tilting the axis by atan(h0 κg / 4) brings it back to within 0.15 points."""
    pos0, neg0 = interlaced_film_on_a_plate(0.0, 5.0)
    pos, neg = interlaced_film_on_a_plate(1.2, 0.0)
    pos_t, neg_t = interlaced_film_on_a_plate(1.2, 5.0)
    assert neg > neg0 + 0.012 and pos > pos0 + 0.01, (pos, neg, pos0, neg0)
    assert abs(neg_t - neg0) < 0.0015 and abs(pos_t - pos0) < 0.0015, (pos_t, neg_t, pos0, neg0)


def _rings(duct, proc):
    tp = plan_tasks(duct, proc)
    return tp, [slice(seg.i_start, seg.i_end + 1) for seg in tp.rings]


def test_on_the_reference_duct_the_axis_tilts_towards_the_centre_of_the_rings_curvature(reference_duct):
    from ductpaint.plans.rings import ring_path

    tp, rings = _rings(reference_duct, PROC)
    worst = 0.0
    for sl in rings:
        spot, axis, across = tp.spot[sl], tp.axis[sl], tp.pattern[sl]
        normal = reference_duct.wall_normal(*reference_duct.wall_coords(spot)[:2])
        tilt = np.arccos(np.clip(-np.sum(axis * normal, axis=1), -1, 1))
        worst = max(worst, float(tilt.max()))
        # about the spray centre: the standoff along the axis is the process's
        assert np.allclose(tp.nozzle[sl] + PROC.standoff_m * axis, spot, atol=1e-9)
        # the pattern's long axis stays across the stroke, at right angles to the spray axis
        assert np.abs(np.sum(across * axis, axis=1)).max() < 1e-9
    assert math.radians(2.0) < worst <= PROC.tilt_max_rad + 1e-9  # the fillets' κg reaches 1.1 /m
    # every ring (the most curved: through the lower-right fillet of the second bend): angle and side from κg
    most = 0.0
    for seg in tp.rings:
        sl = slice(seg.i_start, seg.i_end + 1)
        path = ring_path(reference_duct, tp_plane(reference_duct, seg), PROC.samples_per_ring, seg.direction)
        kg = geodesic_curvature(path, PROC.pattern_length_m)
        alpha = np.arctan2(np.sum(tp.axis[sl] * path.across, axis=1), -np.sum(tp.axis[sl] * path.normal, axis=1))
        assert np.allclose(alpha, np.arctan(PROC.standoff_m * kg / 4), atol=1e-9)
        most = max(most, float(np.abs(kg).max()))
    assert most > 1.0


def tp_plane(duct, seg):
    from ductpaint.plans.rings import RingPlane

    point = np.array(seg.plane_point)
    return RingPlane(point, np.array(seg.plane_normal), float(duct.locate(point)))


def test_the_tilt_is_held_within_the_allowed_angle_and_off_at_zero(reference_duct):
    tp1, rings = _rings(reference_duct, dataclasses.replace(PROC, tilt_max_rad=math.radians(1.0)))
    tp0, _ = _rings(reference_duct, dataclasses.replace(PROC, tilt_max_rad=0.0))
    for tp, most in ((tp1, math.radians(1.0)), (tp0, 0.0)):
        for sl in rings:
            normal = reference_duct.wall_normal(*reference_duct.wall_coords(tp.spot[sl])[:2])
            tilt = np.arccos(np.clip(-np.sum(tp.axis[sl] * normal, axis=1), -1, 1))
            assert tilt.max() <= most + 1e-3  # arccos near 1: the normal recomputed from the spot
    assert parse_process({"spray": {"tilt_max_deg": 3}}).tilt_max_rad == pytest.approx(math.radians(3))
    with pytest.raises(PlanError, match=r"spray.tilt_max_deg: must be <= 15, got 20"):
        parse_process({"spray": {"tilt_max_deg": 20}})


def test_a_straight_cylinder_has_no_tilt():
    duct = straight()
    tp, rings = _rings(duct, PROC)
    for sl in rings:
        normal = duct.wall_normal(*duct.wall_coords(tp.spot[sl])[:2])
        assert np.abs(np.sum(tp.axis[sl] * normal, axis=1) + 1).max() < 1e-6


@pytest.fixture(scope="module")
def reference_duct():
    return load_duct("config/duct-s.yaml")
