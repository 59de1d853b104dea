"""Coating simulation: a flat plate against the analytic superposition, seams, speed and flux, the duct."""

from __future__ import annotations

import numpy as np
import pytest

from ductpaint.plans import coating, coatingplot, interlacing
from ductpaint.plans.deposition import h
from ductpaint.plans.duct import load_duct
from ductpaint.plans.errors import PlanError
from ductpaint.plans.process import Process
from ductpaint.plans.tasks import plan_tasks
from tests.plans.p1_ducts import DUCT_YAML, straight

W, L = 0.231, 0.06


def _plate_stroke(s0, x0=0.0, x1=1.0, mass=1e-5, n=401):
    x = np.linspace(x0, x1, n)
    return coating.Stroke(x, np.full(n, s0), x - x0, np.full(n, mass), np.full(n, W), np.full(n, L), np.ones(n))


def test_flat_plate_matches_the_analytic_superposition():
    grid = coating.WallGrid.flat(1.5, 1.0, 0.002)
    c, d = interlacing.choose()
    p = W * (1 - d)
    stations = [0.2 + k * p for k in range(7)] + [0.2 + c * W + k * p for k in range(7)]
    mass = 2e-5
    film = coating.deposit(grid, [_plate_stroke(s, -0.5, 1.5, mass) for s in stations])
    expected = sum(mass * 1.5 / W * h((grid.s - s) / W) for s in stations)
    np.testing.assert_allclose(film[:, 250], expected, rtol=1e-9, atol=1e-12)
    # in the fully covered middle the raw film is the interlacing model scaled: same variance
    mid = (grid.s > 0.2 + 2 * p) & (grid.s < 0.2 + 2 * p + p * 2)
    dimless = film[mid, 250] / (mass * 1.5 / W)
    assert np.mean(dimless) == pytest.approx(interlacing.mean(d), rel=2e-3)
    assert np.var(dimless) == pytest.approx(interlacing.variance(c, d), rel=0.05)


def test_stroke_ends_share_the_footprint_by_the_semicircle_law():
    grid = coating.WallGrid.flat(0.4, 1.0, 0.002)
    film = coating.deposit(grid, [_plate_stroke(0.2, 0.3, 0.7), _plate_stroke(0.2, 0.7, 0.9)])
    row = film[np.argmin(np.abs(grid.s - 0.2))]
    inner = (grid.theta > 0.35) & (grid.theta < 0.85)
    np.testing.assert_allclose(row[inner], row[inner].max(), rtol=1e-6)  # an on/off joint leaves no seam
    x = grid.theta
    assert row[np.argmin(np.abs(x - 0.3))] == pytest.approx(0.5 * row.max(), rel=0.02)
    assert row[x < 0.3 - L / 2 - 0.004].max() == 0.0


@pytest.fixture(scope="module")
def cylinder():
    d = straight(0.4, 1.2)
    return d, plan_tasks(d, Process()), coating.WallGrid.for_duct(d, 0.004)


def test_closed_ring_leaves_no_seam_and_a_late_valve_does(cylinder):
    d, plan, grid = cylinder
    proc = plan.process
    c = coating.simulate_tasks(d, plan, grid)
    rows = (grid.s > 0.3) & (grid.s < 0.9)
    around = c.film[rows].mean(axis=0)
    assert around.max() - around.min() < 2e-3
    rec = coating.SprayRecord.from_tasks(plan)
    late = rec.gun_on.copy()
    for r in plan.rings:  # the valve opens 10 samples (about 6 cm) late on every ring
        late[r.i_start:r.i_start + 10] = False
    c2 = coating.simulate(d, coating.SprayRecord(rec.t, rec.nozzle, rec.axis, late, rec.flux_l_min), proc,
                          plan.design_thickness_m(), grid)
    assert c2.film[rows].mean(axis=0).min() < 0.7


def test_film_follows_speed_and_flux_as_eq17_says(cylinder):
    d, plan, grid = cylinder
    proc = plan.process
    rec = coating.SprayRecord.from_tasks(plan)
    base = coating.simulate(d, rec, proc, plan.design_thickness_m(), grid)
    slow = coating.simulate(d, coating.SprayRecord(rec.t * 1.25, rec.nozzle, rec.axis, rec.gun_on,
                                                   rec.flux_l_min), proc, plan.design_thickness_m(), grid)
    more = coating.simulate(d, coating.SprayRecord(rec.t, rec.nozzle, rec.axis, rec.gun_on,
                                                   rec.flux_l_min * 0.9), proc, plan.design_thickness_m(), grid)
    assert base.stats["whole"]["mean"] == pytest.approx(1.0, abs=0.01)
    assert slow.stats["whole"]["mean"] == pytest.approx(1.25 * base.stats["whole"]["mean"], rel=1e-6)
    assert more.stats["whole"]["mean"] == pytest.approx(0.9 * base.stats["whole"]["mean"], rel=1e-6)


def test_a_standing_spray_centre_is_refused():
    d = straight(0.4, 1.2)
    t = np.linspace(0, 1, 5)
    noz = np.tile([0.5, 0.0, -0.24], (5, 1))
    axis = np.tile([0.0, 0.0, -1.0], (5, 1))
    rec = coating.SprayRecord(t, noz, axis, np.ones(5, bool), np.full(5, 0.17))
    with pytest.raises(PlanError, match="stands still with the gun on"):
        coating.simulate(d, rec, Process(), 5e-5, coating.WallGrid.for_duct(d, 0.01))


def test_bad_records_are_refused():
    with pytest.raises(PlanError, match="strictly increasing"):
        coating.SprayRecord(np.array([0.0, 0.0]), np.zeros((2, 3)), np.ones((2, 3)), np.ones(2, bool), np.ones(2))
    with pytest.raises(PlanError, match="nozzle has 1 samples"):
        coating.SprayRecord(np.array([0.0, 1.0]), np.zeros((1, 3)), np.ones((2, 3)), np.ones(2, bool), np.ones(2))


@pytest.fixture(scope="module")
def reference():
    duct = load_duct(DUCT_YAML)
    coarse = coating.WallGrid.for_duct(duct, 0.004)  # enough to tell the alternatives apart
    out = {}
    for name, kw in {"chosen": {}, "normal": {"ring_method": "normal"},
                     "no-interlacing": {"interlacing": False}}.items():
        plan = plan_tasks(duct, Process(**kw))
        out[name] = coating.simulate_tasks(duct, plan, None if name == "chosen" else coarse)
    return out


def test_reference_duct_film_is_within_6_percent(reference):
    c = reference["chosen"]
    assert c.grid.spacing_m <= 0.002
    st = c.stats["whole"]
    assert st["mean"] == pytest.approx(1.0, abs=0.01)
    assert c.max_deviation() <= 0.06
    assert st["in_tolerance"] == 1.0
    assert set(c.stats) == set(coating.REGIONS)
    rows = coating.table(c)
    assert [r["region"] for r in rows] == list(coating.REGIONS)


def test_the_alternatives_are_worse(reference):
    chosen = reference["chosen"].max_deviation()
    assert reference["normal"].max_deviation() > 2 * chosen  # normal rings without compensation
    assert reference["no-interlacing"].max_deviation() > 2 * chosen


def test_coating_map_is_written(reference, tmp_path):
    p = coatingplot.figure(reference["chosen"], tmp_path / "coat.png", "test")
    assert p.stat().st_size > 10_000


def test_design_thickness_matches_the_task_plan(cylinder):
    _, plan, _ = cylinder
    assert coating.design_thickness_m(plan.process, plan.pitch_m) == pytest.approx(plan.design_thickness_m())


def test_an_unpainted_region_has_no_relative_deviation_and_stays_valid_json():
    import json

    import numpy as np

    from ductpaint.plans.coating import deviation_text, row, statistics

    film = np.zeros((4, 5))
    st = statistics(film, np.ones_like(film), np.ones_like(film, bool), 0.1)
    assert st["mean"] == 0.0 and st["dev_pos"] is None and st["dev_neg"] is None
    r = row("front_top", st)
    json.dumps(r, allow_nan=False)  # a report of a partial run is valid JSON
    assert deviation_text(r) == "no paint"
