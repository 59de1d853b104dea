"""The duct family (ductpaint.plans.family), the envelope (ductpaint.plans.envelope, from load_duct) and the
fixture's placement
candidates (ductpaint.plans.placement)."""

from __future__ import annotations

import copy

import pytest
import yaml

from ductpaint.cell import parse_cell
from ductpaint.cell.errors import ConfigError
from ductpaint.plans import envelope, family, placement
from ductpaint.plans.duct import load_duct, parse_duct
from ductpaint.plans.errors import PlanError
from tests.plans.p1_ducts import DUCT_YAML, ROOT, member, reference_doc
from tests.test_cli_check import ductpaint

CELL_YAML = ROOT / "config" / "cell.yaml"


def test_the_named_members_and_the_reference_lie_inside_the_envelope():
    for path in [DUCT_YAML] + [member(n) for n in family.NAMED]:
        assert envelope.problems(load_duct(path)) == [], path


def test_the_issue_ducts_are_written_as_described():
    s = load_duct(member("straight"))
    assert s.offset_m == 0.0 and s.inlet_radius_m == pytest.approx(0.4)
    f = envelope.figures(s)
    assert f["outlet_width_m"] == f["outlet_height_m"] == pytest.approx(0.72) and f["corner_radius_m"] == [0.25] * 4
    assert f["length_x_m"] == pytest.approx(3.0)
    st = load_duct(member("steep"))
    assert (st.offset_m, st.bend_length_m, 2 * st.inlet_radius_m) == pytest.approx((0.55, 2.4, 0.85))
    d = load_duct(member("down"))
    assert (d.offset_m, 2 * d.inlet_radius_m) == pytest.approx((-0.30, 0.75))
    n = envelope.figures(load_duct(member("narrow")))
    assert (n["inlet_diameter_m"], n["outlet_width_m"], n["outlet_height_m"]) == pytest.approx((0.62, 0.58, 0.48))


def test_sample_is_seeded_spread_and_every_member_loads(tmp_path):
    docs = family.sample(10, seed=3, out_dir=tmp_path)
    assert docs == family.sample(10, seed=3) and docs[:1] != family.sample(1, seed=4)
    ducts = [load_duct(tmp_path / f"{d['name']}.yaml") for d in docs]
    assert len({d.name for d in ducts}) == 10
    offsets = [d.offset_m for d in ducts]
    assert min(offsets) < -0.1 and max(offsets) > 0.1  # both signs of the S
    for key in ("inlet_diameter_m", "length_x_m", "aspect_ratio"):
        vals = [envelope.figures(d)[key] for d in ducts]
        b = envelope.BOUNDS[key]
        assert max(vals) - min(vals) > 0.3 * (b.hi - b.lo), key  # spread over the range, not bunched


@pytest.mark.parametrize("edit, key", [
    (lambda d: d["centreline"].update(offset_m=-0.7, bend_length_m=3.2, inlet_straight_m=0.0,
                                      outlet_straight_m=0.0), "offset_abs_m"),
    (lambda d: (d["centreline"].update(offset_m=0.5, bend_length_m=1.8), d["morph"].update(end_m=2.0)),
     "steepness"),
    (lambda d: d["centreline"].update(outlet_straight_m=0.6), "outlet_straight_m"),
    (lambda d: d["inlet"].update(diameter_m=1.1), "inlet_diameter_m"),
    (lambda d: d["outlet"].update(corner_radii_m=[0.19, 0.22, 0.20, 0.33]), "corner_radius_m"),
])
def test_a_duct_outside_the_envelope_is_refused_naming_the_bound(tmp_path, edit, key):
    doc = copy.deepcopy(reference_doc())
    edit(doc)
    p = tmp_path / "d.yaml"
    p.write_text(yaml.safe_dump(doc))
    with pytest.raises(PlanError, match=key) as exc:
        load_duct(p)
    assert str(p) in str(exc.value) and "envelope" in str(exc.value)


def test_plan_refuses_a_duct_outside_the_envelope_at_once(tmp_path):
    doc = copy.deepcopy(reference_doc())
    doc["inlet"]["diameter_m"] = 0.55
    bad = tmp_path / "small.yaml"
    bad.write_text(yaml.safe_dump(doc))
    out = tmp_path / "out"
    r = ductpaint("plan", "--duct", str(bad), "--cell", str(CELL_YAML), "-o", str(out))
    assert r.returncode == 2 and "Traceback" not in r.stderr and not out.exists()
    (line,) = r.stderr.strip().splitlines()
    assert "small.yaml" in line and "inlet_diameter_m" in line and "standoff" in line


def test_fixture_ranges_from_the_cell_give_the_placement_candidates():
    doc = yaml.safe_load(CELL_YAML.read_text())
    cell = parse_cell(doc, "cell.yaml")
    f = cell.fixture
    assert f.nominal_behind_m == 1.9 and f.behind_m[0] < 1.9 < f.behind_m[1]
    cands = placement.candidates(cell)
    assert cands[0] == placement.Placement(1.9) and len(cands) == 7
    assert {c.height_m for c in cands} == {f.height_m[0], 0.0, f.height_m[1]}
    del doc["fixture"]
    assert placement.candidates(parse_cell(doc, "cell.yaml")) == [placement.Placement(1.9)]


def test_the_placement_toward_the_outlet_takes_the_s_offset_off_the_arm_within_the_fixture(cell):
    f = cell.fixture
    for name, up in (("steep", f.height_m[1]), ("down", f.height_m[0]), ("straight", 0.0)):
        p = placement.toward_outlet(cell, load_duct(member(name)))
        assert (p.behind_m, p.height_m, p.lateral_m) == pytest.approx((f.behind_m[0], up, 0.0)), name
    # the steep S's 0.55 m is clipped to the range; an offset within it is taken whole
    doc = yaml.safe_load(member("steep").read_text())
    doc["centreline"]["offset_m"] = 0.04
    assert placement.toward_outlet(cell, parse_duct(doc)).height_m == pytest.approx(0.04)


@pytest.mark.parametrize("fixture, key", [
    ({"behind_range_m": [2.0, 1.8]}, "fixture.behind_range_m"),
    ({"boom_behind_inlet_m": 2.5, "behind_range_m": [1.8, 2.0]}, "fixture.boom_behind_inlet_m"),
    ({"height_m": 0.1}, "fixture"),
])
def test_bad_fixture_keys_are_refused(fixture, key):
    doc = yaml.safe_load(CELL_YAML.read_text())
    doc["fixture"] = fixture
    with pytest.raises(ConfigError, match=key):
        parse_cell(doc, "cell.yaml")


@pytest.mark.slow
def test_a_ring_beyond_reach_at_the_nominal_placement_plans_nearer_the_boom(cell):
    """The fixture stands the duct so far from the boom that ring 0 is out of reach: ductpaint's planner
    goes to the near end of the fixture's range (no second posture: it cannot help) and records it. The quick
    look sees it before a whole plan is spent there; without it, the refused attempt comes first."""
    import dataclasses

    from ductpaint.cell.config import FixtureConfig
    from tests.plans._p2_ducts import straight_tube, task_plan

    far = dataclasses.replace(cell, fixture=FixtureConfig(behind_m=(1.9, 4.9), nominal_behind_m=4.9))
    duct = straight_tube()
    tp = task_plan(duct, stations=(0.6,), samples=60)
    plan = placement.plan(tp, duct, far)
    assert plan.figures["placement"]["behind_m"] == 1.9
    pre = plan.figures["precheck"]
    assert [p["behind_m"] for p in pre] == [4.9, 1.9] and not pre[0]["reached"] and pre[1]["reached"]
    assert [a["what"] for a in plan.figures["attempts"]] == ["as planned"]  # at 1.9 m: no attempt spent at 4.9 m
    monkey = pytest.MonkeyPatch()
    with monkey.context() as m:  # the same without the quick look: the nominal is refused first
        m.setattr(placement, "_precheck", lambda tp, duct, cell, process, settings, order: (order, None))
        plan = placement.plan(tp, duct, far)
    assert plan.figures["placement"]["behind_m"] == 1.9 and "precheck" not in plan.figures
    what = [a["what"] for a in plan.figures["attempts"]]
    assert what == ["as planned", "next placement"] and "nearer the boom" in plan.figures["attempts"][0]["refused"]
    with pytest.raises(PlanError, match=r"nearer the boom base.*also tried"):
        placement.plan(tp, duct, dataclasses.replace(cell, fixture=FixtureConfig((4.8, 4.9), nominal_behind_m=4.9)))


@pytest.mark.slow
def test_auto_placement_scores_the_fixture_range_and_plans_at_the_best(cell):
    from tests.plans._p2_ducts import straight_tube, task_plan

    duct = straight_tube()
    tp = task_plan(duct, stations=(0.6,), samples=60)
    scored = placement.auto(tp, duct, cell, tp.process)
    assert {s["placement"] for s in scored} >= set(placement.candidates(cell))
    assert [s["score"] for s in scored] == sorted((s["score"] for s in scored), reverse=True)
    best = scored[0]
    assert best["reached"] and best["min_clearance_m"] > 0.025 and 0.0 < best["limit_margin"] <= 1.0
    plan = placement.plan(tp, duct, cell, place="auto")
    p = best["placement"]
    assert plan.figures["placement"] == {"behind_m": p.behind_m, "height_m": p.height_m, "lateral_m": p.lateral_m}
    assert plan.made_by["settings"]["boom_behind_inlet_m"] == p.behind_m
    assert len(plan.figures["placement_scores"]) == len(scored) and plan.figures["place"] == "auto"


@pytest.mark.slow
def test_the_steep_s_plans_within_clearance_and_film_with_the_overlap_it_takes(cell):
    """Issue 13's steep S (0.55 m over 2.4 m): the task plan takes the robust pair by itself (the pair near
    d = 0.3 ripples ±13 % over its wall-pitch range); where the joint plan of it is short of clearance at the
    nominal placement, the planner moves the duct toward the outlet within the fixture's range rather than
    refusing, and the plan meets the targets: clearance ≥ 25 mm, film from its own FK within ±6 %. Every
    attempt is recorded; a refused one names the ring and the link."""
    from ductpaint.plans.process import Process
    from ductpaint.plans.tasks import plan_tasks

    process = Process()
    duct = load_duct(member("steep"), standoff_m=process.standoff_m)
    tp = plan_tasks(duct, process)
    assert "taken" in tp.figures["interlacing_robustness"]
    plan = placement.plan(tp, duct, cell, process)
    f = plan.figures
    assert f["min_clearance_m"] >= 0.025
    film = f["film_from_joints"]
    assert max(film["dev_pos"], film["dev_neg"]) <= 0.06
    attempts = f["attempts"]
    assert attempts[-1]["planned"] and attempts[-1]["placement"] == f["placement"]
    for a in attempts[:-1]:
        assert a["refused"].startswith("ring ") or a["refused"].startswith("the "), a
        assert " link " in a["refused"] or " j" in a["refused"], a
    if len(attempts) > 1 and "from the wall" in attempts[0]["refused"]:  # short of clearance: the duct moves
        assert attempts[1]["what"] == "next placement"
