"""The arm's pinocchio model: forward kinematics against poses worked out by hand, Jacobians against finite
differences, the URDF against the cell configuration."""

import math

import numpy as np
import pinocchio as pin
import pytest

from ductpaint.cell import load_cell
from ductpaint.plans.robot import JOINTS, URDF, load_robot

# base at the origin, boom along +x; straight arm: boom tip at q1+q2+q3, links 4..9 = 1.30 m, gun 0.10 m
# along the roll axis and 0.12 m across (+y) to the nozzle; the spray axis is the nozzle frame's z.
ARM = 0.40 + 0.35 + 0.05 + 0.30 + 0.05 + 0.15


@pytest.fixture(scope="module")
def robot():
    return load_robot()


def test_fk_straight_arm(robot):
    q = np.zeros(10)
    q[:3] = [0.1, 0.2, 0.3]
    T = robot.nozzle(q)
    assert np.allclose(T.translation, [0.6 + ARM + 0.10, 0.12, 0.0], atol=1e-12)
    assert np.allclose(T.rotation[:, 2], [0, 1, 0], atol=1e-12)  # sprays along +y
    assert np.allclose(T.rotation[:, 0], [1, 0, 0], atol=1e-12)  # pattern long axis along the boom


def test_fk_gun_roll_turns_the_spray_about_the_boom(robot):
    q = np.zeros(10)
    q[9] = math.pi / 2  # j10
    T = robot.nozzle(q)
    assert np.allclose(T.translation, [ARM + 0.10, 0.0, 0.12], atol=1e-12)
    assert np.allclose(T.rotation[:, 2], [0, 0, 1], atol=1e-12)
    # the three rolls add up about the same axis when the arm is straight
    q2 = np.zeros(10)
    q2[[5, 7, 9]] = math.pi / 6
    assert np.allclose(robot.nozzle(q2).homogeneous, robot.nozzle(q).homogeneous, atol=1e-12)


def test_fk_first_bend_swings_the_arm(robot):
    q = np.zeros(10)
    q[3] = math.pi / 2  # j4 bends about z at the boom tip
    T = robot.nozzle(q)
    assert np.allclose(T.translation, [-0.12, ARM + 0.10, 0.0], atol=1e-12)
    assert np.allclose(T.rotation[:, 2], [-1, 0, 0], atol=1e-12)
    q = np.zeros(10)
    q[4] = -math.pi / 2  # j5 bends about y, 0.40 m along
    T = robot.nozzle(q)
    L = ARM - 0.40 + 0.10
    assert np.allclose(T.translation, [0.40, 0.12, L], atol=1e-12)


def test_nozzle_jacobian_matches_finite_differences(robot):
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(robot.lower, robot.upper)
        robot.update(q, jacobians=True)
        J = robot.nozzle_jacobian().copy()
        T0 = robot.nozzle(q).copy()
        h = 1e-7
        for i in range(10):
            dq = np.zeros(10)
            dq[i] = h
            T1 = robot.nozzle(q + dq)
            assert np.allclose((T1.translation - T0.translation) / h, J[:3, i], atol=1e-5)
            w = pin.log3(T1.rotation @ T0.rotation.T) / h
            assert np.allclose(w, J[3:, i], atol=1e-5)


def test_keypoint_jacobians_match_pinocchio_and_finite_differences(robot):
    q = np.random.default_rng(4).uniform(robot.lower, robot.upper)
    robot.update(q, jacobians=True)
    J = robot.keypoint_jacobians()
    ref = np.array([pin.getFrameJacobian(robot.model, robot.data, i, pin.LOCAL_WORLD_ALIGNED)[:3]
                    for i in robot.keypoint_ids])
    assert np.allclose(J, ref, atol=1e-12)
    p0 = robot.keypoints(q)
    h = 1e-7
    for i in range(10):
        dq = np.zeros(10)
        dq[i] = h
        assert np.allclose((robot.keypoints(q + dq) - p0) / h, J[:, :, i], atol=1e-5)


def test_key_points_are_the_ends_and_middles_of_every_link(robot):
    assert len(robot.keypoint_ids) == 3 * len(robot.capsules)
    seg = robot.capsule_segments(np.zeros(10))
    kp = robot.keypoints().reshape(-1, 3, 3)
    assert np.allclose(kp[:, 0], seg[:, 0]) and np.allclose(kp[:, 2], seg[:, 1])
    assert np.allclose(kp[:, 1], seg.mean(axis=1))


def test_capsules_cover_every_link_and_the_gun(robot):
    names = [c.name for c in robot.capsules]
    assert names == ["stage1", "stage2", "stage3", "link4", "link5", "link6", "link7", "link8", "link9",
                     "gun_body", "gun_head"]
    assert all(0.03 <= c.radius <= 0.06 for c in robot.capsules)


def test_urdf_and_cell_agree():
    cell = load_cell("config/cell.yaml")
    model = pin.buildModelFromUrdf(str(URDF))
    assert tuple(model.names[1:]) == JOINTS == cell.joint_names
    for i, j in enumerate(cell.joints):
        assert j.kind == ("prismatic" if i < 3 else "revolute")
        assert model.lowerPositionLimit[i] == pytest.approx(j.position_min, abs=1e-6)
        assert model.upperPositionLimit[i] == pytest.approx(j.position_max, abs=1e-6)
        assert model.velocityLimit[i] == pytest.approx(j.velocity_max)
    # the prototype's ranges: bends ±100°, rolls ±180°, ±180°, ±210°
    deg = np.degrees(model.upperPositionLimit[3:])
    assert np.allclose(deg, [100, 100, 180, 100, 180, 100, 210], atol=1e-3)


def test_hose_limit_is_reported(robot):
    q = np.zeros((3, 10))
    q[1, [5, 7, 9]] = math.radians(72)  # 216° total roll: beyond ±210°
    problems = robot.limit_problems(q, t=np.array([0.0, 1.0, 2.0]))
    assert len(problems) == 1 and "hose" in problems[0] and "t = 1.000 s" in problems[0]
    q[2, 3] = 2.0  # j4 beyond 100°
    assert any("joint j4 at t = 2.000 s" in p for p in robot.limit_problems(q, t=np.array([0.0, 1.0, 2.0])))
