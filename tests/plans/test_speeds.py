"""Sweep speeds (eqs. 16–21): β on walls of known curvature, clamping, totals."""

from __future__ import annotations

import numpy as np
import pytest

from ductpaint.cell import load_cell
from ductpaint.plans import coating
from ductpaint.plans.duct import load_duct
from ductpaint.plans.errors import PlanError
from ductpaint.plans.process import Process
from ductpaint.plans.rings import normal_plane, ring_path
from ductpaint.plans.speeds import ring_speeds
from ductpaint.plans.tasks import check_flux, plan_tasks
from tests.plans.p1_ducts import DUCT_YAML, ROOT, straight


@pytest.mark.parametrize(("radius", "kappa"), [(0.4, 2.5), (0.3, 1 / 0.3), (0.25, 4.0)])
def test_speed_ratio_on_a_wall_of_known_curvature(radius, kappa):
    d = straight(radius, 1.0)
    proc = Process()
    path = ring_path(d, normal_plane(d, 0.5), 200, 1)
    sp = ring_speeds(d, path, proc, 0)
    eta = np.interp(kappa, proc.efficiency_curvature_per_m, proc.efficiency)
    beta = eta / proc.efficiency[0]
    np.testing.assert_allclose(sp.curvature_per_m, kappa, rtol=1e-6)
    np.testing.assert_allclose(sp.beta, beta, rtol=1e-6)
    np.testing.assert_allclose(sp.speed_m_s, beta * proc.base_speed_m_s, rtol=1e-6)  # V_B = β V_A (eq. 21)
    assert sp.duration_s == pytest.approx(2 * np.pi * radius / (beta * proc.base_speed_m_s), rel=1e-4)
    assert sp.warning is None


def test_flat_table_gives_the_base_speed():
    d = straight(0.4, 1.0)
    proc = Process(efficiency=(0.6, 0.6, 0.6, 0.6))
    sp = ring_speeds(d, ring_path(d, normal_plane(d, 0.5), 100, -1), proc, 3)
    np.testing.assert_allclose(sp.speed_m_s, proc.base_speed_m_s)


def test_speeds_are_clamped_with_a_warning_naming_the_ring():
    d = straight(0.4, 1.0)
    proc = Process(speed_max_m_s=0.126)  # β V0 = 0.129 m/s on this wall
    sp = ring_speeds(d, ring_path(d, normal_plane(d, 0.5), 100, 1), proc, 7)
    assert sp.speed_m_s.max() == pytest.approx(0.126)
    assert sp.clamped == 101
    assert sp.warning.startswith("ring 7: sweep speed clamped to [0.05, 0.126] m/s")


def test_totals_of_gun_on_time_and_paint():
    d = straight(0.4, 1.0)
    proc = Process()
    plan = plan_tasks(d, proc)
    v = proc.base_speed_m_s * np.interp(2.5, proc.efficiency_curvature_per_m, proc.efficiency) / 0.6
    per_ring = 2 * np.pi * 0.4 / v
    assert plan.gun_on_s() == pytest.approx(len(plan.rings) * per_ring, rel=1e-3)
    assert plan.paint_l() == pytest.approx(plan.gun_on_s() * proc.flux_l_min / 60.0, rel=1e-9)
    ev = plan.gun_events
    assert [e.on for e in ev] == [True, False] * len(plan.rings)  # on and off once per ring
    assert all(e.flux_l_min == proc.flux_l_min for e in ev if e.on)
    for r, (on, off) in zip(plan.rings, zip(ev[::2], ev[1::2], strict=True), strict=True):
        assert (on.t, off.t) == (r.t_start, r.t_end)
        assert on.ring == off.ring == r.ring


def test_rings_slow_with_their_flux_where_the_axis_would_turn_too_fast():
    duct = load_duct(DUCT_YAML)
    free = plan_tasks(duct, Process())
    slowed = plan_tasks(duct, Process(axis_rate_max_rad_s=0.4))
    on_free = {e.ring: e.flux_l_min for e in free.gun_events if e.on}
    on_slow = {e.ring: e.flux_l_min for e in slowed.gun_events if e.on}
    assert on_slow[0] == on_free[0] == 0.17  # circular inlet: the axis turns at V/R = 0.32 rad/s
    last_a = slowed.figures["rings_pass_a"] - 1
    assert on_slow[last_a] < 0.17 * 0.6  # tight outlet fillets
    for r in slowed.rings:
        sl = slowed.ring_samples(r.ring)
        turn = np.linalg.norm(np.diff(slowed.axis[sl], axis=0), axis=1) / np.diff(slowed.t[sl])
        assert turn.max() <= 0.4 * 1.02
        k = on_slow[r.ring] / 0.17  # speed and flux scale together
        np.testing.assert_allclose(slowed.spot_speed[sl], k * free.spot_speed[free.ring_samples(r.ring)], rtol=1e-9)
    grid = coating.WallGrid.for_duct(duct, 0.004)
    a, b = coating.simulate_tasks(duct, free, grid), coating.simulate_tasks(duct, slowed, grid)
    np.testing.assert_allclose(b.film, a.film, rtol=1e-6, atol=1e-6)  # the same film, painted slower
    assert slowed.paint_l() == pytest.approx(free.paint_l(), rel=1e-3)
    assert slowed.gun_on_s() > free.gun_on_s()
    cell = load_cell(ROOT / "config" / "cell.yaml")
    check_flux(slowed, cell)
    with pytest.raises(PlanError, match=r"ring \d+: flux .* outside the gun's range"):
        check_flux(plan_tasks(duct, Process(axis_rate_max_rad_s=0.1, speed_min_m_s=0.01)), cell)
