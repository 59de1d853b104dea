"""``ductpaint report`` rebuilds the arm where the plan placed it: every coordinate of the placement the plan
recorded (``--place auto`` moves the boom up and sideways as well as back), not only ``behind_m``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ductpaint.cell import load_cell
from ductpaint.plans.duct import load_duct
from ductpaint.plans.errors import PlanError
from ductpaint.plans.process import Process
from ductpaint.plans.provenance import process_data, rebuild, stamp
from ductpaint.plans.robot import load_robot
from ductpaint.plans.synthetic import synthetic_plan
from tests.plans.p1_ducts import ROOT, member


def _record(tmp_path):
    path = member("straight")
    duct = load_duct(path, standoff_m=Process().standoff_m)
    text = path.read_text()
    rec = {"duct": {"name": duct.name, "path": str(tmp_path / "gone.yaml"), "yaml": text},
           "process": {"path": None, "parameters": process_data(Process())}, "design_film_m": 1e-4}
    return duct, rec


def test_report_rebuilds_the_whole_placement_the_plan_recorded(tmp_path):
    duct, rec = _record(tmp_path)
    plan = synthetic_plan(load_cell(ROOT / "config" / "cell.yaml"), duration_s=2.0)
    placed = {"boom_behind_inlet_m": 1.75, "boom_height_m": 0.04, "boom_lateral_m": -0.03}
    plan = dataclasses.replace(plan, made_by={**plan.made_by, "robot": "ductpaint_arm.urdf",
                                              "settings": placed})
    made_by = stamp(plan, rec).made_by
    assert made_by["robot"]["behind_m"] == 1.75
    assert made_by["robot"]["height_m"] == 0.04 and made_by["robot"]["lateral_m"] == -0.03
    _, _, robot, _, notes = rebuild(made_by)
    assert notes == []
    want = load_robot(duct, behind_m=1.75, height_m=0.04, lateral_m=-0.03)
    behind_only = load_robot(duct, behind_m=1.75)
    q = np.zeros(10)
    q[:3] = 0.3
    assert np.allclose(robot.nozzle(q).translation, want.nozzle(q).translation, atol=1e-12)
    # what report did before: the boom on the inlet axis, 5 cm off where the plan put it
    assert np.linalg.norm(robot.nozzle(q).translation - behind_only.nozzle(q).translation) == pytest.approx(0.05)


def test_a_placement_recorded_before_height_and_lateral_is_on_the_inlet_axis(tmp_path):
    duct, rec = _record(tmp_path)
    _, _, robot, _, _ = rebuild({**rec, "robot": {"urdf": "ductpaint_arm.urdf", "behind_m": 1.8}})
    q = np.zeros(10)
    assert np.allclose(robot.nozzle(q).translation, load_robot(duct, behind_m=1.8).nozzle(q).translation)


@pytest.mark.parametrize("bad", [float("nan"), "up", None, True])
def test_a_damaged_placement_is_refused_in_one_line(tmp_path, bad):
    _, rec = _record(tmp_path)
    with pytest.raises(PlanError, match=r"made_by.robot.height_m: expected a number of metres"):
        rebuild({**rec, "robot": {"urdf": "ductpaint_arm.urdf", "behind_m": 1.9, "height_m": bad}})
