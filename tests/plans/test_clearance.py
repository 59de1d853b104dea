"""Clearance between the arm's capsules and a duct wall of known radius."""

import math

import numpy as np
import pytest

from ductpaint.plans.clearance import Clearance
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
