"""Coating simulation: the film the gun leaves on the duct wall, from planned or executed gun motion.

Input is a :class:`SprayRecord` (times, nozzle positions, spray axes, gun on/off, flux; optionally the
pattern's long axis): :meth:`SprayRecord.from_tasks` for a task plan, or the service's record of an
executed run. The wall is unrolled onto a grid of station s (rows) × section angle θ (columns), 2 mm or
finer (:class:`WallGrid`).

Model (paper eqs. 1, 17): a gun-on interval is a stroke. The spray centre is where the spray axis meets
the wall (ray cast); the actual standoff λ scales the pattern (W·λ/λ0 wide, L·λ/λ0 long: a cone). Across
the stroke a wall point at distance x gets the parabolic profile carrying the stroke's mass per unit
length, m = Q ζ η / V (Q flux, ζ solids, η transfer efficiency at the spray centre's wall curvature,
V the actual spray-centre speed):

    H(x) = m · 3 / (2 W) · (1 − 4 x² / W²)

The elliptical half-ellipsoid footprint (see :mod:`ductpaint.plans.deposition`) integrates along the stroke to exactly
this profile; near the gun's on and off points a wall point has seen only part of the footprint's chord,
the semicircle share F(y / (a L/2)) − F((y − y_end) / (a L/2)), a = √(1 − 4x²/W²). A closed ring switched
on and off at the same point therefore leaves no seam, and a late or early valve leaves the gap or the
overlap it would.

Strokes are peripheral (the discontinuous peripheral method): each grid column crossed by the stroke gets
the stroke's station there, and x is the wall length from that station along the column (cumulative
∫|X_s| ds, exact for the bend's outer and inner walls) times cos ψ, ψ the angle between the column's s-line
and the stroke's across direction. Everything is vectorised per stroke (columns × a band of rows).

Statistics per region as in the paper's Table 1, over the wall between the edge bands: ``back`` (the half
nearer the inlet and the robot's base: short reach), ``front_top`` and ``front_bottom`` (the far half,
above and below the section's centre), and ``whole``: min, max, mean of the dimensionless film (1 = design,
both passes on a plane: 2 Q ζ η0 / (V0 P)), the largest deviations above and below the region's mean, and
the share of area within ±tolerance of the design.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ductpaint.plans.deposition import semicircle_cdf
from ductpaint.plans.duct import TWO_PI, Duct
from ductpaint.plans.errors import PlanError
from ductpaint.plans.process import Process

REGIONS = ("front_bottom", "front_top", "back", "whole")


@dataclass(frozen=True)
class SprayRecord:
    """What the gun did: K samples, times increasing [s], SI."""

    t: np.ndarray  # (K,)
    nozzle: np.ndarray  # (K, 3) m
    axis: np.ndarray  # (K, 3) unit spray axis, nozzle → wall
    gun_on: np.ndarray  # (K,) bool: paint leaving the nozzle from t[k] until t[k+1]
    flux_l_min: np.ndarray  # (K,) L/min while on
    pattern: np.ndarray | None = None  # (K, 3) unit long axis of the pattern; None: across the stroke

    def __post_init__(self) -> None:
        k = np.asarray(self.t).shape[0]
        for name in ("nozzle", "axis", "gun_on", "flux_l_min"):
            a = np.asarray(getattr(self, name))
            if a.shape[0] != k:
                raise PlanError(f"spray record: {name} has {a.shape[0]} samples, t has {k}")
        if k < 2 or np.any(np.diff(self.t) <= 0):
            raise PlanError("spray record: needs at least 2 samples with strictly increasing times")
        for name in ("t", "nozzle", "axis", "flux_l_min"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise PlanError(f"spray record: {name} has non-finite values")

    @classmethod
    def from_tasks(cls, plan) -> SprayRecord:
        """The planned motion of a :class:`ductpaint.plans.tasks.TaskPlan`."""
        return cls(plan.t, plan.nozzle, plan.axis, plan.gun_on.astype(bool), plan.flux, plan.pattern)


@dataclass
class WallGrid:
    """The unrolled wall: rows at stations ``s`` (ns,), columns at angles ``theta`` (nt,) (periodic) or, for
    a flat plate, at positions ``theta`` in metres (not periodic). ``ell`` (ns, nt): wall length from
    s[0] along each column [m]; ``area`` (ns, nt): cell areas [m²]."""

    s: np.ndarray
    theta: np.ndarray
    ell: np.ndarray
    area: np.ndarray
    periodic: bool = True
    spacing_m: float = 0.002

    @property
    def ds(self) -> float:
        return float(self.s[1] - self.s[0])

    @property
    def dtheta(self) -> float:
        return float(self.theta[1] - self.theta[0])

    @classmethod
    def for_duct(cls, duct: Duct, spacing_m: float = 0.002) -> WallGrid:
        """Grid of at most ``spacing_m`` in both directions on the whole duct wall."""
        ns = math.ceil(duct.length_m / spacing_m) + 1
        s = np.linspace(0.0, duct.length_m, ns)
        perim = float(np.max(duct.perimeter(np.linspace(0.0, duct.length_m, 31))))
        nt = math.ceil(perim / spacing_m * 1.02)
        theta = np.arange(nt) * (TWO_PI / nt)
        # the metric varies slowly along s: compute it every ~1 cm and interpolate linearly
        nc = max(3, math.ceil(duct.length_m / 0.01) + 1)
        sc = np.linspace(0.0, duct.length_m, nc)
        xs, xt = duct.wall_tangents(sc[:, None], theta[None, :])
        g = np.linalg.norm(xs, axis=-1)
        dens = np.linalg.norm(np.cross(xs, xt), axis=-1)
        steps = 0.5 * (g[1:] + g[:-1]) * np.diff(sc)[:, None]
        ell_c = np.concatenate([np.zeros((1, nt)), np.cumsum(steps, axis=0)])
        pos = s / (sc[1] - sc[0])
        i0 = np.minimum(pos.astype(int), nc - 2)
        f = (pos - i0)[:, None]
        ell = ell_c[i0] * (1 - f) + ell_c[i0 + 1] * f
        area = (dens[i0] * (1 - f) + dens[i0 + 1] * f) * (s[1] - s[0]) * (TWO_PI / nt)
        area[[0, -1]] *= 0.5
        return cls(s, theta, ell, area, True, spacing_m)

    @classmethod
    def flat(cls, length_m: float, width_m: float, spacing_m: float = 0.002) -> WallGrid:
        """A flat plate: rows along ``length_m``, columns across ``width_m`` (positions in metres)."""
        s = np.arange(0.0, length_m + spacing_m / 2, spacing_m)
        x = np.arange(0.0, width_m + spacing_m / 2, spacing_m)
        ell = np.repeat(s[:, None], x.size, axis=1)
        area = np.full((s.size, x.size), spacing_m * spacing_m)
        return cls(s, x, ell, area, False, spacing_m)


@dataclass(frozen=True)
class Stroke:
    """One gun-on interval, sampled along its way, with the column coordinate φ increasing.

    phi: column coordinate (angle [rad] on a duct, position [m] on a plate) · s: station [m] · y: distance
    travelled from the on point [m] · mass: Q ζ η / V [m²] · width, length: pattern W, L [m] · cos_psi ·
    skew [1/m]: the pattern's turn about the wall normal per metre of stroke, off the across direction, signed
    for the column's across coordinate x (towards larger s): a point at x dwells 1/(1 − skew · x) as long.
    """

    phi: np.ndarray
    s: np.ndarray
    y: np.ndarray
    mass: np.ndarray
    width: np.ndarray
    length: np.ndarray
    cos_psi: np.ndarray
    skew: np.ndarray | None = None


def deposit(grid: WallGrid, strokes: list[Stroke]) -> np.ndarray:
    """Film thickness (ns, nt) [m] of ``strokes`` on ``grid`` (see the module docstring)."""
    ns, nt = grid.s.size, grid.theta.size
    ds, dphi = grid.ds, grid.dtheta
    idx_all: list[np.ndarray] = []
    val_all: list[np.ndarray] = []
    for st in strokes:
        if st.phi.size < 2:
            continue
        y_end = float(st.y[-1])
        wmax, lmax = float(st.width.max()), float(st.length.max())
        dydphi0 = (st.y[1] - st.y[0]) / max(st.phi[1] - st.phi[0], 1e-12)
        dydphi1 = (st.y[-1] - st.y[-2]) / max(st.phi[-1] - st.phi[-2], 1e-12)
        margin = 0.5 * lmax / max(min(dydphi0, dydphi1), 1e-6)  # footprint reach beyond the ends, in φ
        c0 = math.floor((st.phi[0] - margin - grid.theta[0]) / dphi)
        c1 = math.ceil((st.phi[-1] + margin - grid.theta[0]) / dphi)
        cols = np.arange(c0, c1 + 1)
        phi = grid.theta[0] + cols * dphi
        s_c = np.interp(phi, st.phi, st.s)
        y = np.interp(phi, st.phi, st.y)
        y = np.where(phi < st.phi[0], st.y[0] + (phi - st.phi[0]) * dydphi0, y)
        y = np.where(phi > st.phi[-1], y_end + (phi - st.phi[-1]) * dydphi1, y)
        mass = np.interp(phi, st.phi, st.mass)
        W = np.interp(phi, st.phi, st.width)
        L = np.interp(phi, st.phi, st.length)
        cpsi = np.interp(phi, st.phi, st.cos_psi)
        skew = np.zeros_like(phi) if st.skew is None else np.interp(phi, st.phi, st.skew)
        if grid.periodic:
            gc = np.mod(cols, nt)
        else:
            keep = (cols >= 0) & (cols < nt)
            cols, gc, s_c, y, mass, W, L, cpsi, skew = (a[keep] for a in (cols, cols, s_c, y, mass, W, L, cpsi,
                                                                          skew))
        r = (s_c - grid.s[0]) / ds
        band = math.ceil(0.5 * wmax / (ds * 0.75)) + 2
        r0 = np.floor(r).astype(int)
        rows = r0[:, None] + np.arange(-band, band + 1)[None, :]
        ok = (rows >= 0) & (rows < ns)
        rows_c = np.clip(rows, 0, ns - 1)
        ri = np.clip(r0, 0, ns - 2)
        fr = np.clip(r - ri, 0.0, 1.0)
        ell_c = grid.ell[ri, gc] * (1 - fr) + grid.ell[ri + 1, gc] * fr
        x = (grid.ell[rows_c, gc[:, None]] - ell_c[:, None]) * cpsi[:, None]
        a2 = 1.0 - 4.0 * x * x / (W * W)[:, None]
        inside = ok & (a2 > 0.0)
        a2 = np.where(inside, a2, 0.0)
        val = (mass * 1.5 / W)[:, None] * a2
        if st.skew is not None:  # a turning pattern sweeps its ends along the stroke: one edge dwells longer
            val /= np.maximum(1.0 - skew[:, None] * x, 0.2)
        ends = (y < 0.5 * L) | (y > y_end - 0.5 * L)  # only there has a point seen part of the footprint
        if ends.any():
            hc = np.sqrt(a2[ends]) * (0.5 * L[ends])[:, None] + 1e-12
            ye = y[ends][:, None]
            val[ends] *= semicircle_cdf(ye / hc) - semicircle_cdf((ye - y_end) / hc)
        flat = rows_c * nt + gc[:, None]
        idx_all.append(flat[inside])
        val_all.append(val[inside])
    if not idx_all:
        return np.zeros((ns, nt))
    return np.bincount(np.concatenate(idx_all), np.concatenate(val_all), minlength=ns * nt).reshape(ns, nt)


def _ray_to_wall(duct: Duct, nozzle: np.ndarray, axis: np.ndarray, guess_m: float) -> np.ndarray:
    """λ such that nozzle + λ·axis is on the wall (secant method from the planned standoff)."""

    def gap(lam):
        s, th, rho = duct.wall_coords(nozzle + lam[:, None] * axis)
        return rho - duct.radius(np.clip(s, 0.0, duct.length_m), th)[0]

    l0 = np.full(nozzle.shape[0], guess_m)
    l1 = l0 * 1.05
    g0, g1 = gap(l0), gap(l1)
    for _ in range(12):
        den = g1 - g0
        l2 = l1 - g1 * (l1 - l0) / np.where(np.abs(den) > 1e-14, den, 1e-14)
        l0, g0 = l1, g1
        l1 = np.clip(l2, 0.2 * guess_m, 5.0 * guess_m)
        g1 = gap(l1)
        if np.max(np.abs(g1)) < 1e-9:
            break
    return l1


def strokes_on_duct(duct: Duct, record: SprayRecord, process: Process) -> list[Stroke]:
    """Split ``record`` into gun-on strokes and map each onto the duct wall."""
    on = np.asarray(record.gun_on, bool)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
    out: list[Stroke] = []
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        b = min(b + 1, on.size)  # the gun state holds until the next sample: the stroke ends at the off one
        if b - a < 2:
            continue
        sl = slice(a, b)
        noz = np.asarray(record.nozzle[sl], float)
        ax = np.asarray(record.axis[sl], float)
        ax = ax / np.linalg.norm(ax, axis=1, keepdims=True)
        lam = _ray_to_wall(duct, noz, ax, process.standoff_m)
        spot = noz + lam[:, None] * ax
        s, th, _ = duct.wall_coords(spot)
        phi = np.unwrap(th)
        # make φ increase; y then counts from the far end
        order = slice(None, None, -1) if phi[-1] < phi[0] else slice(None)
        t = np.asarray(record.t[sl], float)
        step = np.linalg.norm(np.diff(spot, axis=0), axis=1)
        y = np.concatenate([[0.0], np.cumsum(step)])
        speed = np.gradient(y, t)
        if np.any(speed <= 1e-4):
            k = int(np.argmax(speed <= 1e-4))
            raise PlanError(f"spray record at t = {t[k]:.3f} s: the spray centre stands still with the gun "
                            "on (the film model needs a moving stroke)")
        xs, xt = duct.wall_tangents(s, th)
        N = np.cross(xs, xt)
        N /= np.linalg.norm(N, axis=1, keepdims=True)
        T = np.gradient(spot, axis=0)
        T /= np.linalg.norm(T, axis=1, keepdims=True)
        nu = np.cross(N, T)
        nu /= np.linalg.norm(nu, axis=1, keepdims=True)
        cos_psi = np.abs(np.sum(xs * nu, axis=1)) / np.linalg.norm(xs, axis=1)
        kappa = duct.wall_curvature(s, th)
        q = np.asarray(record.flux_l_min[sl], float) / 60_000.0
        if not on[b - 1]:
            q[-1] = q[-2]  # the off sample closes the last interval, painted at the flux before it
        mass = q * process.solids_fraction * process.eta(kappa) / speed
        scale = lam / process.standoff_m
        W, L = process.width_m * scale, process.pattern_length_m * scale
        skew = None
        if record.pattern is not None:
            pat = np.asarray(record.pattern[sl], float)
            ca = np.clip(np.abs(np.sum(pat * nu, axis=1)) / np.linalg.norm(pat, axis=1), 0.0, 1.0)
            sa = np.sqrt(1.0 - ca * ca)
            W, L = np.hypot(W * ca, L * sa), np.hypot(L * ca, W * sa)
            # the pattern's turn off the across direction (either end of its long axis: it is symmetric),
            # per metre of travel: a point at x along ν moves by −(dψ/dt) x along the stroke. A wall point
            # dwells under the pattern while it travels its length L, so the turn is taken over L (a per-cycle
            # derivative would turn the jitter of measured positions into skew)
            p = pat * np.sign(np.sum(pat * nu, axis=1) + 1e-300)[:, None]
            psi = np.unwrap(np.arctan2(np.sum(np.cross(nu, p) * N, axis=1), np.sum(nu * p, axis=1)))
            ya, yb = np.maximum(y - 0.5 * L, y[0]), np.minimum(y + 0.5 * L, y[-1])
            skew = ((np.interp(yb, y, psi) - np.interp(ya, y, psi)) / np.maximum(yb - ya, 1e-9)
                    * np.sign(np.sum(nu * xs, axis=1)))
        y_o = y[order]
        if order.step == -1:
            y_o = y[-1] - y_o
        phi_o = np.maximum.accumulate(phi[order])  # tolerate jitter: peripheral strokes only
        phi_o = phi_o + np.arange(phi_o.size) * 1e-12
        out.append(Stroke(phi_o, s[order], y_o, mass[order], W[order], L[order], cos_psi[order],
                          None if skew is None else skew[order]))
    return out


@dataclass
class Coating:
    """The simulated film: ``thickness_m`` (ns, nt) on ``grid``, dimensionless against ``design_m``."""

    grid: WallGrid
    thickness_m: np.ndarray
    design_m: float
    stats: dict[str, dict[str, float]] = field(default_factory=dict)

    @property
    def film(self) -> np.ndarray:
        return self.thickness_m / self.design_m

    def max_deviation(self, region: str = "whole") -> float:
        """The larger relative deviation from the mean; infinite for a region that got no paint."""
        st = self.stats[region]
        if st["dev_pos"] is None:
            return float("inf")
        return max(st["dev_pos"], st["dev_neg"])


def region_masks(grid: WallGrid, length_m: float, edge_band_m: float) -> dict[str, np.ndarray]:
    s = grid.s[:, None]
    valid = (s >= edge_band_m) & (s <= length_m - edge_band_m)
    top = np.sin(grid.theta)[None, :] > 0
    front = s >= length_m / 2
    return {
        "front_bottom": valid & front & ~top,
        "front_top": valid & front & top,
        "back": valid & ~front & np.ones_like(top),
        "whole": valid & np.ones_like(top),
    }


def judged_band_m(process: Process) -> float:
    """The band at each end of the duct where a plan's film is not judged: the process's edge band, and at
    least half the pattern width W (the end rings' film tapers over W/2 beyond their centres, so a narrower
    edge band would judge the taper, not the plan)."""
    return max(process.edge_band_m, 0.5 * process.width_m)


def judged_mask(grid: WallGrid, length_m: float, process: Process) -> np.ndarray:
    """The wall where a plan's film is judged: between the :func:`judged_band_m` bands."""
    return region_masks(grid, length_m, judged_band_m(process))["whole"]


def out_of_tolerance(c: Coating, length_m: float, process: Process) -> dict[str, float] | None:
    """The worst wall point between the judged bands (:func:`judged_band_m`) whose film leaves the process's
    tolerance of the design film (what "in tolerance" counts), with the share of that wall outside it; None
    when all of it is within, or when the duct is too short to have such a region."""
    band = judged_band_m(process)
    mask = judged_mask(c.grid, length_m, process)
    if not mask.any():
        return None
    f = c.film
    off = np.where(mask, np.abs(f - 1.0), -1.0)
    i, j = divmod(int(np.argmax(off)), f.shape[1])
    if off[i, j] <= process.tolerance:
        return None
    a = c.grid.area
    share = float(np.sum(a[mask & (np.abs(f - 1.0) > process.tolerance)]) / np.sum(a[mask]))
    where = math.degrees(float(c.grid.theta[j])) if c.grid.periodic else float(c.grid.theta[j])
    return {"s_m": float(c.grid.s[i]), "theta": where, "film": float(f[i, j]), "share_out": share,
            "band_m": band, "row": i, "col": j}


def tolerance_text(bad: dict[str, float], process: Process, periodic: bool = True) -> str:
    where = f"θ {bad['theta']:.0f}°" if periodic else f"x {bad['theta']:.3f} m"
    return (f"{bad['film']:.3f} of the design film at s {bad['s_m']:.3f} m, {where} "
            f"({100 * bad['share_out']:.1f} % of the wall between the {bad['band_m']:.3f} m end bands is outside "
            f"the process tolerance ±{100 * process.tolerance:g} %)")


def statistics(film: np.ndarray, area: np.ndarray, mask: np.ndarray, tolerance: float) -> dict[str, float | None]:
    """Area-weighted min, max, mean, deviations from the mean (shares) and share within ±tolerance of 1.

    A region that got no paint (mean 0, e.g. not reached by a partial run) has no relative deviation: None.
    """
    f, a = film[mask], area[mask]
    if f.size == 0:
        raise PlanError("coating statistics: the region holds no wall (edge bands too wide?)")
    mean = float(np.sum(f * a) / np.sum(a))
    return {
        "min": float(f.min()),
        "max": float(f.max()),
        "mean": mean,
        "dev_pos": float(f.max() / mean - 1.0) if mean > 0 else None,
        "dev_neg": float(1.0 - f.min() / mean) if mean > 0 else None,
        "in_tolerance": float(np.sum(a[np.abs(f - 1.0) <= tolerance]) / np.sum(a)),
    }


def simulate(duct: Duct, record: SprayRecord, process: Process, design_m: float,
             grid: WallGrid | None = None) -> Coating:
    """Film on the whole duct from ``record``; statistics with the process's edge bands and tolerance."""
    grid = grid or WallGrid.for_duct(duct, process.coating_grid_m)
    h = deposit(grid, strokes_on_duct(duct, record, process))
    c = Coating(grid, h, design_m)
    film = c.film
    for name, mask in region_masks(grid, duct.length_m, process.edge_band_m).items():
        c.stats[name] = statistics(film, grid.area, mask, process.tolerance)
    return c


def design_thickness_m(process: Process, pitch_m: float, passes: int = 2) -> float:
    """The design dry film of ``passes`` sets of rings at wall pitch ``pitch_m`` on a plane:
    passes · Q ζ η0 / (V0 P) [m] (what 1.0 means in the statistics)."""
    return process.design_film_m(pitch_m, passes)


def simulate_tasks(duct: Duct, plan, grid: WallGrid | None = None) -> Coating:
    """The film a :class:`ductpaint.plans.tasks.TaskPlan` would leave as planned."""
    return simulate(duct, SprayRecord.from_tasks(plan), plan.process, plan.design_thickness_m(), grid)


def row(region: str, st: dict[str, float | None]) -> dict[str, Any]:
    """One row like the paper's Table 1 (deviations in %, None for a region that got no paint)."""

    def pct(share: float | None) -> float | None:
        return None if share is None else round(100 * share, 2)

    return {"region": region, "min": round(st["min"], 4), "max": round(st["max"], 4), "mean": round(st["mean"], 4),
            "dev_pos_pct": pct(st["dev_pos"]), "dev_neg_pct": pct(st["dev_neg"]),
            "in_tolerance_pct": pct(st["in_tolerance"])}


def table(coating: Coating) -> list[dict[str, Any]]:
    """Rows like the paper's Table 1."""
    return [row(name, coating.stats[name]) for name in REGIONS]


def deviation_text(r: dict[str, Any]) -> str:
    """'+a % / −b %' of a table row, or 'no paint'."""
    if r["dev_pos_pct"] is None:
        return "no paint"
    return f"+{r['dev_pos_pct']:.1f} % / −{r['dev_neg_pct']:.1f} %"
