"""Clearance between the arm and the duct wall: coal distances from the link capsules to the wall mesh.

The wall mesh (``duct.mesh()``) is split into pieces along the duct (``piece_m`` of arc length each, about
one ring pitch) and each capsule is only measured against the pieces its station range reaches, widened by
``reach_m``. A mesh distance has no sign (a capsule that went through the wall looks clear), so every
capsule's axis points are also checked to be inside the duct (``duct.inside``) wherever they lie within the
duct's length; the open ends are free space.

Per configuration only the capsules that can hold the minimum are measured: a cheap lower bound on each
capsule's clearance (the inscribed radius of the nearest sections minus the axis points' distance from the
centreline minus the capsule radius) orders them, and measuring stops once the next bound exceeds the least
distance found. The result is the exact minimum over all capsules (as exact as the mesh), not an estimate.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import coal
import numpy as np

from ductpaint.plans.intertwining import Centreline
from ductpaint.plans.robot import Robot

DEFAULT_MINIMUM_M = 0.025  # the paper's cell measured 18 mm; we want more


@dataclass
class ClearanceResult:
    """Per configuration: least wall distance [m] over all capsules, and the capsule that has it."""

    min_m: np.ndarray  # (N,)
    link: np.ndarray  # (N,) capsule index
    outside: np.ndarray  # (N,) capsule index of a capsule outside the duct, −1 if none
    queries: int  # coal distance queries made
    elapsed_s: float = 0.0  # time the check took

    def worst(self) -> int:
        return int(np.argmin(self.min_m))


class Clearance:
    """Distances from the arm's capsules to the wall of one duct."""

    def __init__(self, robot: Robot, duct, centreline: Centreline | None = None, ds_m: float = 0.02,
                 around: int = 128, piece_m: float = 0.15, reach_m: float = 0.25) -> None:
        self.robot = robot
        self.duct = duct
        self.centreline = centreline or Centreline(duct)
        self.reach_m = reach_m
        v, tri = duct.mesh(ds_m, around)
        v = np.asarray(v, float)
        tri = np.asarray(tri, np.int64)
        s_tri = self.centreline.locate(v[tri].mean(axis=1))
        L = float(duct.length_m)
        n_pieces = max(1, math.ceil(L / piece_m))
        edges = np.linspace(0.0, L, n_pieces + 1)
        which = np.clip(np.searchsorted(edges, s_tri, side="right") - 1, 0, n_pieces - 1)
        self.pieces: list[tuple[float, float, coal.BVHModelOBBRSS]] = []
        for k in range(n_pieces):
            sel = tri[which == k]
            if not len(sel):
                continue
            used, inv = np.unique(sel, return_inverse=True)
            bvh = coal.BVHModelOBBRSS()
            bvh.beginModel(len(sel), len(used))
            bvh.addVertices(np.ascontiguousarray(v[used]))
            bvh.addTriangles(np.ascontiguousarray(inv.reshape(-1, 3), dtype=np.int64))
            bvh.endModel()
            # the piece's true station span: its triangles reach a little beyond their centroids
            self.pieces.append((float(s_tri[which == k].min()) - ds_m, float(s_tri[which == k].max()) + ds_m,
                                bvh))
        self.triangles = len(tri)
        # inscribed radius of the sections (lower bound of the wall distance from the centre), every 2 cm
        self._rs = np.linspace(0.0, L, max(2, math.ceil(L / 0.02) + 1))
        rmin = []
        for s in self._rs:
            sec = np.asarray(duct.section(float(s), 256), float)
            c = np.asarray(duct.centre(float(s)), float)
            rmin.append(np.linalg.norm(sec - c, axis=1).min())
        rmin = np.asarray(rmin)
        # each station's bound is the least over ±reach, so a capsule's nearest wall need not be in its plane
        w = max(1, round(reach_m / 0.02))
        self._rmin = np.array([rmin[max(0, i - w): i + w + 1].min() for i in range(len(rmin))])
        self._piece_lo = np.array([p[0] for p in self.pieces])
        self._piece_hi = np.array([p[1] for p in self.pieces])
        self._req = coal.DistanceRequest()
        self._res = coal.DistanceResult()
        self._caps = [coal.Capsule(c.radius, 2.0 * c.half_length) for c in robot.capsules]  # (r, length)
        self._radii = np.array([c.radius for c in robot.capsules])
        self.queries = 0

    def _bounds(self, pts: np.ndarray, s: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Lower bounds (N, m) of each capsule's wall distance from its axis points (N·3m, 3) and their stations
        and centres; +inf for capsules wholly outside the duct's length."""
        rho = np.linalg.norm(pts - c, axis=1)
        L = self.centreline.length_m
        r = np.interp(np.clip(s, 0.0, L), self._rs, self._rmin)
        b = (r - rho).reshape(-1, 3)
        sr = s.reshape(-1, 3)
        b = np.where((sr < -self.reach_m) | (sr > L + self.reach_m), np.inf, b)
        return b.min(axis=1).reshape(-1, len(self._caps)) - self._radii

    def _geometry(self, Q: np.ndarray, chunk: int = 8) -> tuple[np.ndarray, ...]:
        """Per configuration (rows of Q): capsule frames (N, m, 4, 4), axis segments (N, m, 2, 3), axis points
        (N, 3m, 3: ends and middle), their stations (N, 3m) and the capsules' lower bounds (N, m).

        The stations and bounds of ``chunk`` configurations are found in one vectorised step (per configuration
        they cost more than the few coal queries the bounds leave; larger chunks fall out of the cache).
        """
        r = self.robot
        n, m = len(Q), len(self._caps)
        F = np.empty((n, m, 4, 4))
        for k in range(n):
            r.update(Q[k])
            F[k] = r.capsule_frames()
        seg = r.capsule_segments(frames=F)
        pts = np.concatenate([seg, seg.mean(axis=2, keepdims=True)], axis=2).reshape(n, 3 * m, 3)
        s = np.empty((n, 3 * m))
        bounds = np.empty((n, m))
        for a in range(0, n, chunk):
            flat = pts[a:a + chunk].reshape(-1, 3)
            sk, ck, _ = self.centreline.project(flat, normals=False)
            s[a:a + chunk] = sk.reshape(-1, 3 * m)
            bounds[a:a + chunk] = self._bounds(flat, sk, ck)
        return F, seg, pts, s, bounds

    def distance(self, index: int, pose: np.ndarray, s_lo: float, s_hi: float) -> float:
        """coal distance [m] of capsule ``index`` at ``pose`` (4 x 4, duct frame) to the wall near it.

        First the pieces its station range [s_lo, s_hi] overlaps; then those within 1.25 times the distance
        found (the nearest wall point is no farther along the duct than that, up to the bend's compression
        of the stations on the inner wall), at most ``reach_m``. A capsule that cuts into the wall mesh
        reads 0 (coal gives penetration as a negative distance).
        """
        return max(self.nearest(index, pose, s_lo, s_hi, points=False)[0], 0.0)

    def nearest(self, index: int, pose: np.ndarray, s_lo: float, s_hi: float,
                points: bool = True) -> tuple[float, np.ndarray | None, np.ndarray | None]:
        """As :meth:`distance`, signed (negative: the capsule cuts into the wall mesh), with coal's nearest
        point on the capsule and unit normal from the capsule toward the wall there (duct frame; None
        without ``points`` or where no wall piece is near)."""
        lo, hi = self._piece_lo, self._piece_hi
        tf = coal.Transform3s(pose[:3, :3], pose[:3, 3])
        done = np.zeros(len(self.pieces), dtype=bool)
        best, point, normal = math.inf, None, None
        reach = 0.0
        for _ in range(2):
            sel = np.flatnonzero((hi >= s_lo - reach) & (lo <= s_hi + reach) & ~done)
            for k in sel:
                self._res.clear()
                d = coal.distance(self._caps[index], tf, self.pieces[k][2], coal.Transform3s(), self._req,
                                  self._res)
                self.queries += 1
                if d < best:
                    best = d
                    if points:
                        point, normal = self._res.getNearestPoint1().copy(), self._res.normal.copy()
            done[sel] = True
            reach = min(self.reach_m, 1.25 * max(best, 0.0) + 0.02) if math.isfinite(best) else self.reach_m
        return best, point, normal

    def _measure(self, seg: np.ndarray, poses: np.ndarray, s: np.ndarray, bounds: np.ndarray, all_links: bool,
                 memory: dict | None = None) -> tuple[float, int, np.ndarray]:
        """Least distance and its capsule, and per-capsule distances, of one configuration (from
        :meth:`_geometry`).

        ``memory`` carries each capsule's last measured distance and axis from one configuration to the
        next: a rigid segment's points move no more than its end points do, so the last distance minus that
        motion is a second lower bound, and a capsule far from the wall is not measured again for a while.
        """
        if memory is not None and "d" in memory:
            moved = np.linalg.norm(seg - memory["seg"], axis=2).max(axis=1)
            bounds = np.maximum(bounds, memory["d"] - moved)
        sr = s.reshape(-1, 3)
        dist = np.full(len(self._caps), math.inf)
        best, who = math.inf, -1
        for i in np.argsort(bounds):
            if not all_links and bounds[i] >= best:
                break
            d = self.distance(int(i), poses[i], float(sr[i].min()) - self._radii[i],
                              float(sr[i].max()) + self._radii[i])
            dist[i] = d
            if d < best:
                best, who = d, int(i)
        if memory is not None:
            if "d" not in memory:
                memory["d"], memory["seg"] = np.full(len(dist), -math.inf), seg.copy()
            fresh = np.isfinite(dist)
            memory["d"][fresh] = dist[fresh]
            memory["seg"][fresh] = seg[fresh]
        return best, who, dist

    def _outside(self, pts: np.ndarray) -> np.ndarray:
        """Capsule index of the first axis point outside the duct per configuration (−1: all inside).

        ``pts`` is (N, 3·m, 3); points before the inlet or past the outlet are in free space.
        """
        N = pts.shape[0]
        flat = pts.reshape(-1, 3)
        s = self.centreline.locate(flat)
        within = (s >= 0.0) & (s <= self.centreline.length_m)
        ok = np.ones(len(flat), dtype=bool)
        if within.any():
            ok[within] = np.asarray(self.duct.inside(flat[within]), bool)
        bad = ~ok.reshape(N, -1)
        first = np.argmax(bad, axis=1) // 3
        return np.where(bad.any(axis=1), first, -1)

    def configuration(self, q: np.ndarray, all_links: bool = False) -> tuple[float, int, int, np.ndarray]:
        """Least clearance [m], its capsule, an outside capsule (−1 if none), per-capsule distances.

        Per-capsule distances are exact for the measured capsules and ``inf`` for those skipped by the bound
        (all are measured with ``all_links``). A capsule outside the duct counts as clearance 0.
        """
        F, seg, pts, s, bounds = self._geometry(np.asarray(q, float)[None])
        best, who, dist = self._measure(seg[0], F[0], s[0], bounds[0], all_links)
        outside = int(self._outside(pts)[0])
        if outside >= 0:
            best, who = 0.0, outside
        return best, who, outside, dist

    def check(self, Q: np.ndarray) -> ClearanceResult:
        """Clearance of every configuration (rows of ``Q``); the inside check runs once over all of them."""
        n = len(Q)
        t0 = time.perf_counter()
        mins = np.empty(n)
        link = np.empty(n, dtype=np.int64)
        q0 = self.queries
        F, seg, allpts, s, bounds = self._geometry(Q)
        memory: dict = {}
        for k in range(n):
            mins[k], link[k], _ = self._measure(seg[k], F[k], s[k], bounds[k], False, memory)
        out = self._outside(allpts)
        hit = out >= 0
        mins[hit] = 0.0
        link[hit] = out[hit]
        return ClearanceResult(mins, link, out, self.queries - q0, time.perf_counter() - t0)


class WallBarrier:
    """A barrier on the wall distance of some capsules, for the IK's null space (Step 6's re-tune of a ring
    block whose clearance is short: it works on the link that was found short).

    B(q) = κ/3 Σ_c max(0, s − d_c(q))³ over the watched capsules c, with d_c the coal distance of c to the
    wall (:meth:`Clearance.nearest`) and s = ``safe_m``. ∇d_c = −n_cᵀ J_c: n_c is coal's unit normal from the
    capsule's nearest point toward the wall, J_c the point Jacobian of that point (pinocchio,
    :meth:`Robot.point_jacobians`). ∇B = −κ Σ (s − d_c)² ∇d_c [m²/rad], and its Gauss-Newton Hessian
    2κ Σ (s − d_c) ∇d_c ∇d_cᵀ grows from zero as a capsule comes within s: no kink where it switches on.
    Zero, and no coal query beyond a cheap bound, where every watched capsule is farther than s. A capsule
    in the wall (d ≤ 0: the normal of the triangle it crossed can point either way) is pushed back toward
    the centreline from its axis point farthest from it.
    """

    def __init__(self, clearance: Clearance, capsules: tuple[int, ...], safe_m: float, gain: float) -> None:
        self.clearance = clearance
        self.capsules = tuple(sorted(set(capsules)))
        self.safe_m = safe_m
        self.gain = gain  # κ [1/m]

    def gradient(self, robot: Robot) -> tuple[np.ndarray, np.ndarray]:
        """∇B (n,) and its Gauss-Newton Hessian (n, n), after ``robot.update(q, jacobians=True)``."""
        cl = self.clearance
        n = robot.nq
        g, H = np.zeros(n), np.zeros((n, n))
        idx = list(self.capsules)
        F = robot.capsule_frames()
        seg = robot.capsule_segments(frames=F)[idx]
        pts = np.concatenate([seg, seg.mean(axis=1, keepdims=True)], axis=1).reshape(-1, 3)
        s, c, _ = cl.centreline.project(pts, normals=False)
        # the cheap lower bound of Clearance's: inscribed radius nearby − distance from the centreline − radius
        L = cl.centreline.length_m
        rin = np.interp(np.clip(s, 0.0, L), cl._rs, cl._rmin)
        bound = (rin - np.linalg.norm(pts - c, axis=1)).reshape(-1, 3).min(axis=1) - cl._radii[idx]
        sr = s.reshape(-1, 3)
        for k, ci in enumerate(idx):
            if bound[k] >= self.safe_m:
                continue
            r = cl._radii[ci]
            d, p, nrm = cl.nearest(ci, F[ci], float(sr[k].min()) - r, float(sr[k].max()) + r)
            if p is None or d >= self.safe_m:
                continue
            if d <= 0.0:  # in the wall: coal's normal is a triangle's, either side; the wall is outward there
                j = 3 * k + int(np.argmax(np.linalg.norm(pts[3 * k:3 * k + 3] - c[3 * k:3 * k + 3], axis=1)))
                p, out = pts[j], pts[j] - c[j]
                nrm = out / max(float(np.linalg.norm(out)), 1e-9)
            J = robot.point_jacobians(p[None], np.array([robot.capsules[ci].joint]))[0]
            grad_d = -(nrm @ J)
            short = self.safe_m - d
            g -= self.gain * short * short * grad_d
            H += 2.0 * self.gain * short * np.outer(grad_d, grad_d)
        return g, H
