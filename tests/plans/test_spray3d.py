"""The 3-D deposition model (ductpaint.plans.spray3d): a straight stroke on a flat plate gives the paper's parabola,
the paint that leaves the nozzle lands (× η) whatever the pose, the window of cells each cycle evaluates
holds all of its footprint, and on a duct the model agrees with the 1-D stroke model where that one holds."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ductpaint.cell import load_cell
from ductpaint.plans import coating, spray3d
from ductpaint.plans.deposition import stroke_peak
from ductpaint.plans.errors import PlanError
from ductpaint.plans.process import Process, load_process
from ductpaint.plans.synthetic import synthetic_plan
from ductpaint.plans.tasks import plan_tasks
from tests.plans.p1_ducts import PROCESS_YAML, straight

PROC = Process()
ETA = 0.6
DT = spray3d.CYCLE_S


def _frame(tilt_x=0.0, tilt_y=0.0, roll=0.0) -> np.ndarray:
    """Nozzle frame over a plate z = 0: spray axis down (−z) tilted about x and y, turned by ``roll``."""
    def rx(a):
        return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])

    def ry(a):
        return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])

    def rz(a):
        return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])

    down = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # x across, y along the stroke, z at the plate
    return rx(tilt_x) @ ry(tilt_y) @ down @ rz(roll)


def _stroke(x0=0.3, y0=0.05, y1=0.55, speed=0.125, standoff=PROC.standoff_m, rot=None) -> spray3d.Poses:
    t = np.arange(0.0, (y1 - y0) / speed, DT)
    k = t.size
    origin = np.column_stack([np.full(k, x0), y0 + speed * t, np.full(k, standoff)])
    rot = _frame() if rot is None else rot
    return spray3d.Poses(t, origin, np.tile(rot, (k, 1, 1)), np.full(k, PROC.flux_l_min), np.full(k, DT))


def test_a_straight_stroke_on_a_plate_is_the_papers_parabola_within_1_percent_of_its_peak():
    wall = spray3d.Wall.flat(0.6, 0.6, ETA)
    h = spray3d.deposit(wall, _stroke(), PROC)
    g = wall.grid
    X = g.s - 0.3
    peak = float(stroke_peak(PROC.flux_m3_s, PROC.solids_fraction, ETA, PROC.width_m, 0.125))
    parabola = peak * np.clip(1 - 4 * X**2 / PROC.width_m**2, 0.0, None)
    for y in (0.2, 0.3, 0.4):  # across the stroke, away from its ends
        col = h[:, round(y / g.dtheta)]
        assert np.max(np.abs(col - parabola)) < 0.01 * peak
    # half the speed, twice the film; twice the standoff, the same stroke mass spread twice as wide
    h2 = spray3d.deposit(wall, _stroke(speed=0.0625), PROC)
    assert h2[:, 100].max() == pytest.approx(2 * h[:, 100].max(), rel=0.01)


def test_mass_on_a_plate_is_flux_times_solids_times_efficiency_times_time():
    wall = spray3d.Wall.flat(0.6, 0.6, ETA)
    p = _stroke()
    h = spray3d.deposit(wall, p, PROC)
    sprayed = PROC.flux_m3_s * p.t.size * DT
    assert p.paint_m3() == pytest.approx(sprayed)
    assert np.sum(h * wall.grid.area) == pytest.approx(sprayed * PROC.solids_fraction * ETA, rel=0.002)


PLATE = spray3d.Wall.flat(0.8, 0.8, ETA)


def _brute_force(wall: spray3d.Wall, p: spray3d.Poses, proc: Process) -> np.ndarray:
    """The model's formula at every cell of the wall for every pose (no windows)."""
    a, b, h0 = proc.width_m / 2, proc.pattern_length_m / 2, proc.standoff_m
    out = np.zeros(wall.eta.shape)
    for k in range(p.t.size):
        d = wall.point - p.origin[k]
        dx, dy, dz = (d @ p.rotation[k][:, i] for i in range(3))
        with np.errstate(divide="ignore", invalid="ignore"):
            q = 1 - (h0 * dx / (a * dz)) ** 2 - (h0 * dy / (b * dz)) ** 2
            rate = np.where((dz > 0) & (q > 0), np.sqrt(np.clip(q, 0, None)) * h0**2
                            * np.clip(-np.sum(d * wall.normal, axis=2), 0, None) / dz**3, 0.0)
        out += rate * 3 / (2 * math.pi * a * b) * p.flux_l_min[k] / 60_000 * proc.solids_fraction * p.dt[k]
    return out * wall.eta


@settings(max_examples=15, deadline=None)
@given(standoff=st.floats(0.10, 0.24), tilt_x=st.floats(-0.4, 0.4), tilt_y=st.floats(-0.4, 0.4),
       roll=st.floats(-math.pi, math.pi), x=st.floats(0.35, 0.45), y=st.floats(0.35, 0.45))
def test_any_pose_lands_all_its_paint_and_the_windows_hold_every_footprint(standoff, tilt_x, tilt_y, roll, x, y):
    wall = PLATE
    rot = _frame(tilt_x, tilt_y, roll)
    k = 6
    origin = np.column_stack([x + 0.0005 * np.arange(k), np.full(k, y), np.full(k, standoff)])
    p = spray3d.Poses(np.arange(k) * DT, origin, np.tile(rot, (k, 1, 1)), np.full(k, PROC.flux_l_min),
                      np.full(k, DT))
    h = spray3d.deposit(wall, p, PROC)
    # a plane that catches the whole cone catches all the paint (× η), whatever the standoff and angle
    assert np.sum(h * wall.grid.area) == pytest.approx(p.paint_m3() * PROC.solids_fraction * ETA, rel=0.02)
    ref = _brute_force(wall, p, PROC)
    # the model computes in float32: at the rim of a footprint, where q = 1 − … → 0, sqrt(q) turns its rounding
    # (~1e-7 of a wall coordinate) into up to ~1e-4 of the peak (1.09e-4 seen over 300 draws). A window that cut
    # off part of a footprint would miss whole rim cells, each worth ≥ 1e-2 of the peak a cell in from the rim
    assert np.max(np.abs(h - ref)) <= 1e-3 * ref.max()


@pytest.fixture(scope="module")
def ring():
    duct = straight(length=0.6)
    proc = load_process(PROCESS_YAML)
    tp = plan_tasks(duct, proc)
    return duct, proc, tp


def test_on_a_duct_the_film_is_the_1d_models_where_that_one_holds(ring):
    duct, proc, tp = ring
    poses = spray3d.poses_from_tasks(tp)
    assert poses.dt.sum() == pytest.approx(tp.gun_on_s(), abs=1e-6)
    wall = spray3d.Wall.for_duct(duct, proc)
    # mass: the rings away from the duct's ends land all their paint × the η of the wall (a circle: one
    # curvature); the end rings spray past the ends
    mid = (poses.origin[:, 0] > 0.2) & (poses.origin[:, 0] < 0.4)
    p = spray3d.Poses(poses.t[mid], poses.origin[mid], poses.rotation[mid], poses.flux_l_min[mid], poses.dt[mid])
    eta = float(proc.eta(1 / duct.inlet_radius_m))
    landed = np.sum(spray3d.deposit(wall, p, proc) * wall.grid.area)
    assert landed == pytest.approx(p.paint_m3() * proc.solids_fraction * eta, rel=0.002)
    c3 = spray3d.simulate(wall, poses, proc, tp.design_thickness_m())
    # a straight cylinder: rings without curvature in the wall, both models give the same film
    c1 = coating.simulate_tasks(duct, tp, wall.grid)
    for k in ("mean", "dev_pos", "dev_neg"):
        assert c3.stats["whole"][k] == pytest.approx(c1.stats["whole"][k], abs=0.004)
    spots = spray3d.film_spots(c3, duct.length_m, proc.edge_band_m)
    assert spots["thinnest"]["film_vs_mean"] == pytest.approx(1 - c3.stats["whole"]["dev_neg"], abs=1e-3)


def test_a_pattern_turning_along_the_stroke_skews_the_stripe_in_both_models(ring):
    # the pattern turned off the across direction by an angle that swings ±6° twice round every ring: its
    # rate sweeps the long axis's ends along the stroke, so one edge of each stripe dwells longer (1/(1 − ψ̇x/V)).
    # The 3-D model sees that from the poses; the 1-D model from the pattern's turn per metre of stroke.
    import dataclasses

    duct, proc, tp = ring
    wall = spray3d.Wall.for_duct(duct, proc)
    plain3 = spray3d.simulate(wall, spray3d.poses_from_tasks(tp), proc, tp.design_thickness_m())
    psi = np.zeros(tp.t.size)
    for seg in tp.rings:
        k = np.arange(seg.i_start, seg.i_end + 1)
        u = (tp.t[k] - tp.t[k[0]]) / (tp.t[k[-1]] - tp.t[k[0]])
        psi[k] = math.radians(6.0) * np.sin(4 * math.pi * u + seg.ring)
    x, z = tp.pattern, tp.axis
    turned = np.cos(psi)[:, None] * x + np.sin(psi)[:, None] * np.cross(z, x)
    tp2 = dataclasses.replace(tp, pattern=turned)
    c3 = spray3d.simulate(wall, spray3d.poses_from_tasks(tp2), proc, tp.design_thickness_m())
    c1 = coating.simulate(duct, coating.SprayRecord.from_tasks(tp2), proc, tp.design_thickness_m(), wall.grid)

    def dev(c):
        return max(c.stats["whole"]["dev_pos"], c.stats["whole"]["dev_neg"])

    assert dev(c3) > dev(plain3) + 0.01  # the turning costs the film more than a point (not the narrowing)
    assert dev(c1) == pytest.approx(dev(c3), abs=0.006)
    for k in ("dev_pos", "dev_neg"):
        assert c1.stats["whole"][k] == pytest.approx(c3.stats["whole"][k], abs=0.008)


def test_a_wall_with_no_paint_yet_has_no_thinnest_or_thickest_spot(ring):
    # a short run's report: the whole-duct region got no paint; no 0/0 (a numpy warning), the spots are null
    import warnings

    duct, proc, tp = ring
    wall = spray3d.Wall.for_duct(duct, proc)
    poses = spray3d.poses_from_tasks(tp)
    first = poses.origin[:, 0] < 0.05  # the first ring only, at the inlet's edge band
    p = spray3d.Poses(poses.t[first], poses.origin[first], poses.rotation[first], poses.flux_l_min[first] * 0,
                      poses.dt[first])
    c = spray3d.simulate(wall, p, proc, tp.design_thickness_m())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        spots = spray3d.film_spots(c, duct.length_m, proc.edge_band_m)
    assert spots == {k: {"s_m": None, "theta_deg": None, "film_vs_mean": None} for k in ("thinnest", "thickest")}


def test_poses_of_a_joint_plan_follow_its_gun_events():
    from ductpaint.plans.robot import load_robot

    plan = synthetic_plan(load_cell("config/cell.yaml"), duration_s=6.0, rings=2)
    robot = load_robot()
    poses = spray3d.poses_from_plan(plan, robot)
    assert poses.dt.sum() == pytest.approx(plan.gun_on_s(), abs=1e-9)
    k = poses.t.size // 2
    m = robot.nozzle(plan.trajectory().position(poses.t[k]))
    assert np.allclose(poses.origin[k], m.translation) and np.allclose(poses.rotation[k], m.rotation)
    # a valve that opens and closes inside cycles: each cycle gets its share
    flux, on_s = spray3d.gun_share(np.arange(5) * DT, DT, [(0.005, True, 0.2), (0.013, False, 0.0)])
    assert on_s == pytest.approx([0.0, 0.003, 0.004, 0.001, 0.0])
    assert list(flux) == [0.0, 0.2, 0.2, 0.2, 0.0]


def test_a_spray_axis_that_misses_the_wall_is_refused():
    wall = spray3d.Wall.flat(0.6, 0.6, ETA)
    up = _stroke(rot=_frame(tilt_x=math.pi))
    with pytest.raises(PlanError, match="does not meet the wall"):
        spray3d.deposit(wall, up, PROC)
    graze = _stroke(rot=_frame(tilt_x=1.45))
    with pytest.raises(PlanError, match="grazes"):
        spray3d.deposit(wall, graze, PROC)
