"""Clearance between the arm's capsules and a duct wall of known radius."""

import math

import numpy as np
import pytest

from ductpaint.plans.clearance import Clearance, WallBarrier
from ductpaint.plans.ik import IKSettings, IKSolver, Target
from ductpaint.plans.intertwining import Centreline, Intertwining
from ductpaint.plans.robot import load_robot
from tests.plans._p2_ducts import straight_tube


@pytest.fixture(scope="module")
def tube():
    duct = straight_tube(radius=0.4)
    robot = load_robot(duct)
    return robot, Clearance(robot, duct)


def test_straight_arm_on_the_axis_has_the_clearance_of_its_gun_head(tube):
    robot, cl = tube
    q = np.zeros(10)
    q[:3] = 0.7  # arm in the duct, straight along the axis
    d, link, outside, per = cl.configuration(q, all_links=True)
    assert outside == -1
    # the gun head capsule reaches 0.12 m off the axis plus its radius, the wall is at 0.4 m; the mesh's
    # chords sit up to r (1 − cos(π/128)) inside the circle
    head = robot.capsules[link]
    assert head.name == "gun_head"
    assert d == pytest.approx(0.4 - 0.12 - head.radius, abs=1e-3)
    # links on the axis: the wall radius minus their own radius
    i5 = [c.name for c in robot.capsules].index("link5")
    assert per[i5] == pytest.approx(0.4 - robot.capsules[i5].radius, abs=1e-3)


def test_bounded_search_finds_the_same_minimum_as_measuring_everything(tube):
    _, cl = tube
    rng = np.random.default_rng(5)
    for _ in range(10):
        q = np.zeros(10)
        q[:3] = rng.uniform(0.7, 1.0, 3)
        q[3:] = rng.uniform(-0.4, 0.4, 7)
        d_fast, _, _, _ = cl.configuration(q)
        _, _, _, per = cl.configuration(q, all_links=True)
        assert d_fast == pytest.approx(per.min(), abs=1e-9)
    Q = np.array([np.r_[rng.uniform(0.7, 1.0, 3), rng.uniform(-0.3, 0.3, 7)] for _ in range(20)])
    res = cl.check(Q)
    assert np.allclose(res.min_m, [cl.configuration(q)[0] for q in Q], atol=1e-9)


def test_a_link_through_the_wall_is_caught_although_the_mesh_distance_looks_clear(tube):
    robot, cl = tube
    q = np.zeros(10)
    q[:3] = 0.8  # boom tip 0.5 m into the duct
    q[3] = math.radians(90)  # the whole arm swings across the duct and out through the wall
    res = cl.check(q[None])
    assert res.outside[0] >= 0
    assert res.min_m[0] == 0.0
    name = robot.capsules[int(res.outside[0])].name
    assert name.startswith("link") or name.startswith("gun")


def test_boom_behind_the_inlet_is_in_free_space(tube):
    _, cl = tube
    q = np.zeros(10)  # retracted: the arm hangs out of the inlet, in front of the duct
    d, _, outside, _ = cl.configuration(q)
    assert outside == -1 and d > 0.1


@pytest.fixture(scope="module")
def near_wall(tube):
    """The arm bent across the tube (j4 out, j7 back, j9 out): its wrist (link6, link7) within 25 mm of the
    wall, the rest clear."""
    robot, cl = tube
    q = np.zeros(10)
    q[:3] = 0.6
    q[3], q[5], q[6], q[8] = 0.43, 0.3, -0.86, 0.43
    per = cl.configuration(q, all_links=True)[3]
    short = tuple(int(i) for i in np.flatnonzero(per < 0.04))
    assert [robot.capsules[i].name for i in short] == ["link6", "link7"]
    return q, short


def _pose_and_span(robot, cl, q, ci):
    robot.update(q)
    F = robot.capsule_frames()
    s = cl.centreline.locate(robot.capsule_segments(frames=F)[ci])
    return F[ci], float(s.min()) - 0.05, float(s.max()) + 0.05


def test_the_wall_barrier_gradient_is_that_of_the_coal_distances(tube, near_wall):
    robot, cl = tube
    q, short = near_wall
    wall = WallBarrier(cl, short, safe_m=0.04, gain=5e3)

    def barrier(q):
        per = cl.configuration(q, all_links=True)[3]
        return sum(wall.gain / 3.0 * max(0.0, wall.safe_m - per[i]) ** 3 for i in short)

    robot.update(q, jacobians=True)
    g, H = wall.gradient(robot)
    h = 1e-5
    fd = np.array([(barrier(q + e) - barrier(q - e)) / (2 * h) for e in np.eye(10) * h])
    assert abs(g[3]) > 1.0  # j4 swings the wrist toward the wall
    # the wall is a mesh of flat facets: coal's normal there is the facet's, a few per cent off the radius
    assert np.allclose(g, fd, atol=0.03 * np.abs(fd).max())
    assert np.all(np.linalg.eigvalsh(H) > -1e-9)  # Gauss-Newton: positive semi-definite
    # a wrist through the wall (where coal's normal is the crossed triangle's, pointing either way) is still
    # pushed back: swinging j4 further out only raises B
    q_in = q.copy()
    q_in[3], q_in[6], q_in[8] = 0.55, -1.1, 0.55
    assert cl.nearest(short[0], *_pose_and_span(robot, cl, q_in, short[0]))[0] < 0.0
    robot.update(q_in, jacobians=True)
    assert wall.gradient(robot)[0][3] > 1.0
    # far from the wall it is zero
    q_axis = np.zeros(10)
    q_axis[:3] = 0.6
    robot.update(q_axis, jacobians=True)
    g0, H0 = wall.gradient(robot)
    assert not g0.any() and not H0.any()


def test_the_wall_barrier_moves_the_short_links_off_the_wall_while_the_nozzle_holds(tube, near_wall):
    """Step 6's re-tune: the IK's null space with the barrier on the links found short lifts their clearance
    toward the barrier's safe distance; without it the same IK keeps the posture."""
    robot, cl = tube
    q, short = near_wall
    target = Target(robot.nozzle(q).translation.copy(), robot.nozzle(q).rotation[:, 2].copy())
    st = IKSettings(mode="posture", posture=tuple(q), centring=0.0)
    G = Intertwining(robot, Centreline(cl.duct))
    wall = WallBarrier(cl, short, safe_m=0.04, gain=5e3)
    least = {}
    for name, w in (("without", None), ("with", wall)):
        qq = IKSolver(robot, G, st, w).relax(q.copy(), target, iters=80, tol=0.0)
        assert np.linalg.norm(robot.nozzle(qq).translation - target.p) < 1e-5
        least[name] = cl.configuration(qq, all_links=True)[0]
    d0 = cl.configuration(q)[0]
    assert least["without"] == pytest.approx(d0, abs=1e-3)
    assert least["with"] > d0 + 0.01  # 21.5 → 34.9 mm (the barrier starts at 40 mm)
    assert least["with"] > 0.025
