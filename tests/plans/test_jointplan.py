"""Planner II end to end on ducts of known geometry: the plan loads against the cell, reproduces the task,
keeps the arm centred and inside its limits, and refuses a ring it cannot paint."""

import math

import numpy as np
import pytest

from ductpaint.cell import load_cell
from ductpaint.plans.errors import PlanError
from ductpaint.plans.intertwining import Centreline, Intertwining
from ductpaint.plans.jointplan import plan_joints
from ductpaint.plans.planfile import load_plan
from ductpaint.plans.planwrite import save_plan
from ductpaint.plans.robot import load_robot
from tests.plans._p2_ducts import straight_tube, task_plan, waisted_tube

CELL = load_cell("config/cell.yaml")


@pytest.fixture(scope="module")
def tube_plan():
    duct = straight_tube()
    tp = task_plan(duct, stations=(0.6, 0.8), samples=100)
    return duct, tp, plan_joints(tp, duct, CELL)


def test_plan_loads_against_the_cell_and_reproduces_the_task(tube_plan, tmp_path):
    duct, tp, plan = tube_plan
    save_plan(plan, tmp_path / "p")
    loaded = load_plan(tmp_path / "p", CELL)  # refuses > 1 % over any limit
    assert loaded.figures["fk_pos_err_max_m"] <= 5e-4
    assert loaded.figures["fk_axis_err_max_deg"] <= 0.5
    assert loaded.figures["min_clearance_m"] >= 0.025
    assert [s.kind for s in plan.segments] == ["entry", "ring", "transition", "ring", "exit"]
    assert len(plan.segments) == len(plan.figures["segment_min_clearance_m"])
    # gun on once per ring, at the ring's planned speed
    assert [(e.on, e.ring) for e in plan.gun_events] == [(True, 0), (False, 0), (True, 1), (False, 1)]
    for seg in plan.rings:
        assert seg.nozzle_speed_m_s == pytest.approx(0.125, rel=0.01)
    # at every ring sample of the task plan, the spline's nozzle is where the task wants it
    robot = load_robot(duct)
    traj = plan.trajectory()
    for seg, tseg in zip(plan.rings, tp.rings, strict=True):
        idx = np.arange(tseg.i_start, tseg.i_end + 1)
        for i in idx[::7]:
            T = robot.nozzle(traj.position(seg.t_start + tp.t[i] - tp.t[tseg.i_start]))
            assert np.linalg.norm(T.translation - tp.nozzle[i]) < 5e-4
            assert math.degrees(math.acos(min(1.0, T.rotation[:, 2] @ tp.axis[i]))) < 0.5


def test_straight_duct_plans_with_every_key_point_near_the_centreline(tube_plan):
    duct, _, plan = tube_plan
    robot = load_robot(duct)
    G = Intertwining(robot, Centreline(duct))
    gun = [i for i, n in enumerate(robot.keypoint_names) if "gun" in n]
    arm = [i for i in range(len(robot.keypoint_names)) if i not in gun]
    worst = max(G.distances(q)[arm].max() for q in plan.q[::5])
    # the gun's head reaches 0.24 m out to the nozzle by construction; the rest stays near the axis
    assert worst < 0.15  # of a 0.4 m radius: the arm keeps to the middle of the tube


def test_joint_and_hose_limits_hold_over_the_plan(tube_plan):
    duct, _, plan = tube_plan
    robot = load_robot(duct)
    ts = np.linspace(0.0, plan.duration_s, 20000)
    q = np.array([plan.trajectory().position(t) for t in ts])
    span = robot.upper - robot.lower
    assert np.all(q >= robot.lower - 1e-6 * span) and np.all(q <= robot.upper + 1e-6 * span)
    assert np.all(np.abs(robot.hose_twist(q)) <= robot.hose_limit_rad)
    vmax, amax, jmax = plan.trajectory().peaks()
    for i, j in enumerate(CELL.joints):
        assert vmax[0][i] <= j.velocity_max * 1.01
        assert amax[0][i] <= j.acceleration_max * 1.01
        assert jmax[0][i] <= j.jerk_max * 1.01


def test_too_narrow_a_section_fails_naming_the_ring():
    duct = waisted_tube(waist_s=0.8, waist_r=0.19, waist_len=0.25)
    tp = task_plan(duct, stations=(0.5, 0.8), samples=80, standoff=0.12)
    with pytest.raises(PlanError, match=r"ring 1\b.*link \w+ (is [0-9.]+ mm from the wall|is outside the duct|"
                                        r"cuts into the wall)"):
        plan_joints(tp, duct, CELL)


def test_a_cell_with_other_joints_is_refused():
    import dataclasses

    duct = straight_tube()
    tp = task_plan(duct, stations=(0.6,), samples=40)
    joints = list(CELL.joints)
    joints[3] = dataclasses.replace(joints[3], kind="prismatic")
    cell = dataclasses.replace(CELL, joints=tuple(joints))
    with pytest.raises(PlanError, match="joint j4 is prismatic"):
        plan_joints(tp, duct, cell)


def _slow_wrist_cell(vmax: float = 0.04):
    import dataclasses

    joints = list(CELL.joints)
    joints[9] = dataclasses.replace(joints[9], velocity_max=vmax)  # j10 slower than its share of a ring
    return dataclasses.replace(CELL, joints=tuple(joints))


def test_a_ring_the_joints_cannot_follow_at_its_speed_fails_naming_ring_and_joint_when_strict():
    from ductpaint.plans.jointplan import JointPlanSettings

    duct = straight_tube()
    tp = task_plan(duct, stations=(0.6,), samples=60)
    with pytest.raises(PlanError, match=r"ring 0 \(pass A\): joint j10 would need [0-9.]+ times its velocity"):
        plan_joints(tp, duct, _slow_wrist_cell(), settings=JointPlanSettings(slow_rings=False))


def test_slowed_rings_keep_the_film_by_scaling_the_flux():
    duct = straight_tube()
    tp = task_plan(duct, stations=(0.6,), samples=60)
    cell = _slow_wrist_cell(0.08)
    plan = plan_joints(tp, duct, cell)  # slowing is the default
    f = plan.figures["slowed_rings"][0]
    assert f > 1.0
    ring_s = next(s for s in plan.segments if s.kind == "ring")
    # the cost is reported: the slowed ring (with its run-up and run-out) took this much longer
    dur = ring_s.t_end - ring_s.t_start
    assert dur > plan.figures["slowed_extra_s"] >= dur * (1 - 1 / f) * 0.99
    assert plan.figures["ring_flux_l_min"][0] == pytest.approx(0.17 / f, rel=2e-3)
    ring = plan.rings[0]
    assert ring.nozzle_speed_m_s == pytest.approx(0.125 / f, rel=0.02)
    on = next(e for e in plan.gun_events if e.on)
    assert on.flux_l_min == pytest.approx(0.17 / f, rel=2e-3)  # flux / speed unchanged: the same film
    vmax, _, _ = plan.trajectory().peaks()
    assert vmax[0][9] <= 0.08 * 1.01
    # slowed so far that the flux would leave the gun's range: refused, naming the ring
    # (in turn: the posture G wants, the roll's row damped, the roll at a quarter weight, the roll let go)
    with pytest.raises(PlanError, match=r"ring 0: slowed [0-9.]+ times .* flux [0-9.]+ L/min would leave .*"
                       r"also solved again with lambda 1 .* and with the pattern roll's row damped and with the "
                       r"pattern roll at a quarter weight and with the pattern roll let go"):
        plan_joints(tp, duct, _slow_wrist_cell(0.02))


def test_clearance_in_a_worker_process_gives_the_same_plan():
    from ductpaint.plans.jointplan import JointPlanSettings
    from ductpaint.plans.process import Process
    from ductpaint.plans.tasks import plan_tasks
    from tests.plans.p1_ducts import straight

    duct = straight(0.4, 1.0)  # Planner I's duct: can be sent to a worker process
    tp = plan_tasks(duct, Process(samples_per_ring=80))
    here = plan_joints(tp, duct, CELL, settings=JointPlanSettings(workers=0))
    there = plan_joints(tp, duct, CELL, settings=JointPlanSettings(workers=1))
    assert there.figures["clearance_workers"] == 1 and here.figures["clearance_workers"] == 0
    assert np.array_equal(here.t, there.t) and np.array_equal(here.q, there.q)
    assert here.figures["segment_min_clearance_m"] == there.figures["segment_min_clearance_m"]


def test_a_task_plan_without_rings_is_refused():
    import dataclasses

    duct = straight_tube()
    tp = task_plan(duct, stations=(0.6,), samples=40)
    empty = dataclasses.replace(tp, segments=tuple(s for s in tp.segments if s.kind != "ring"))
    with pytest.raises(PlanError, match="no rings"):
        plan_joints(empty, duct, CELL)


def _ring_roll_deg(plan, tp, duct) -> float:
    """Largest pattern roll about the spray axis, FK of the plan's ring knots against the task's pattern."""
    from ductpaint.plans.ik import roll_error

    robot = load_robot(duct)
    worst = 0.0
    for seg, tseg in zip(plan.rings, tp.rings, strict=True):
        k = np.flatnonzero((plan.t >= seg.t_start - 1e-9) & (plan.t <= seg.t_end + 1e-9))
        assert k.size == tseg.i_end - tseg.i_start + 1  # the ring's knots are its task samples
        for kk, i in zip(k, range(tseg.i_start, tseg.i_end + 1), strict=True):
            R = robot.nozzle(plan.q[kk]).rotation
            worst = max(worst, abs(math.degrees(roll_error(R[:, 2], R[:, 0], tp.pattern[i]))))
    return worst


def test_the_pattern_roll_is_held_on_rings_in_the_bend():
    from ductpaint.plans.jointplan import JointPlanSettings
    from tests.plans._p2_ducts import s_duct

    duct = s_duct()
    tp = task_plan(duct, stations=(1.4,), samples=60)
    held = plan_joints(tp, duct, CELL)
    assert _ring_roll_deg(held, tp, duct) <= 8.0
    assert held.figures["pattern_roll_dev_max_deg"] == pytest.approx(_ring_roll_deg(held, tp, duct), abs=0.01)
    assert held.figures["fk_pos_err_max_m"] <= 5e-4 and held.figures["fk_axis_err_max_deg"] <= 0.5
    held.trajectory()  # within the cell's limits: plan_joints refuses otherwise (strict rings)
    # with the roll free the same ring strays well past the bound: the roll task is what holds it
    free = plan_joints(tp, duct, CELL, settings=JointPlanSettings(ring_roll_weight=0.0))
    assert _ring_roll_deg(free, tp, duct) > 12.0
