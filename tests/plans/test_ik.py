"""The intertwining objective and the gradient-projection IK on ducts of known geometry."""

import math

import numpy as np
import pytest

from ductpaint.plans.ik import IKSettings, IKSolver, Target
from ductpaint.plans.intertwining import Centreline, Intertwining, Weights
from ductpaint.plans.robot import load_robot
from tests.plans._p2_ducts import s_duct, straight_tube


@pytest.fixture(scope="module")
def bend():
    duct = s_duct()
    robot = load_robot(duct)
    return duct, robot, Centreline(duct)


def _inside_config(robot, rng):
    q = rng.uniform(robot.lower, robot.upper)
    q[:3] = rng.uniform(0.4, 0.9, 3)
    q[[3, 4, 6, 8]] *= 0.3  # moderate bends: key points in the duct
    return q


def test_centreline_table_matches_the_duct(bend):
    duct, _, cl = bend
    pts = np.random.default_rng(0).uniform([0.1, -0.2, -0.2], [2.9, 0.4, 0.2], (50, 3))
    assert cl.check(pts) < 2e-4
    s = cl.locate(pts)
    assert np.allclose(cl.frames(s)[0], np.array([duct.centre(x) for x in s]), atol=2e-4)


@pytest.mark.parametrize("weights", [Weights(), Weights(1.0, 2.0, 0.5)])
def test_gradient_of_G_matches_finite_differences(bend, weights):
    _, robot, cl = bend
    G = Intertwining(robot, cl, weights)
    rng = np.random.default_rng(1)
    for _ in range(3):
        q = _inside_config(robot, rng)
        g0, grad = G.value_and_gradient(q)
        h = 1e-6
        fd = np.array([(G.value(q + h * e) - G.value(q - h * e)) / (2 * h) for e in np.eye(10)])
        assert np.allclose(grad, fd, rtol=2e-3, atol=2e-4 * max(1.0, np.abs(fd).max()))
        assert g0 == pytest.approx(G.value(q))


def test_null_space_motion_leaves_the_nozzle_pose_unchanged_to_first_order(bend):
    _, robot, cl = bend
    ik = IKSolver(robot, Intertwining(robot, cl))
    q = _inside_config(robot, np.random.default_rng(2))
    robot.update(q, jacobians=True)
    T = robot.nozzle().copy()
    J1, *_ = ik._task(Target(T.translation, T.rotation[:, 2]))
    _, _, Vt = np.linalg.svd(J1)
    Z = Vt[5:].T  # null space of the 5-D task (position + spray axis)
    v = Z @ np.random.default_rng(3).normal(size=5)
    v /= np.linalg.norm(v)
    errs = []
    for eps in (1e-2, 1e-3):
        T1 = robot.nozzle(q + eps * v)
        ep = np.linalg.norm(T1.translation - T.translation)
        ea = math.acos(min(1.0, float(T1.rotation[:, 2] @ T.rotation[:, 2])))
        errs.append(ep + ea)
    # second order: ten times smaller a step gives about a hundred times smaller an error
    assert errs[1] < errs[0] / 50
    assert errs[1] < 1e-5


def _ring(duct, s, n=200, direction=1, standoff=0.16):
    c, t, nn, b = duct.frame(s)
    roll = direction * np.linspace(-math.pi, math.pi, n)
    radial = np.cos(roll)[:, None] * nn - np.sin(roll)[:, None] * b
    return c + (0.4 - standoff) * radial, radial, np.repeat(t[None], n, 0)


def test_ik_tracks_a_ring_and_keeps_the_arm_on_the_centreline_of_a_straight_tube():
    duct = straight_tube()
    robot = load_robot(duct)
    G = Intertwining(robot, Centreline(duct))
    ik = IKSolver(robot, G, IKSettings(roll_weight=0.5))  # hold the pattern's roll as a secondary task
    P, A, X = _ring(duct, 1.0)
    q = np.zeros(10)
    q[:3] = 0.3
    q[[5, 7, 9]] = math.pi / 3  # hose twist +180°: the ring turns it to −180°
    q = ik.reach(q, Target(P[0], A[0], X[0]))
    q = ik.relax(q, Target(P[0], A[0], X[0]))
    res = ik.track(q, P, A, X)
    assert res.pos_err_m.max() < 1e-4 and res.axis_err_rad.max() < 1e-4
    assert np.degrees(np.abs(res.roll_dev_rad)).max() < 1.0
    d = np.array([G.distances(qq) for qq in res.q[::10]])
    gun = [i for i, n in enumerate(robot.keypoint_names) if "gun" in n]
    rest = [i for i in range(d.shape[1]) if i not in gun]
    # the gun's head necessarily reaches out to the nozzle (0.24 m from the axis); the arm stays near it
    assert d[:, rest].max() < 0.13
    assert np.all(np.abs(robot.hose_twist(res.q)) <= robot.hose_limit_rad + 1e-9)


def test_without_the_null_space_term_the_arm_is_not_held_centred():
    duct = straight_tube()
    robot = load_robot(duct)
    G = Intertwining(robot, Centreline(duct))
    P, A, X = _ring(duct, 1.0)
    q0 = np.zeros(10)
    q0[:3] = 0.3
    q0[[3, 4, 6]] = [0.5, -0.5, 0.6]  # start well off-centre
    q0[[5, 7, 9]] = math.pi / 3
    out = {}
    for mode in ("intertwining", "none"):
        ik = IKSolver(robot, G, IKSettings(mode=mode))
        q = ik.reach(q0.copy(), Target(P[0], A[0], X[0]))
        res = ik.track(q, P, A, X)
        out[mode] = max(G.value(qq) for qq in res.q[100:])
    assert out["intertwining"] < 0.95 * out["none"]


def test_unknown_mode_is_refused():
    from ductpaint.plans.errors import PlanError

    with pytest.raises(PlanError, match="IK mode"):
        IKSettings(mode="magic")
