"""Step 6's re-tunes on family ducts that were refused before them (issue 13), planned as the bench plans them
(the default process, 400 samples per ring, the nominal placement, no other attempt): the re-tune that works
on the cause makes the plan, within the bounds."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from ductpaint.cell import load_cell
from ductpaint.plans import interlacing
from ductpaint.plans.duct import load_duct
from ductpaint.plans.jointplan import plan_joints
from ductpaint.plans.process import load_process
from ductpaint.plans.tasks import plan_tasks

ROOT = Path(__file__).resolve().parents[2]
DUCTS = ROOT / "tests" / "data" / "ducts"


def _plan(name: str, paper_pair: bool = False):
    """``paper_pair``: the interlacing pair near d = 0.3 set as in a process file, so that the rings lie where they
    did when the duct was refused (the planner now takes a more robust pair for it by itself, which moves them)."""
    cell = load_cell(ROOT / "config" / "cell.yaml")
    process = load_process(None)
    if paper_pair:
        c, d = interlacing.choose()
        process = dataclasses.replace(process, overlap_d=d, interlacing_c=c)
    duct = load_duct(DUCTS / f"{name}.yaml", standoff_m=process.standoff_m)
    return plan_joints(plan_tasks(duct, process), duct, cell, process=process)


def _within_bounds(f: dict) -> None:
    assert f["min_clearance_m"] >= 0.025
    film = f["film_from_joints"]
    assert film["dev_pos"] <= 0.06 and film["dev_neg"] <= 0.06
    lo, hi = f["ring_flux_l_min"]
    assert 0.05 <= lo <= hi <= 0.30  # the cell's gun range


@pytest.mark.slow
def test_a_ring_block_short_of_clearance_is_solved_again_with_the_wall_barrier_on_its_link():
    # refused before: ring 18, link4 19.4 mm from the wall after the λ / roll / centring re-tunes (13.3 mm)
    plan = _plan("family-0-005", paper_pair=True)
    f = plan.figures
    _within_bounds(f)
    assert any("wall barrier on link4" in r for r in f["retunes"])


@pytest.mark.slow
def test_a_ring_slowed_past_the_guns_flux_range_is_solved_again_in_another_posture():
    # the named member `long`: its last pass-A ring (s 3.32 m, the arm at full reach, the wrist nearly straight)
    # would be slowed 7.2 times for the joints (flux 0.024 L/min, below the gun's 0.05) with the pattern roll
    # held tight; solved again with the roll's row damped it is slowed 2.2 times and the film holds. (family-0-015,
    # this test's duct until the evenest pair, now keeps its flux in range without another posture.)
    cell = load_cell(ROOT / "config" / "cell.yaml")
    process = load_process(None)
    duct = load_duct(ROOT / "config" / "family" / "long.yaml", standoff_m=process.standoff_m)
    tp = plan_tasks(duct, process)
    from ductpaint.plans.placement import plan as place_and_plan

    f = place_and_plan(tp, duct, cell, process).figures
    _within_bounds(f)
    assert any(r.startswith("ring 26: slowed") and "solved again with the pattern roll's row damped" in r
               for r in f["retunes"]), f["retunes"]
    assert f["slowed_rings"][26] * 0.05 < 0.17 <= f["slowed_rings"][26] * 0.30  # its flux within the gun's range
