"""v(c, d) of interlaced painting: exact superposition against brute force, symmetry, the paper's regions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from ductpaint.plans import interlacing
from ductpaint.plans.deposition import h
from ductpaint.plans.errors import PlanError


def brute_force_v(c: float, d: float) -> float:
    """Eq. 3 by adaptive quadrature of the raw sum of every stroke that reaches one period."""
    p = 1.0 - d

    def f(x):
        return sum(float(h(x - k * p)) + float(h(x - c - k * p)) for k in range(-4, 5))

    mean = quad(f, 0.0, p, limit=400, points=_kinks(c, d))[0] / p
    return quad(lambda x: (f(x) - mean) ** 2, 0.0, p, limit=400, points=_kinks(c, d))[0] / p


def _kinks(c, d):
    p = 1.0 - d
    e = np.mod(np.concatenate([np.arange(-4, 5) * p + s for s in (-0.5, 0.5, c - 0.5, c + 0.5)]), p)
    return sorted(set(np.round(e[(e > 0) & (e < p)], 12)))


@pytest.mark.parametrize(("c", "d"), [(0.0, 0.0), (0.1, 0.05), (0.171, 0.302), (0.4075, 0.185),
                                      (0.29, 0.42), (0.6, 0.25), (0.5, 0.5), (0.02, 0.45)])
def test_exact_variance_matches_brute_force_integration(c, d):
    assert interlacing.variance(c, d) == pytest.approx(brute_force_v(c, d), rel=1e-7, abs=1e-12)


@settings(max_examples=40, deadline=None)
@given(d=st.floats(0.0, 0.5), u=st.floats(0.0, 1.0))
def test_symmetry_of_the_two_sets(d, u):
    c = u * (1.0 - d)
    assert interlacing.variance(c, d) == pytest.approx(interlacing.variance((1.0 - d) - c, d), rel=1e-9,
                                                       abs=1e-13)


@settings(max_examples=25, deadline=None)
@given(d=st.floats(0.0, 0.5), u=st.floats(0.0, 1.0))
def test_mean_is_eq4(d, u):
    c = u * (1.0 - d)
    x = (np.arange(20000) + 0.5) / 20000 * (1 - d)
    assert np.mean(interlacing.film(x, c, d)) == pytest.approx(4.0 / (3.0 * (1.0 - d)), rel=1e-6)


def test_grid_map_agrees_with_exact_values():
    d = np.array([0.0, 0.185, 0.3, 0.42])
    cf = np.linspace(0.0, 1.0, 41)
    grid = interlacing.variance_map(cf, d)
    exact = np.array([[interlacing.variance(f * (1 - dd), dd) for f in cf] for dd in d])
    np.testing.assert_allclose(grid, exact, rtol=2e-4, atol=2e-7)
    off_grid = interlacing.variance_map(np.array([0.2371]), np.array([0.301]))[0, 0]
    assert off_grid == pytest.approx(interlacing.variance(0.2371 * 0.699, 0.301), rel=1e-4)


def test_the_papers_four_regions_are_found():
    regions = interlacing.low_variance_regions()
    assert len(regions) == 4
    paper = [  # d range, c/(1-d) range, v range (paper section 2.2.4)
        ((0.18, 0.1925), (0.495, 0.505), (0.00085, 0.00095)),
        ((0.295, 0.3075), (0.22, 0.27), (0.0007, 0.00095)),
        ((0.295, 0.3075), (0.73, 0.78), (0.0007, 0.00095)),
        ((0.41, 0.4375), (0.475, 0.525), (0.00045, 0.00095)),
    ]
    for r, (dr, cr, vr) in zip(regions, paper, strict=True):
        assert r.d_min == pytest.approx(dr[0], abs=0.003) and r.d_max == pytest.approx(dr[1], abs=0.003)
        assert r.c_frac_min == pytest.approx(cr[0], abs=0.006)
        assert r.c_frac_max == pytest.approx(cr[1], abs=0.006)
        assert vr[0] <= r.v_min and r.v_max <= vr[1]


def test_paper_statements_at_the_centres():
    assert interlacing.variance(0.5 * 0.815, 0.185) == pytest.approx(0.0009, abs=0.00005)
    assert 0.0007 <= interlacing.variance(0.245 * 0.7, 0.3) <= 0.0009
    assert 0.0007 <= interlacing.variance(0.755 * 0.7, 0.3) <= 0.0009
    assert 0.0004 <= interlacing.variance(0.5 * 0.58, 0.42) <= 0.0009
    # the optimum is sharp: ±0.02 in d about doubles v
    assert interlacing.variance(0.245 * 0.68, 0.32) > 1.8 * interlacing.variance(0.245 * 0.7, 0.3)
    # without interlacing (c = 0) the film is an order of magnitude worse
    assert interlacing.variance(0.0, 0.3) > 10 * interlacing.variance(0.245 * 0.7, 0.3)


def test_choice_follows_the_paper_near_d_03():
    c, d = interlacing.choose()
    assert 0.29 <= d <= 0.31
    assert 0.22 <= c / (1 - d) <= 0.27
    assert interlacing.variance(c, d) < 0.00075


@pytest.mark.parametrize(("c", "d"), [(0.1, -0.01), (0.1, 0.51), (-0.01, 0.3), (0.71, 0.3), (math.nan, 0.3)])
def test_out_of_range_is_refused(c, d):
    with pytest.raises(PlanError, match="interlacing"):
        interlacing.variance(c, d)


def test_figure_is_written(tmp_path):
    path = interlacing.figure(tmp_path / "fig16.png", chosen=interlacing.choose())
    assert path.stat().st_size > 10_000


def test_the_ripple_over_a_pitch_range_is_the_papers_variance_at_the_nominal_pitch():
    c, d = interlacing.choose()
    assert interlacing.worst_relative_std(c, d, 1.0, 1.0) == pytest.approx(
        math.sqrt(interlacing.variance(c, d)) / interlacing.mean(d), rel=1e-3)
    # ±3 % of local wall pitch: the sharp optimum near d = 0.3 ripples much more
    assert interlacing.worst_relative_std(c, d, 0.97, 1.03) > 1.5 * interlacing.worst_relative_std(c, d, 1.0, 1.0)


def test_a_robust_pair_takes_the_least_overlap_that_holds_the_ripple():
    lo, hi = 0.94, 1.07  # a steep S's wall-pitch range with planes parallel to the inlet
    c0, d0 = interlacing.choose()
    budget = 0.025
    assert interlacing.worst_relative_std(c0, d0, lo, hi) > budget
    c, d, worst = interlacing.choose_robust(lo, hi, d0, budget)
    assert worst <= budget and d > d0 and 0.0 <= c <= (1.0 - d) / 2 + 1e-12
    assert interlacing.worst_relative_std(c, d, lo, hi) == pytest.approx(worst, rel=0.05)
    # no overlap below d meets the budget (the least one is taken: more overlap, more rings)
    for dd in np.arange(d0, d - 0.004, 0.01):
        cf = np.linspace(0.0, 0.5, 51)
        assert min(interlacing.worst_relative_std(x * (1 - dd), dd, lo, hi) for x in cf) > budget * 0.98
    # a range the paper's pair holds: it is kept
    _, d1, _ = interlacing.choose_robust(1.0, 1.0, d0, 0.1)
    assert d1 == pytest.approx(d0)
