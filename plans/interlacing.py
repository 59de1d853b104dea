"""Interlacing: the longitudinal film of two interlaced sets of strokes and its variance (paper eqs. 3–15).

Dimensionless (lengths in spray widths W): strokes of set A at x = k(1 − d), set B at x = c + k(1 − d),
k ∈ ℤ, with overlap d = D/W ∈ [0, 0.5] and interlacing distance c = C/W ∈ [0, 1 − d]. The raw film is

    f(x) = Σ_k h(x − k(1 − d)) + h(x − c − k(1 − d)),      h from :mod:`ductpaint.plans.deposition`

periodic with period p = 1 − d. Its mean is f̄ = 2 · (2/3) / p = 4 / (3 (1 − d)) (eq. 4) and the variance is
v = (1/p) ∫_0^p (f − f̄)² dx (eq. 3), the variance of the raw sum, not normalised by the mean.

The paper splits v into fifteen cases (eqs. 5–15); here f is built by superposing the shifted profiles
instead. Between consecutive stroke edges f is a quadratic, so (f − f̄)² is a quartic and 3-point
Gauss–Legendre on each piece is exact: :func:`variance` is exact to rounding. :func:`variance_map`
evaluates a grid with a fine midpoint rule (vectorised) for the map and the search.

v is symmetric: v(c, d) = v((1 − d) − c, d) (set B at c is set A at −c seen from B). The paper's low-variance
regions (Figure 16) are found by :func:`low_variance_regions`; :func:`choose` picks the pair the paper
recommends, d ≈ 0.3 on the lower of the two mirrored branches. The planner's own default is :func:`choose_even`:
the pair whose film's largest deviation (what a film is judged by) is least, robust to the few per cent by which
a duct's rings keep their wall pitch: d ≈ 0.43 with B halfway between A's rings.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ductpaint.plans.deposition import PROFILE_AREA, h
from ductpaint.plans.errors import PlanError

_K = np.arange(-3, 4)  # strokes that can reach one period (p ≥ 0.5, half-width 0.5)
_GL_X = np.array([-math.sqrt(3 / 5), 0.0, math.sqrt(3 / 5)])
_GL_W = np.array([5 / 9, 8 / 9, 5 / 9])
REGION_THRESHOLD = 0.00095  # v below this delimits the paper's four regions of Figure 16
# a duct's rings keep their wall pitch to within this share of the nominal (the reference: 0.980–1.027)
EVEN_PITCH_SPREAD = 0.03


def _check(c: float, d: float) -> None:
    if not (0.0 <= d <= 0.5) or not math.isfinite(d):
        raise PlanError(f"interlacing: overlap d = {d:g} outside [0, 0.5]")
    if not (-1e-12 <= c <= 1.0 - d + 1e-12) or not math.isfinite(c):
        raise PlanError(f"interlacing: interlacing distance c = {c:g} outside [0, 1 - d] = [0, {1 - d:g}]")


def film(x, c: float, d: float) -> np.ndarray:
    """Raw dimensionless film f(x) of the two sets (x in spray widths)."""
    x = np.asarray(x, float)[..., None]
    p = 1.0 - d
    return np.sum(h(x - _K * p) + h(x - c - _K * p), axis=-1)


def mean(d: float) -> float:
    """Mean film of two sets over one period, 4 / (3 (1 − d)) (eq. 4)."""
    return 2.0 * PROFILE_AREA / (1.0 - d)


def variance(c: float, d: float) -> float:
    """v(c, d), exact (eq. 3 evaluated piecewise on the superposed profiles)."""
    _check(c, d)
    p = 1.0 - d
    edges = np.concatenate([_K * p - 0.5, _K * p + 0.5, c + _K * p - 0.5, c + _K * p + 0.5])
    edges = np.mod(edges, p)
    bps = np.unique(np.concatenate([[0.0, p], edges[(edges > 0) & (edges < p)]]))
    a, b = bps[:-1], bps[1:]
    mid, half = (a + b) / 2, (b - a) / 2
    xs = mid[:, None] + half[:, None] * _GL_X[None, :]
    f = film(xs, c, d) - mean(d)
    return float(np.sum(half[:, None] * _GL_W[None, :] * f * f) / p)


def variance_map(c_frac, d, samples: int = 1200) -> np.ndarray:
    """v on a grid: ``c_frac`` (m,) of c/(1 − d) in [0, 1], ``d`` (n,) → (n, m), midpoint rule.

    The film has kinks only, so the midpoint rule's error is O(samples⁻²): about 1e-7 absolute at 1200 samples
    (1e-4 relative at the optimum), far below the ±0.02-in-d sharpness of the regions.
    Where every c/(1 − d) is a whole number of samples, set B is set A rolled by that many samples and
    v(m) = 2 R(0) + 2 R(m) with R the circular autocovariance of one set's film (one FFT per d).
    """
    d = np.atleast_1d(np.asarray(d, float))
    cf = np.atleast_1d(np.asarray(c_frac, float))
    u = (np.arange(samples) + 0.5) / samples
    shifts = cf * samples
    exact = np.allclose(shifts, np.round(shifts), atol=1e-6)
    out = np.empty((d.shape[0], cf.shape[0]))
    for i, di in enumerate(d):
        p = 1.0 - di
        x = u * p
        one = np.sum(h(x[:, None] - _K[None, :] * p), axis=1)  # film of set A over one period
        if exact:
            g = one - one.mean()
            spec = np.fft.rfft(g)
            acov = np.fft.irfft(spec * np.conj(spec), n=samples) / samples
            out[i] = 2.0 * acov[0] + 2.0 * acov[np.mod(np.round(shifts).astype(int), samples)]
        else:
            c = cf[:, None] * p
            f = one[None, :] + np.sum(h(x[None, :, None] - c[..., None] - _K * p), axis=-1)
            out[i] = np.mean((f - 2.0 * PROFILE_AREA / p) ** 2, axis=1)
    return out


@dataclass(frozen=True)
class Region:
    """A connected low-variance region of the (c, d) plane; c given as a share of 1 − d."""

    d_min: float
    d_max: float
    c_frac_min: float
    c_frac_max: float
    v_min: float
    v_max: float
    best_c_frac: float
    best_d: float

    def as_dict(self) -> dict:
        return {k: round(float(v), 6) for k, v in self.__dict__.items()}


def search_grid(d_step: float = 0.0025, c_step: float = 0.005) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(d (n,), c_frac (m,), v (n, m)) on the grid d ∈ [0, 0.5], c/(1 − d) ∈ [0, 1]."""
    d = np.round(np.arange(0.0, 0.5 + d_step / 2, d_step), 10)
    cf = np.round(np.arange(0.0, 1.0 + c_step / 2, c_step), 10)
    return d, cf, variance_map(cf, d)


def low_variance_regions(threshold: float = REGION_THRESHOLD, grid=None, min_d: float = 0.1) -> list[Region]:
    """Connected regions of the grid with v below ``threshold`` (d ≥ ``min_d``: tiny overlaps only get
    low variance by stacking strokes, which no one paints), sorted by d then c."""
    from scipy import ndimage

    d, cf, v = grid if grid is not None else search_grid()
    mask = (v < threshold) & (d[:, None] >= min_d)
    labels, n = ndimage.label(mask)
    out = []
    for k in range(1, n + 1):
        ii, jj = np.nonzero(labels == k)
        vv = v[ii, jj]
        best = int(np.argmin(vv))
        out.append(Region(d[ii].min(), d[ii].max(), cf[jj].min(), cf[jj].max(), vv.min(), vv.max(),
                          cf[jj[best]], d[ii[best]]))
    return sorted(out, key=lambda r: (r.d_min, r.c_frac_min))


def choose(d_target: float = 0.3, d_window: float = 0.02, lower_branch: bool = True) -> tuple[float, float]:
    """The recommended (c, d): least v with |d − d_target| ≤ d_window, on the lower branch c < (1 − d)/2
    (the mirror c → (1 − d) − c paints the same film). Refined on a fine grid, returned as (c, d)."""
    d = np.linspace(max(0.0, d_target - d_window), min(0.5, d_target + d_window), 81)
    cf = np.linspace(0.0, 0.5, 201) if lower_branch else np.linspace(0.5, 1.0, 201)
    v = variance_map(cf, d, samples=1200)
    i, j = np.unravel_index(np.argmin(v), v.shape)
    return float(cf[j] * (1.0 - d[i])), float(d[i])


def max_deviation(c: float, d: float, samples: int = 2400) -> float:
    """The film's largest relative deviation from its mean over a period, max(f_max / f̄ − 1, 1 − f_min / f̄)
    (sampled; what a film is judged by, where the variance is what the paper minimises)."""
    _check(c, d)
    f = film(np.linspace(0.0, 1.0 - d, samples, endpoint=False), c, d)
    m = mean(d)
    return float(max(f.max() / m - 1.0, 1.0 - f.min() / m))


@functools.lru_cache(maxsize=8)
def choose_even(spread: float = EVEN_PITCH_SPREAD, d_min: float = 0.3, step: float = 0.0025) -> tuple[float, float]:
    """(c, d): B halfway between A's rings (c = (1 − d)/2, which stays halfway at any wall pitch), at the d ≥
    ``d_min`` whose film's largest deviation, worst over a wall pitch r ∈ [1 − spread, 1 + spread] times the
    nominal (d_r = 1 − r(1 − d)), is least. With the defaults d = 0.4275, c = 0.28625: +1.4 / −2.0 % at the
    nominal pitch and 2.4 % at worst, where the paper's pair (:func:`choose`) has +1.6 / −3.7 % and 4.9 %; it
    takes (1 − 0.302) / (1 − 0.4275) = 1.22 times the rings."""
    best = (math.inf, 0.0, d_min)
    for d in np.arange(d_min, 0.5 + 1e-9, step):
        worst = 0.0
        for r in np.linspace(1.0 - spread, 1.0 + spread, 7):
            dr = 1.0 - r * (1.0 - d)
            if not 0.0 <= dr <= 0.5:
                worst = math.inf
                break
            worst = max(worst, max_deviation(0.5 * (1.0 - dr), dr))
        if worst < best[0]:
            best = (worst, 0.5 * (1.0 - d), float(d))
    return round(float(best[1]), 6), round(float(best[2]), 6)


def worst_relative_std(c: float, d: float, r_lo: float, r_hi: float, n: int = 7) -> float:
    """The largest relative ripple √v / f̄ of the pair (c, d) where the local wall pitch is r times the
    nominal, r ∈ [r_lo, r_hi]: there the overlap is d_r = 1 − r(1 − d) and the interlacing distance r·c.

    A duct's rings keep their wall pitch only to a few per cent where their planes tilt against the wall
    (a steep S, planes parallel to the inlet): the sweep speed restores the mean film but the ripple follows
    d_r, and the optimum near d = 0.3 is sharp (±0.02 in d).
    """
    cf = c / (1.0 - d)  # the same share of the local pitch at every r
    worst = 0.0
    for r in np.linspace(r_lo, r_hi, n):
        dr = 1.0 - r * (1.0 - d)
        if not 0.0 <= dr <= 0.5:
            return math.inf
        worst = max(worst, float(variance_map([cf], [dr], samples=1200)[0, 0]) / mean(dr) ** 2)
    return math.sqrt(worst)


def choose_robust(r_lo: float, r_hi: float, d_min: float, budget: float, n: int = 7) -> tuple[float, float, float]:
    """(c, d, worst ripple): the least d ≥ ``d_min`` whose best c keeps :func:`worst_relative_std` over the
    wall-pitch ratios [r_lo, r_hi] within ``budget`` (else the pair with the least worst ripple), c on the
    lower branch. More overlap means more rings: the least d that holds the film is taken."""
    cf = np.linspace(0.0, 0.5, 101)  # c/(1 − d): whole samples of 1200, so the FFT path of variance_map
    best = (math.inf, 0.0, d_min)
    for d in np.arange(d_min, 0.5 + 1e-9, 0.005):
        rs = np.linspace(r_lo, r_hi, n)
        drs = 1.0 - rs * (1.0 - d)
        if drs.min() < 0.0 or drs.max() > 0.5:
            continue
        rel = np.array([variance_map(cf, [dr], samples=1200)[0] / mean(dr) ** 2 for dr in drs]).max(axis=0)
        j = int(np.argmin(rel))
        w = math.sqrt(float(rel[j]))
        if w < best[0]:
            best = (w, float(cf[j] * (1.0 - d)), float(d))
        if w <= budget:
            break
    return best[1], best[2], best[0]


def figure(path, grid=None, regions: list[Region] | None = None, chosen: tuple[float, float] | None = None):
    """Figure 16: v over (d, c/(1 − d)) as a PNG at ``path`` (log colours, low-variance regions boxed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm
    from matplotlib.patches import Rectangle

    d, cf, v = grid if grid is not None else search_grid()
    regions = regions if regions is not None else low_variance_regions(grid=(d, cf, v))
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 5), gridspec_kw={"width_ratios": [1.4, 1]})
    im = ax.pcolormesh(d, cf, np.maximum(v.T, 1e-5), norm=LogNorm(vmin=3e-4, vmax=v.max()), shading="auto",
                       cmap="viridis")
    fig.colorbar(im, ax=ax, label="v (variance of the raw film)")
    for r in regions:
        ax.add_patch(Rectangle((r.d_min, r.c_frac_min), r.d_max - r.d_min, r.c_frac_max - r.c_frac_min,
                               fill=False, ec="red", lw=1.2))
    if chosen is not None:
        c, dd = chosen
        ax.plot([dd], [c / (1 - dd)], "w*", ms=12, mec="k", label=f"chosen c={c:.4f}, d={dd:.4f}")
        ax.legend(loc="upper left", fontsize=8)
    ax.set_xlabel("d = D / W")
    ax.set_ylabel("c / (1 − d)")
    ax.set_title("v(c, d) of interlaced painting (paper Figure 16)")
    vmin_c = v.min(axis=1)
    ax2.semilogy(d, vmin_c, label="min over c")
    ax2.semilogy(d, v[:, 0], label="c = 0 (no interlacing)")
    ax2.axhline(0.0009, color="grey", ls=":", lw=1)
    ax2.set_xlabel("d = D / W")
    ax2.set_ylabel("v")
    ax2.set_ylim(1e-4, 1)
    ax2.legend(fontsize=8)
    ax2.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
