"""Ring paths of the discontinuous peripheral method (paper 2.2.1) with interlacing (2.2.2).

A ring is a closed curve round the duct wall; the spray centre goes once round it with the gun on, the gun
pointing along the inward wall normal at the constant standoff. Two sets: pass A with rings a wall pitch
P = W − D apart, pass B the same rings moved on by C = c·W. Rings alternate direction, so the gun's
cumulative rotation about the duct axis stays within one turn (the hoses allow about 420°).

Where the rings go (``method``):

* ``normal``: the wall's intersections with planes normal to the centreline at s_k = k·P (pass B at
  C + k·P), the paper's rings. In a bend the wall between two such planes is longer on the outer wall than
  on the inner, by the factor 1 − κ·v (κ the centreline curvature, v the wall point's offset along n):
  about ±8 % of the pitch in the reference duct, enough to spoil the interlaced film (the optimum is sharp).
* ``normal-speed``: the same rings, with the sweep speed varied around the ring in inverse proportion to
  the local wall pitch (:func:`wall_pitch_ratio`). Restores the mean film but not the superposed profile's
  shape, which depends on the local overlap d.
* ``parallel``: wall-pitch planes. Each plane is marched from the previous one by moving every point of
  the previous ring the pitch along the wall, perpendicular to the ring, and fitting a plane to the moved
  points (least squares). In an S whose inlet and outlet are parallel the planes come out (nearly) parallel
  to one another across the bends, each ring a slightly tilted closed planar curve. A plane cannot follow a
  morphing section exactly: about ±2 % of pitch remain in the reference duct.
* ``parallel-speed`` (default): the wall-pitch planes, with the sweep speed following that residual pitch.
  Planar rings, smooth for the arm (geodesic curvature in the wall below 1 /m).
* ``offset``: wall-offset rings, the exact answer to "keep the wall pitch uniform": ring k+1 is the
  parallel curve on the wall at distance P from ring k (every point moved P across the ring, in two half
  steps), no longer planar. Parallel curves focus where a ring is concave ahead (they would grow cusps after
  many steps), so each ring keeps only the first 16 Fourier modes of σ(θ): the wall pitch stays uniform to
  about ±0.1 %, ±1 % on the last rings. The price: where the parallel curves focus (the bottom of the
  second bend here) the rings grow pointed, up to 9 /m of geodesic curvature, hard on the arm.
* ``offset-speed``: wall-offset rings with the sweep speed following their residual pitch.

Pass B's ring k is always ring A_k moved by C the same way, so the interlacing offset is exact too.

Rings are parametrised by the duct's section angle θ: ring k is s = σ_k(θ), for a plane found by Newton's
method on (X(s, θ) − p_k) · m_k = 0 (p_k, m_k the plane's point and unit normal), for an offset ring
interpolated in its table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ductpaint.plans.duct import TWO_PI, Duct
from ductpaint.plans.errors import PlanError

_MARCH_POINTS = 96  # ring points used to march a plane
SEAM_THETA = 1.5 * math.pi  # rings start and end at the bottom of the section (θ = 270°)


@dataclass(frozen=True)
class RingPlane:
    """Where a ring lies. A plane: a point on it (on the centreline) [m] and its unit normal (downstream).
    A wall-offset ring (``table`` set) is not planar: σ(θ_k) at θ_k = 2πk/K, interpolated periodically;
    ``point`` and ``normal`` are then its least-squares plane (for reports and for the entry and exit)."""

    point: np.ndarray
    normal: np.ndarray
    s_centre: float  # station of ``point`` on the centreline [m]
    table: np.ndarray | None = None  # (K,) σ at θ_k, for rings that are not planar


def _table_eval(table: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """σ(θ) and dσ/dθ from a periodic table (periodic cubic Hermite with central-difference slopes)."""
    K = table.size
    h = TWO_PI / K
    slope = (np.roll(table, -1) - np.roll(table, 1)) / (2 * h)
    x = np.mod(theta, TWO_PI) / h
    k = np.minimum(x.astype(int), K - 1)
    u = x - k
    k1 = (k + 1) % K
    p0, p1, m0, m1 = table[k], table[k1], slope[k] * h, slope[k1] * h
    s = ((2 * u**3 - 3 * u**2 + 1) * p0 + (u**3 - 2 * u**2 + u) * m0 + (-2 * u**3 + 3 * u**2) * p1
         + (u**3 - u**2) * m1)
    ds = ((6 * u**2 - 6 * u) * p0 + (3 * u**2 - 4 * u + 1) * m0 + (-6 * u**2 + 6 * u) * p1
          + (3 * u**2 - 2 * u) * m1) / h
    return s, ds


def ring_stations(duct: Duct, plane: RingPlane, theta) -> np.ndarray:
    """σ(θ): the station of the wall point at angle θ on the ring (a plane: Newton, vectorised)."""
    theta = np.asarray(theta, float)
    if plane.table is not None:
        return _table_eval(plane.table, theta)[0]
    s = np.full(theta.shape, plane.s_centre)
    for _ in range(30):
        X = duct.wall_point(s, theta)
        xs, _ = duct.wall_tangents(s, theta)
        g = (X - plane.point) @ plane.normal
        dg = xs @ plane.normal
        step = g / np.where(np.abs(dg) > 0.1, dg, 0.1)
        s = s - np.clip(step, -0.2, 0.2)
        if np.max(np.abs(step)) < 1e-11:
            break
    return s


def normal_plane(duct: Duct, s: float) -> RingPlane:
    p, t, _, _ = duct.frame(float(s))
    return RingPlane(p, t, float(s))


def _ring_geometry(duct: Duct, plane: RingPlane, theta: np.ndarray):
    """Wall points, inward normals and unit across-ring wall directions (downstream) at angles θ."""
    s = ring_stations(duct, plane, theta)
    X = duct.wall_point(s, theta)
    N = duct.wall_normal(s, theta)
    xs, xt = duct.wall_tangents(s, theta)
    # ring tangent: dX/dθ along the ring = X_s σ' + X_θ, with σ' = −(X_θ·m)/(X_s·m) from the plane equation
    if plane.table is not None:
        ds_dth = _table_eval(plane.table, theta)[1]
    else:
        ds_dth = -(xt @ plane.normal) / (xs @ plane.normal)
    T = xs * ds_dth[:, None] + xt
    T /= np.linalg.norm(T, axis=1, keepdims=True)
    D = np.cross(T, N)
    D *= np.sign(np.sum(D * xs, axis=1))[:, None]
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    return s, X, N, T, D


def march(duct: Duct, plane: RingPlane, distance_m: float) -> RingPlane:
    """The plane whose ring lies ``distance_m`` downstream of ``plane``'s ring, measured along the wall
    perpendicular to the ring, everywhere round it (least-squares plane through the moved points)."""
    theta = np.linspace(0.0, TWO_PI, _MARCH_POINTS, endpoint=False)
    _, X, _, _, D = _ring_geometry(duct, plane, theta)
    moved = X + distance_m * D
    # back onto the wall (the step is a chord of a gently curved wall: radial projection in its section)
    s, th, _ = duct.wall_coords(moved)
    W = duct.wall_point(s, th)
    # weight by the ring's arc length per sample so that tight corners do not dominate the fit
    w = np.linalg.norm(np.roll(X, -1, axis=0) - np.roll(X, 1, axis=0), axis=1)
    c = np.sum(W * w[:, None], axis=0) / w.sum()
    _, _, vt = np.linalg.svd((W - c) * np.sqrt(w)[:, None], full_matrices=False)
    m = vt[-1]
    s_c = float(duct.locate(c))
    _, t, _, _ = duct.frame(s_c)
    if m @ t < 0:
        m = -m
    # the plane's point on the centreline: intersect the centreline with the plane (Newton on s)
    for _ in range(20):
        p, t, _, _ = duct.frame(s_c)
        g = (p - c) @ m
        step = g / max(t @ m, 0.2)
        s_c -= step
        if abs(step) < 1e-12:
            break
    p, _, _, _ = duct.frame(s_c)
    return RingPlane(p, m, s_c)


_OFFSET_POINTS = 720  # table size of wall-offset rings
_OFFSET_MODES = 16  # Fourier modes of σ(θ) kept for a wall-offset ring


def march_offset(duct: Duct, ring: RingPlane, distance_m: float) -> RingPlane:
    """The wall-offset ring ``distance_m`` downstream of ``ring``: every point moved that far along the wall,
    perpendicular to the ring (the parallel curve on the wall), tabulated as σ(θ)."""
    theta = np.linspace(0.0, TWO_PI, _OFFSET_POINTS, endpoint=False)
    X = None
    W = None
    for half in (0.5, 0.5):  # two half steps, the direction re-taken on the wall half way
        if W is None:
            _, X, _, _, D = _ring_geometry(duct, ring, theta)
            start = X
        else:
            s_mid, th_mid, _ = duct.wall_coords(W)
            N = duct.wall_normal(s_mid, th_mid)
            T = np.roll(W, -1, axis=0) - np.roll(W, 1, axis=0)
            D = np.cross(T, N)
            xs, _ = duct.wall_tangents(s_mid, th_mid)
            D *= np.sign(np.sum(D * xs, axis=1))[:, None]
            D /= np.linalg.norm(D, axis=1, keepdims=True)
            start = W
        moved = start + half * distance_m * D
        s, th, _ = duct.wall_coords(moved)
        W = duct.wall_point(s, th)
    s, th, _ = duct.wall_coords(W)
    order = np.argsort(th)
    th_s, s_s = th[order], s[order]
    table = np.interp(theta, np.concatenate([th_s - TWO_PI, th_s, th_s + TWO_PI]), np.tile(s_s, 3))
    # parallel curves amplify short wiggles step after step: keep the ring's smooth shape only
    spec = np.fft.rfft(table)
    spec[_OFFSET_MODES + 1:] = 0.0
    table = np.fft.irfft(spec, n=_OFFSET_POINTS)
    c = W.mean(axis=0)
    _, _, vt = np.linalg.svd(W - c, full_matrices=False)
    m = vt[-1] if vt[-1] @ duct.frame(float(duct.locate(c)))[1] > 0 else -vt[-1]
    s_c = float(duct.locate(c))
    return RingPlane(duct.centre(s_c), m, s_c, table)


def ring_span(duct: Duct, plane: RingPlane, m: int = 180) -> tuple[float, float]:
    """Least and greatest station of the ring's wall points [m]."""
    s = ring_stations(duct, plane, np.linspace(0.0, TWO_PI, m, endpoint=False))
    return float(s.min()), float(s.max())


def ring_planes(duct: Duct, pitch_m: float, offset_m: float, method: str = "parallel",
                start_m: float = 0.0) -> tuple[list[RingPlane], list[RingPlane]]:
    """Planes of pass A (from ``start_m`` every ``pitch_m``) and pass B (each A plane moved ``offset_m``),
    both in upstream-to-downstream order, every ring wholly inside the duct [0, L]."""
    if pitch_m <= 0:
        raise PlanError(f"ring pitch must be positive, got {pitch_m:g} m")
    if not 0.0 <= offset_m < pitch_m + 1e-12:
        raise PlanError(f"interlacing offset {offset_m:g} m must lie in [0, pitch {pitch_m:g} m)")
    L = duct.length_m
    a: list[RingPlane] = []
    b: list[RingPlane] = []
    if method in ("normal", "normal-speed"):
        k = 0
        while start_m + k * pitch_m <= L + 1e-9:
            a.append(normal_plane(duct, start_m + k * pitch_m))
            if start_m + k * pitch_m + offset_m <= L + 1e-9:
                b.append(normal_plane(duct, start_m + k * pitch_m + offset_m))
            k += 1
        return a, b
    if method not in ("parallel", "parallel-speed", "offset", "offset-speed"):
        raise PlanError(f"unknown ring method {method!r} (offset, offset-speed, parallel, parallel-speed, "
                        "normal, normal-speed)")
    step = march_offset if method.startswith("offset") else march
    plane = normal_plane(duct, start_m)
    for _ in range(10_000):
        lo, hi = ring_span(duct, plane)
        if hi > L + 1e-6 or lo < -1e-6:
            break
        a.append(plane)
        if offset_m > 0:
            pb = step(duct, plane, offset_m)
            lo_b, hi_b = ring_span(duct, pb)
            if hi_b <= L + 1e-6 and lo_b >= -1e-6:
                b.append(pb)
        else:
            b.append(plane)
        plane = step(duct, plane, pitch_m)
    return a, b


@dataclass(frozen=True)
class RingPath:
    """One ring as the spray centre paints it: M + 1 samples, the last back at the first (closed).

    ``theta_unwrapped`` runs from SEAM_THETA to SEAM_THETA ± 2π in painting order; ``roll`` is the gun's
    cumulative rotation about the duct axis, θ_unwrapped − SEAM_THETA − π ∈ [−π, π] [rad].
    """

    plane: RingPlane
    direction: int  # +1: θ increasing (counter-clockwise looking downstream), −1: decreasing
    s: np.ndarray  # (M+1,) station of each wall point [m]
    theta_unwrapped: np.ndarray  # (M+1,) [rad]
    wall: np.ndarray  # (M+1, 3) spray-centre points on the wall [m]
    normal: np.ndarray  # (M+1, 3) inward wall normal (the nozzle sits at wall + standoff · normal)
    tangent: np.ndarray  # (M+1, 3) unit direction of travel of the spray centre
    across: np.ndarray  # (M+1, 3) unit wall direction across the ring, downstream (the pattern's long axis)
    arc: np.ndarray  # (M+1,) arc length along the ring from the start [m]

    @property
    def roll(self) -> np.ndarray:
        return self.theta_unwrapped - SEAM_THETA - math.pi

    @property
    def length_m(self) -> float:
        return float(self.arc[-1])


def ring_path(duct: Duct, plane: RingPlane, samples: int, direction: int) -> RingPath:
    """The ring of ``plane`` sampled at ``samples`` equal arc-length steps from the seam, in ``direction``."""
    dense = SEAM_THETA + np.linspace(0.0, TWO_PI, 4 * samples + 1)
    _, X, _, _, _ = _ring_geometry(duct, plane, dense)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(X, axis=0), axis=1))])
    want = np.linspace(0.0, arc[-1], samples + 1)
    th = np.interp(want, arc, dense)
    if direction < 0:
        th = th[::-1]
    s, X, N, T, D = _ring_geometry(duct, plane, th)
    T = T * direction
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(X, axis=0), axis=1))])
    return RingPath(plane, direction, s, th, X, N, T, D, arc)


def geodesic_curvature(path: RingPath, smooth_m: float = 0.0) -> np.ndarray:
    """κg [1/m] of the spray centre's path within the wall at each sample: the component of dT/d(arc) along the
    across direction (> 0: the ring curves downstream, the centre of its curvature lies on the ``across``
    side). The same in either painting direction. The ring is closed (its last sample is its first): the
    differences run round it. ``smooth_m``: averaged over that length of ring (a Hann window)."""
    X = path.wall[:-1]
    arc = path.arc[:-1]
    m = X.shape[0]
    step = np.diff(path.arc)  # step k: from sample k to k + 1 (the last back to the first)
    fwd = (np.roll(X, -1, axis=0) - X) / step[:, None]
    T = 0.5 * (fwd + np.roll(fwd, 1, axis=0))
    T /= np.linalg.norm(T, axis=1, keepdims=True)
    mid = np.concatenate([step[-1:], step[:-1]]) + step  # the two steps round each sample
    dT = (np.roll(T, -1, axis=0) - np.roll(T, 1, axis=0)) / mid[:, None]
    kg = np.sum(dT * path.across[:-1], axis=1)
    if smooth_m > 0.0:
        half = max(1, int(np.rint(0.5 * smooth_m / (arc[-1] / m))))
        w = np.hanning(2 * half + 3)[1:-1]
        kg = np.convolve(np.concatenate([kg[-half:], kg, kg[:half]]), w / w.sum(), mode="valid")
    return np.append(kg, kg[0])


def wall_pitch_ratio(duct: Duct, path: RingPath, pitch_m: float, prev_ring: RingPlane | None,
                     next_ring: RingPlane | None) -> np.ndarray:
    """Local wall pitch / nominal pitch at each sample of ``path``: the mean of the wall distances to the
    neighbouring rings (either may be None at the ends of a pass), measured across the ring.

    At the sample's angle θ the neighbour lies at σ'(θ); the wall length between them along the s-line is
    |X_s| · (σ' − σ) (|X_s| at the middle station), and across the ring it is that times cos ψ, ψ the angle
    between the s-line and the ring's across direction.
    """
    gaps = []
    for ring in (prev_ring, next_ring):
        if ring is None:
            continue
        s_n = ring_stations(duct, ring, path.theta_unwrapped)
        mid = 0.5 * (s_n + path.s)
        xs, _ = duct.wall_tangents(mid, path.theta_unwrapped)
        g = np.linalg.norm(xs, axis=1)
        cos_psi = np.abs(np.sum(xs * path.across, axis=1)) / g
        gaps.append(np.abs(s_n - path.s) * g * cos_psi)
    if not gaps:
        return np.ones(path.s.shape)
    return np.mean(gaps, axis=0) / pitch_m
