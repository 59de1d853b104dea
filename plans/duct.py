"""The duct: an S-shaped centreline with cross-sections morphing from a circle to a rounded quadrangle.

World frame (metres): the inlet centre is the origin, the inlet axis is +x, the S-offset is along +z (up),
so the centreline lies in the x-z plane.

Centreline. Straight inlet of length ``a``, an S-bend spanning ``L_b`` in x, straight outlet of length ``c``:

    z(x) = H · S((x − a) / L_b),   S(ξ) = 10ξ³ − 15ξ⁴ + 6ξ⁵ (ξ clipped to [0, 1])

S' and S'' vanish at ξ = 0 and 1, so z is C2 and the curvature κ = z'' / (1 + z'²)^{3/2} is continuous,
zero on the straights. It is parametrised by arc length s ∈ [0, L] (``length_m``), s(x) = ∫ √(1 + z'²) dx.

Station frame ``(p, t, n, b)`` at s: p the centre, t the unit tangent, n the in-plane normal with n·z > 0
("up"), b = t × n = −y (constant). Because the curve is planar this frame is rotation-minimising (db/ds = 0)
and, unlike the Frenet frame, does not flip at the S's inflection. dt/ds = κ n, dn/ds = −κ t with κ signed
(κ > 0 where the centreline turns up).

Cross-sections. In the normal plane at s a wall point is

    X(s, θ) = p(s) + r(θ, s) · (cos θ · b + sin θ · n)

θ is measured from b ("right", looking downstream with z up) towards n ("up"): counter-clockwise seen
looking downstream. The radius blends the inlet circle R into the outlet quadrangle's radial function
r_q(θ) with a C2 weight w(s) (the same quintic S over the morph interval):

    r(θ, s) = (1 − w(s)) · R + w(s) · r_q(θ)

The outlet is a convex quadrangle given by its four corner points (u along b, v along n, the centreline at
(0, 0)) with a fillet of its own radius at each corner; r_q(θ) is the exact distance from the centre to its
boundary along the ray θ, smoothed with a Gaussian of σ = ``blend_m`` (default 2 cm) of wall so that the
curvature is continuous where a fillet meets an edge (a real duct's is; at 2 cm the wall moves by less than a
millimetre, and the gun's axis then turns without jumps in angular rate). A radial blend of two star-shaped
curves is star-shaped, so no section between them can self-intersect.

Wall curvature (peripheral, in the section plane; positive where the wall is concave seen from inside, i.e.
the section convex): κ_w = (r² + 2 r_θ² − r r_θθ) / (r² + r_θ²)^{3/2} [1/m]. Wall normal: the unit vector
along X_s × X_θ points out of the duct; :meth:`Duct.wall_normal` returns the inward one.

Refused duct files (:class:`PlanError`, naming the file and key): unknown or missing keys, wrong types,
corners that do not form a convex quadrangle in order (self-intersecting or concave), fillets that do not fit
on their edges, a centre outside the outlet, a centreline that folds (1 − κ·v ≤ 0.05 somewhere on the wall,
v the wall point's offset along n: neighbouring normal planes would cross inside the duct), and sections too
small for the gun's standoff (a peripheral wall curvature radius below standoff / 0.95, or a wall point
closer to the centreline than standoff + 5 cm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ductpaint.plans import envelope
from ductpaint.plans._reader import Reader, check_num, kind_of, read_yaml
from ductpaint.plans.errors import PlanError

DEFAULT_STANDOFF_M = 0.16  # the paper's gun standoff; plans pass the process file's value
STANDOFF_CURVATURE_LIMIT = 0.95  # κ_w · standoff must stay below this (the nozzle path stays a clean curve)
STANDOFF_CLEARANCE_M = 0.05  # the nozzle keeps this much room between itself and the centreline
FOLD_MARGIN = 0.05  # 1 − κ v must stay above this
_N_THETA = 4096  # samples of the outlet's radial function
BLEND_M = 0.02  # default fillet-to-edge blending (σ of a Gaussian along the outlet's wall) [m]
_N_X = 20001  # samples of the arc-length table
TWO_PI = 2.0 * math.pi
# generic bounds of a duct file's figures (the range a building's ducts span, with room): they keep the
# geometry finite; the planner's envelope (the ducts it promises to paint) is narrower
LENGTH_MAX_M = 20.0  # each straight, the bend's length along x, the S-offset
SECTION_MAX_M = 5.0  # the inlet's diameter, the outlet's corner coordinates and fillet radii


def _smooth(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic smoothstep S(ξ) and its first two derivatives (ξ clipped to [0, 1])."""
    x = np.clip(xi, 0.0, 1.0)
    inside = (xi > 0.0) & (xi < 1.0)
    s = x**3 * (10.0 - 15.0 * x + 6.0 * x * x)
    d1 = np.where(inside, 30.0 * x * x * (1.0 - x) ** 2, 0.0)
    d2 = np.where(inside, 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x), 0.0)
    return s, d1, d2


@dataclass(frozen=True)
class Outlet:
    """The outlet quadrangle: corners (4, 2) counter-clockwise in (u, v) [m], fillet radii (4,) [m]."""

    corners: np.ndarray
    radii: np.ndarray

    def pieces(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Tangent points A_i (incoming edge), B_i (outgoing edge), fillet centres C_i, outward edge normals
        of the incoming and outgoing edges, and the tangent lengths τ_i = ρ_i / tan(α_i / 2)."""
        P = self.corners
        prev, nxt = np.roll(P, 1, axis=0), np.roll(P, -1, axis=0)
        e_in = P - prev
        e_in /= np.linalg.norm(e_in, axis=1, keepdims=True)
        e_out = nxt - P
        e_out /= np.linalg.norm(e_out, axis=1, keepdims=True)
        cos_a = np.clip(np.sum(-e_in * e_out, axis=1), -1.0, 1.0)
        alpha = np.arccos(cos_a)  # interior angle
        tau = self.radii / np.tan(alpha / 2.0)
        A = P - tau[:, None] * e_in
        B = P + tau[:, None] * e_out
        bis = -e_in + e_out
        bis /= np.linalg.norm(bis, axis=1, keepdims=True)
        C = P + (self.radii / np.sin(alpha / 2.0))[:, None] * bis
        n_in = np.stack([e_in[:, 1], -e_in[:, 0]], axis=1)
        n_out = np.stack([e_out[:, 1], -e_out[:, 0]], axis=1)
        return A, B, C, n_in, n_out, tau

    def radial(self, theta: np.ndarray) -> np.ndarray:
        """r_q(θ): distance from (0, 0) to the filleted boundary along (cos θ, sin θ) [m]; NaN if missed."""
        A, B, C, n_in, n_out, _ = self.pieces()
        d = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
        best = np.full(theta.shape, np.inf)
        eps = 1e-12
        for i in range(4):
            # arc of corner i: larger root of |t d − C|² = ρ²
            dc = d @ C[i]
            disc = dc * dc - C[i] @ C[i] + self.radii[i] ** 2
            t = dc + np.sqrt(np.where(disc >= 0.0, disc, np.nan))
            h = t[..., None] * d - C[i]
            ok = (disc >= 0.0) & (t > 0.0)
            ok &= (n_in[i, 0] * h[..., 1] - n_in[i, 1] * h[..., 0]) >= -1e-9
            ok &= (h[..., 0] * n_out[i, 1] - h[..., 1] * n_out[i, 0]) >= -1e-9
            best = np.where(ok & (t < best), t, best)
            # edge from B_i to A_{i+1}
            b0, a1 = B[i], A[(i + 1) % 4]
            e = a1 - b0
            den = d[..., 0] * e[1] - d[..., 1] * e[0]
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (b0[0] * e[1] - b0[1] * e[0]) / den
                u = (b0[0] * d[..., 1] - b0[1] * d[..., 0]) / den
            ok = (np.abs(den) > eps) & (t > 0.0) & (u >= -1e-9) & (u <= 1.0 + 1e-9)
            best = np.where(ok & (t < best), t, best)
        return np.where(np.isfinite(best), best, np.nan)


class Duct:
    """The duct model. Build it with :func:`load_duct` (or :func:`parse_duct`); all lengths in metres.

    Vectorised: every method taking ``s`` or ``theta`` takes scalars or arrays (broadcast together).
    """

    def __init__(self, name: str, inlet_straight_m: float, bend_length_m: float, outlet_straight_m: float,
                 offset_m: float, inlet_diameter_m: float, outlet: Outlet, morph_start_m: float,
                 morph_end_m: float, source: Path | None = None, blend_m: float = BLEND_M) -> None:
        self.name = name
        self.source = source
        self._a, self._lb, self._c, self._h = inlet_straight_m, bend_length_m, outlet_straight_m, offset_m
        self.inlet_straight_m, self.bend_length_m = inlet_straight_m, bend_length_m  # the file's centreline
        self.outlet_straight_m, self.offset_m = outlet_straight_m, offset_m
        self.inlet_radius_m = inlet_diameter_m / 2.0
        self.outlet = outlet
        self.morph_start_m, self.morph_end_m = morph_start_m, morph_end_m
        x_len = self._a + self._lb + self._c
        self._x_tab = np.linspace(0.0, x_len, _N_X)
        g = np.sqrt(1.0 + self._dz(self._x_tab)[1] ** 2)
        # Simpson on each interval (midpoint from the analytic slope): s(x) to ~1e-15 m
        xm = 0.5 * (self._x_tab[1:] + self._x_tab[:-1])
        gm = np.sqrt(1.0 + self._dz(xm)[1] ** 2)
        steps = (g[1:] + 4.0 * gm + g[:-1]) / 6.0 * np.diff(self._x_tab)
        self._s_tab = np.concatenate([[0.0], np.cumsum(steps)])
        self._dxds = 1.0 / g
        self.length_m = float(self._s_tab[-1])
        self._theta_tab = np.linspace(0.0, TWO_PI, _N_THETA, endpoint=False)
        rq = outlet.radial(self._theta_tab)
        if not np.all(np.isfinite(rq)):
            raise PlanError("outlet section does not enclose the centreline")
        # blend the fillets into the edges (Gaussian of σ = blend_m of wall): the curvature becomes
        # continuous, so the gun's axis turns without jumps in angular rate (0.02 m: the wall moves < 1 mm)
        k = np.fft.rfftfreq(_N_THETA, d=1.0 / _N_THETA)
        self.blend_m = blend_m
        sigma = blend_m / float(np.mean(rq))
        spec = np.fft.rfft(rq) * np.exp(-0.5 * (k * sigma) ** 2)
        self._rq = np.fft.irfft(spec, n=_N_THETA)
        self._rq1 = np.fft.irfft(spec * (1j * k), n=_N_THETA)
        self._rq2 = np.fft.irfft(spec * (-(k**2)), n=_N_THETA)
        self._b = np.array([0.0, -1.0, 0.0])

    # --- centreline -------------------------------------------------------------------------------------

    def _dz(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s, d1, d2 = _smooth((np.asarray(x, float) - self._a) / self._lb)
        return self._h * s, self._h * d1 / self._lb, self._h * d2 / self._lb**2

    def _x_of_s(self, s: np.ndarray) -> np.ndarray:
        """x(s) by cubic Hermite interpolation of the arc-length table (dx/ds = 1/√(1 + z'²) at the knots)."""
        k = np.clip(np.searchsorted(self._s_tab, s) - 1, 0, self._s_tab.size - 2)
        s0, s1 = self._s_tab[k], self._s_tab[k + 1]
        h = s1 - s0
        u = (s - s0) / h
        h00, h10 = (1 + 2 * u) * (1 - u) ** 2, u * (1 - u) ** 2
        h01, h11 = u * u * (3 - 2 * u), u * u * (u - 1)
        return (h00 * self._x_tab[k] + h10 * h * self._dxds[k] + h01 * self._x_tab[k + 1]
                + h11 * h * self._dxds[k + 1])

    def _centreline(self, s) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """p, t, n (…, 3) and the signed curvature κ (…) at s; beyond the ends along the end tangents."""
        s = np.asarray(s, float)
        sc = np.clip(s, 0.0, self.length_m)
        x = self._x_of_s(sc)
        z, z1, z2 = self._dz(x)
        g = np.sqrt(1.0 + z1 * z1)
        zero = np.zeros_like(x)
        t = np.stack([1.0 / g, zero, z1 / g], axis=-1)
        n = np.stack([-z1 / g, zero, 1.0 / g], axis=-1)
        p = np.stack([x, zero, z], axis=-1) + (s - sc)[..., None] * t
        kappa = np.where(s == sc, z2 / g**3, 0.0)
        return p, t, n, kappa

    def frame(self, s) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Station frame at arc length s [m]: centre p, unit tangent t, normal n ("up"), binormal b = t × n.

        Each is (3,) for a scalar s, (…, 3) for an array. Beyond [0, L] the frame continues along the end
        tangent (useful for points of the arm behind the inlet).
        """
        p, t, n, _ = self._centreline(s)
        b = np.broadcast_to(self._b, p.shape).copy()
        return p, t, n, b

    def centre(self, s) -> np.ndarray:
        """Centre of the cross-section at s [m] (…, 3)."""
        return self._centreline(s)[0]

    def centreline_curvature(self, s) -> np.ndarray:
        """Signed curvature κ(s) of the centreline [1/m] (dt/ds = κ n)."""
        return self._centreline(s)[3]

    # --- sections ---------------------------------------------------------------------------------------

    def _weight(self, s) -> tuple[np.ndarray, np.ndarray]:
        span = self.morph_end_m - self.morph_start_m
        w, w1, _ = _smooth((np.asarray(s, float) - self.morph_start_m) / span)
        return w, w1 / span

    def radius(self, s, theta) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """r(θ, s) [m] and its derivatives r_θ [m/rad], r_θθ [m/rad²], r_s [m/m]."""
        s, theta = np.broadcast_arrays(np.asarray(s, float), np.asarray(theta, float))
        w, w1 = self._weight(s)
        th = np.mod(theta, TWO_PI)
        rq = np.interp(th, self._theta_tab, self._rq, period=TWO_PI)
        rq1 = np.interp(th, self._theta_tab, self._rq1, period=TWO_PI)
        rq2 = np.interp(th, self._theta_tab, self._rq2, period=TWO_PI)
        R = self.inlet_radius_m
        return (1 - w) * R + w * rq, w * rq1, w * rq2, w1 * (rq - R)

    def wall_point(self, s, theta) -> np.ndarray:
        """X(s, θ): the wall point at station s [m], angle θ [rad] (…, 3)."""
        s, theta = np.broadcast_arrays(np.asarray(s, float), np.asarray(theta, float))
        p, _, n, _ = self._centreline(s)
        r = self.radius(s, theta)[0]
        return p + r[..., None] * (np.cos(theta)[..., None] * self._b + np.sin(theta)[..., None] * n)

    def wall_tangents(self, s, theta) -> tuple[np.ndarray, np.ndarray]:
        """∂X/∂s [m/m] and ∂X/∂θ [m/rad] at (s, θ) (…, 3) each."""
        s, theta = np.broadcast_arrays(np.asarray(s, float), np.asarray(theta, float))
        _, t, n, kappa = self._centreline(s)
        r, r1, _, rs = self.radius(s, theta)
        c, si = np.cos(theta)[..., None], np.sin(theta)[..., None]
        e_r = c * self._b + si * n
        e_t = -si * self._b + c * n
        xs = (1.0 - kappa * r * np.sin(theta))[..., None] * t + rs[..., None] * e_r
        xt = r1[..., None] * e_r + r[..., None] * e_t
        return xs, xt

    def wall_normal(self, s, theta) -> np.ndarray:
        """Unit wall normal pointing into the duct at (s, θ) (…, 3)."""
        xs, xt = self.wall_tangents(s, theta)
        nrm = np.cross(xs, xt)
        return -nrm / np.linalg.norm(nrm, axis=-1, keepdims=True)

    def wall_curvature(self, s, theta) -> np.ndarray:
        """Peripheral wall curvature at (s, θ) [1/m]: the section curve's curvature, > 0 concave from inside.

        κ_w = (r² + 2 r_θ² − r r_θθ) / (r² + r_θ²)^{3/2}; 1/R on the inlet circle, 0 on a flat side.
        """
        r, r1, r2, _ = self.radius(s, theta)
        return (r * r + 2 * r1 * r1 - r * r2) / (r * r + r1 * r1) ** 1.5

    def wall_normal_at(self, points) -> np.ndarray:
        """Inward unit wall normal at the wall points nearest (radially, in their section) to ``points``."""
        s, theta, _ = self.wall_coords(points)
        return self.wall_normal(s, theta)

    def wall_curvature_at(self, points) -> np.ndarray:
        """Peripheral wall curvature [1/m] at the wall points nearest (radially) to ``points``."""
        s, theta, _ = self.wall_coords(points)
        return self.wall_curvature(s, theta)

    def section(self, s: float, m: int = 256) -> np.ndarray:
        """m wall points of the cross-section at s, at θ_k = 2πk/m (m, 3)."""
        return self.wall_point(np.full(m, float(s)), np.linspace(0.0, TWO_PI, m, endpoint=False))

    def perimeter(self, s) -> np.ndarray:
        """Perimeter of the cross-section at s [m]."""
        s = np.asarray(s, float)
        th = np.linspace(0.0, TWO_PI, 1025)[:-1]
        r, r1, _, _ = self.radius(s[..., None], th)
        return np.sum(np.sqrt(r * r + r1 * r1), axis=-1) * (TWO_PI / th.size)

    # --- points in space --------------------------------------------------------------------------------

    def locate(self, points) -> np.ndarray:
        """Arc length of the station whose normal plane holds each point: (…, 3) → (…) [m].

        Solves (X − p(s)) · t(s) = 0 by Newton's method from the x coordinate's station
        (d/ds of the residual is −(1 − κ (X − p)·n)). Points before the inlet or past the outlet get s < 0 or
        s > L along the end tangents. Unique inside the duct because the file check keeps 1 − κ v > 0.
        """
        X = np.asarray(points, float)
        s = np.interp(X[..., 0], self._x_tab, self._s_tab, left=np.nan, right=np.nan)
        s = np.where(X[..., 0] < 0.0, X[..., 0], s)
        s = np.where(X[..., 0] > self._x_tab[-1], self.length_m + (X[..., 0] - self._x_tab[-1]), s)
        for _ in range(8):
            p, t, n, kappa = self._centreline(s)
            d = X - p
            f = np.sum(d * t, axis=-1)
            fp = 1.0 - kappa * np.sum(d * n, axis=-1)
            step = f / np.where(np.abs(fp) > 0.2, fp, 0.2)
            s = s + step
            if np.all(np.abs(step) < 1e-10):
                break
        return s

    def wall_coords(self, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s, θ, ρ) of points: station [m], angle in its section [rad, 0..2π), distance from centre [m]."""
        X = np.asarray(points, float)
        s = self.locate(X)
        p, _, n, _ = self._centreline(s)
        d = X - p
        u, v = d @ self._b, np.sum(d * n, axis=-1)
        return s, np.mod(np.arctan2(v, u), TWO_PI), np.hypot(u, v)

    def inside(self, points, margin_m: float = 0.0) -> np.ndarray:
        """True for points strictly inside the duct, at least ``margin_m`` from the wall (radially)."""
        s, theta, rho = self.wall_coords(points)
        inside_s = (s >= 0.0) & (s <= self.length_m)
        r = self.radius(np.clip(s, 0.0, self.length_m), theta)[0]
        return inside_s & (rho < r - margin_m)

    def mesh(self, ds_m: float = 0.02, m: int = 128) -> tuple[np.ndarray, np.ndarray]:
        """Inner-surface mesh: vertices (k·m, 3) on k stations ``ds_m`` apart (ends included), m around;
        triangles (2·(k−1)·m, 3) as vertex indices, wound so that their normals point into the duct."""
        k = max(2, math.ceil(self.length_m / ds_m) + 1)
        s = np.linspace(0.0, self.length_m, k)
        th = np.linspace(0.0, TWO_PI, m, endpoint=False)
        v = self.wall_point(s[:, None], th[None, :]).reshape(-1, 3)
        i, j = np.meshgrid(np.arange(k - 1), np.arange(m), indexing="ij")
        a = i * m + j
        b = (i + 1) * m + j
        c = (i + 1) * m + (j + 1) % m
        d = i * m + (j + 1) % m
        tri = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
        return v, tri

    # --- checks -----------------------------------------------------------------------------------------

    def check_standoff(self, standoff_m: float, where: str = "") -> None:
        """Refuse sections too small for the gun at ``standoff_m`` (see the module docstring)."""
        s = np.linspace(0.0, self.length_m, 121)[:, None]
        th = np.linspace(0.0, TWO_PI, 720, endpoint=False)[None, :]
        kw = self.wall_curvature(s, th)
        r = self.radius(s, th)[0]
        prefix = f"{where}: " if where else ""
        k = np.unravel_index(np.argmax(kw), kw.shape)
        if kw[k] * standoff_m >= STANDOFF_CURVATURE_LIMIT:
            raise PlanError(
                f"{prefix}section at s = {s[k[0], 0]:.3f} m, θ = {math.degrees(th[0, k[1]]):.0f}°: wall "
                f"curvature radius {1 / kw[k]:.3f} m is too tight for the standoff {standoff_m:g} m "
                f"(needs at least {standoff_m / STANDOFF_CURVATURE_LIMIT:.3f} m): widen the corner radii")
        k = np.unravel_index(np.argmin(r), r.shape)
        if r[k] < standoff_m + STANDOFF_CLEARANCE_M:
            raise PlanError(
                f"{prefix}section at s = {s[k[0], 0]:.3f} m, θ = {math.degrees(th[0, k[1]]):.0f}°: wall only "
                f"{r[k]:.3f} m from the centreline, too small for the standoff {standoff_m:g} m plus "
                f"{STANDOFF_CLEARANCE_M:g} m of room")

    def _check_fold(self, where: str) -> None:
        s = np.linspace(0.0, self.length_m, 601)[:, None]
        th = np.linspace(0.0, TWO_PI, 360, endpoint=False)[None, :]
        kappa = self.centreline_curvature(s)
        v = self.radius(s, th)[0] * np.sin(th)
        margin = 1.0 - kappa * v
        k = np.unravel_index(np.argmin(margin), margin.shape)
        if margin[k] <= FOLD_MARGIN:
            raise PlanError(
                f"{where}: centreline: the centreline folds at s = {s[k[0], 0]:.3f} m: its curvature radius "
                f"{1 / abs(kappa[k[0], 0]):.3f} m is smaller than the section's reach {abs(v[k]):.3f} m, so "
                "neighbouring cross-sections cross inside the duct: lengthen the bend or reduce the offset")


# --- loading ----------------------------------------------------------------------------------------------

_TOP = {"name", "centreline", "inlet", "outlet", "morph"}
_CENTRELINE = {"inlet_straight_m", "bend_length_m", "outlet_straight_m", "offset_m"}


def _outlet(r: Reader) -> Outlet:
    r.mapping({"corners_m", "corner_radii_m", "blend_m"}, {"corners_m", "corner_radii_m"})
    cr = r.sub("corners_m")
    if not isinstance(cr.data, list) or len(cr.data) != 4:
        got = f"{len(cr.data)} points" if isinstance(cr.data, list) else kind_of(cr.data)
        raise cr.fail(f"expected a list of 4 corner points [u, v], got {got}")
    corners = np.array([_point(cr, i) for i in range(4)])
    radii = np.array(r.num_list("corner_radii_m", length=4, lo=0.0, lo_open=True, hi=SECTION_MAX_M))
    edges = np.roll(corners, -1, axis=0) - corners
    cross = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
    if np.all(cross < 0):  # clockwise: same shape, turn it round
        corners, radii = corners[::-1].copy(), radii[::-1].copy()
    elif not np.all(cross > 0):
        raise cr.fail("the corners do not form a convex quadrangle in order (the outline crosses itself "
                      "or is concave): list them going round the section")
    out = Outlet(corners, radii)
    _, _, _, _, _, tau = out.pieces()
    lengths = np.linalg.norm(np.roll(corners, -1, axis=0) - corners, axis=1)
    for i in range(4):
        j = (i + 1) % 4
        if tau[i] + tau[j] > lengths[i] + 1e-12:
            raise r.fail(f"the fillets of corners {i} and {j} ({radii[i]:g} m, {radii[j]:g} m) overlap on "
                         f"their edge of {lengths[i]:.3f} m: make the radii smaller", "corner_radii_m")
    if not np.all(np.isfinite(out.radial(np.linspace(0.0, TWO_PI, 720, endpoint=False)))):
        raise cr.fail("the centreline (u, v) = (0, 0) is not inside the outlet section")
    return out


def _point(r: Reader, i: int) -> list[float]:
    sub = r.sub(i)
    if not isinstance(sub.data, list) or len(sub.data) != 2:
        raise sub.fail(f"expected a point [u, v] in metres, got {kind_of(sub.data)}")
    return [check_num(sub, k, x, -SECTION_MAX_M, SECTION_MAX_M, False) for k, x in enumerate(sub.data)]


def parse_duct(data, file: str = "<duct>", standoff_m: float = DEFAULT_STANDOFF_M) -> Duct:
    """Validate a parsed duct document and build the :class:`Duct`; raises :class:`PlanError`."""
    r = Reader(file, data)
    r.mapping(_TOP, _TOP - {"morph"})
    name = r.str("name")
    c = r.sub("centreline")
    c.mapping(_CENTRELINE, _CENTRELINE)
    a = c.num("inlet_straight_m", lo=0.0, hi=LENGTH_MAX_M)
    lb = c.num("bend_length_m", lo=0.0, lo_open=True, hi=LENGTH_MAX_M)
    co = c.num("outlet_straight_m", lo=0.0, hi=LENGTH_MAX_M)
    h = c.num("offset_m", lo=-LENGTH_MAX_M, hi=LENGTH_MAX_M)
    inlet = r.sub("inlet")
    inlet.mapping({"diameter_m"}, {"diameter_m"})
    dia = inlet.num("diameter_m", lo=0.0, lo_open=True, hi=SECTION_MAX_M)
    outlet = _outlet(r.sub("outlet"))
    blend = r.sub("outlet").num("blend_m", BLEND_M, lo=0.005, hi=0.1)
    x_len = a + lb + co
    m = r.sub_or_empty("morph")
    m.mapping({"start_m", "end_m"}, set())
    start = m.num("start_m", 0.0, lo=0.0, hi=3 * LENGTH_MAX_M)
    end = m.num("end_m", x_len, lo=0.0, hi=3 * LENGTH_MAX_M)
    try:
        duct = Duct(name, a, lb, co, h, dia, outlet, 0.0, 1.0, blend_m=blend)
    except PlanError as exc:
        raise r.fail(str(exc), "outlet") from None
    if not start < end <= duct.length_m + 1e-9:
        raise m.fail(f"need 0 <= start_m < end_m <= the centreline length {duct.length_m:.3f} m, got "
                     f"[{start:g}, {end:g}]", "end_m")
    duct = Duct(name, a, lb, co, h, dia, outlet, start, end, blend_m=blend)
    duct._check_fold(file)
    duct.check_standoff(standoff_m, file)
    return duct


def load_duct(path: str | Path, standoff_m: float = DEFAULT_STANDOFF_M) -> Duct:
    """Read and validate a duct file (see ``config/duct-s.yaml``) and check it lies inside the envelope
    (:mod:`ductpaint.plans.envelope`); raises :class:`PlanError`.

    ``standoff_m`` is the gun standoff the sections must leave room for (the process file's value).
    """
    path = Path(path)
    duct = parse_duct(read_yaml(path), str(path), standoff_m)
    envelope.check(duct, str(path))  # what the arm cannot paint is refused before any planning time
    duct.source = path.resolve()
    return duct
