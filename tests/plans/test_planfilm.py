"""The film predicted from a joint plan's own FK (ductpaint.plans.planfilm): on a short real duct the joint plan's
nozzle and spray axis reproduce the task plan's film, and a pattern turned off the stroke's across
direction shows in the film as it would on the cell."""

import math

import numpy as np
import pytest

from ductpaint.cell import load_cell
from ductpaint.plans import coating
from ductpaint.plans.errors import PlanError
from ductpaint.plans.jointplan import plan_joints
from ductpaint.plans.planfilm import film_figures, predicted_film, spray_record_of
from ductpaint.plans.process import load_process
from ductpaint.plans.robot import load_robot
from ductpaint.plans.tasks import plan_tasks
from tests.plans.p1_ducts import PROCESS_YAML, straight

CELL = load_cell("config/cell.yaml")


@pytest.fixture(scope="module")
def short_plan():
    duct = straight(length=0.35)
    proc = load_process(PROCESS_YAML)
    tp = plan_tasks(duct, proc)
    plan = plan_joints(tp, duct, CELL, proc)
    robot = load_robot(duct, hose_limit_deg=math.degrees(proc.hose_limit_rad))
    return duct, proc, tp, plan, robot


def test_the_record_is_the_fk_of_the_ring_knots(short_plan):
    _duct, _proc, tp, plan, robot = short_plan
    rec = spray_record_of(plan, robot)
    # every ring's task samples (and its closing off sample) are knots of the plan
    assert rec.t.size == sum(r.i_end - r.i_start + 1 for r in tp.rings)
    assert int(rec.gun_on.sum()) == rec.t.size - len(tp.rings)  # off at each ring's last knot
    k = np.concatenate([np.arange(r.i_start, r.i_end + 1) for r in tp.rings])
    assert np.abs(rec.nozzle - tp.nozzle[k]).max() < 5e-4
    assert np.degrees(np.arccos(np.clip(np.sum(rec.axis * tp.axis[k], axis=1), -1, 1))).max() < 0.5
    assert np.allclose(np.linalg.norm(rec.pattern, axis=1), 1.0)


def test_the_joint_plan_film_is_the_task_film_up_to_the_pattern_roll(short_plan):
    from dataclasses import replace

    duct, proc, tp, plan, robot = short_plan
    design = tp.design_thickness_m()
    grid = coating.WallGrid.for_duct(duct, proc.coating_grid_m)
    task = film_figures(coating.simulate_tasks(duct, tp, grid))
    rec = spray_record_of(plan, robot)
    # with the pattern taken across the stroke, the joint plan paints the task plan's film
    across = film_figures(coating.simulate(duct, replace(rec, pattern=None), proc, design, grid))
    assert across["dev_pos"] == pytest.approx(task["dev_pos"], abs=0.003)
    assert across["dev_neg"] == pytest.approx(task["dev_neg"], abs=0.003)
    # the plan's own figure is this module's prediction
    own = film_figures(predicted_film(plan, duct, proc, robot, design, grid))
    assert plan.figures["film_from_joints"]["dev_pos"] == pytest.approx(own["dev_pos"], abs=1e-5)
    # the pattern turned 60° about the spray axis: the stripes narrow and the film shows it (the default pair's
    # overlap evens out stripes narrowed by up to about 50°, in the 1-D model)
    c, s = math.cos(math.radians(60)), math.sin(math.radians(60))
    turned = c * rec.pattern + s * np.cross(rec.axis, rec.pattern)
    bad = film_figures(coating.simulate(duct, replace(rec, pattern=turned), proc, design, grid))
    assert max(bad["dev_pos"], bad["dev_neg"]) > max(own["dev_pos"], own["dev_neg"]) + 0.08


def test_a_plan_without_gun_on_intervals_is_refused(short_plan):
    from dataclasses import replace

    *_, plan, robot = short_plan
    with pytest.raises(PlanError, match="no gun-on interval"):
        spray_record_of(replace(plan, gun_events=()), robot)


def _turned(predicted, degrees: float):
    """predicted_film with the pattern turned about the spray axis: an arm that does not hold the roll."""
    from dataclasses import replace

    def film(plan, duct, process, robot, design_m, grid=None):
        rec = spray_record_of(plan, robot)
        c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
        rec = replace(rec, pattern=c * rec.pattern + s * np.cross(rec.axis, rec.pattern))
        return coating.simulate(duct, rec, process, design_m, grid)

    return film


def test_a_joint_plan_whose_own_film_leaves_the_tolerance_is_not_written(short_plan, monkeypatch):
    # the plan's own film (its FK) judged where the film is due, against the process tolerance: a pattern the
    # joints turn 60° off the task's leaves stripes beyond ±10 %; the refusal gives the spot and says it is the arm
    from ductpaint.plans import jointplan, placement

    duct, proc, tp, plan, _ = short_plan
    assert coating.out_of_tolerance(predicted_film(plan, duct, proc, load_robot(duct), tp.design_thickness_m()),
                                    duct.length_m, proc) is None  # the plan as made is within
    monkeypatch.setattr(jointplan, "predicted_film", _turned(predicted_film, 60.0))
    with pytest.raises(PlanError, match=r"film from the joint plan: \d\.\d{3} of the design film at s 0\.\d{3} m, θ "
                                        r"\d+°.*the task plan's own film there is .*the arm does not turn the pattern"):
        plan_joints(tp, duct, CELL, proc)
    # ductpaint plan's planner tries the other posture before refusing, and says so
    with pytest.raises(PlanError, match=r"film from the joint plan.*also tried: alternative posture \(.*\): "
                                        r"refused too, film from the joint plan"):
        placement.plan(tp, duct, CELL, proc)


def test_the_judged_wall_leaves_out_at_least_half_the_pattern_at_each_end():
    # a process file's narrow edge band does not make the end rings' taper a reason to refuse
    from dataclasses import replace

    proc = load_process(PROCESS_YAML)
    assert coating.judged_band_m(proc) == proc.edge_band_m  # 0.12 m ≥ W/2
    narrow = replace(proc, edge_band_m=0.05)
    assert coating.judged_band_m(narrow) == pytest.approx(narrow.width_m / 2)


def test_a_task_plan_whose_own_film_leaves_the_tolerance_is_refused_before_any_joint_planning(monkeypatch):
    from ductpaint.plans import placement
    from ductpaint.plans.process import parse_process

    duct = straight(length=1.0)
    proc = parse_process({"interlacing": {"overlap_d": 0.05, "interlacing_c": 0.3}, "rings": {"samples_per_ring": 60}})
    tp = plan_tasks(duct, proc)

    def no(*_a, **_k):
        raise AssertionError("joint planning ran")

    monkeypatch.setattr(placement, "plan_joints", no)
    with pytest.raises(PlanError, match=r"the task plan's own film: \d\.\d{3} of the design film at s .* outside the "
                                        r"process tolerance ±10 %\); no posture paints better than the rings"):
        placement.plan(tp, duct, CELL, proc)
