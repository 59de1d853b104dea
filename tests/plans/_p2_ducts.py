"""Small ducts with circular sections for the Planner II tests (the Duct API of docs/internals.md).

They stand in for ``plans.duct.Duct`` where a test needs a duct whose geometry is known exactly: a straight
tube, a tube with a narrow waist, and a planar S-bend.
"""

from __future__ import annotations

import numpy as np


class CircleDuct:
    """A duct of circular sections of radius ``radius(s)`` around a planar centreline y = f(x), z = 0."""

    def __init__(self, length_x: float = 3.0, offset: float = 0.0, radius=0.4, stations: int = 3001) -> None:
        x = np.linspace(0.0, length_x, stations)
        u = x / length_x
        y = offset * (u**3 * (10 - 15 * u + 6 * u * u))  # C2 S-bend from y = 0 to y = offset
        pts = np.column_stack([x, y, np.zeros_like(x)])
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        self._s = np.concatenate([[0.0], np.cumsum(seg)])
        self._p = pts
        t = np.gradient(pts, self._s, axis=0)
        self._t = t / np.linalg.norm(t, axis=1, keepdims=True)
        self.length_m = float(self._s[-1])
        self._radius = radius if callable(radius) else (lambda s, r=float(radius): np.full_like(s, r))

    def radius(self, s):
        return self._radius(np.asarray(s, float))

    def frame(self, s: float):
        p = np.array([np.interp(s, self._s, self._p[:, k]) for k in range(3)])
        t = np.array([np.interp(s, self._s, self._t[:, k]) for k in range(3)])
        t /= np.linalg.norm(t)
        b = np.array([0.0, 0.0, 1.0])
        n = np.cross(b, t)
        return p, t, n, b

    def centre(self, s: float) -> np.ndarray:
        return self.frame(s)[0]

    def locate(self, points: np.ndarray) -> np.ndarray:
        points = np.atleast_2d(points)
        out = np.empty(len(points))
        for i, p in enumerate(points):
            g = np.einsum("kj,kj->k", p - self._p, self._t)  # plane condition at every station
            k = int(np.argmin(np.abs(g) + 1e-3 * np.linalg.norm(p - self._p, axis=1)))
            s = self._s[k]
            for _ in range(4):
                c, t, _, _ = self.frame(s)
                s = float(np.clip(s + np.dot(p - c, t), 0.0, self.length_m))
            out[i] = s
        return out

    def section(self, s: float, m: int = 64) -> np.ndarray:
        c, _, n, b = self.frame(s)
        a = np.linspace(0.0, 2 * np.pi, m, endpoint=False)
        r = float(self.radius(s))
        return c + r * (np.cos(a)[:, None] * n + np.sin(a)[:, None] * b)

    def mesh(self, rings: int = 151, m: int = 72):
        ss = np.linspace(0.0, self.length_m, rings)
        v = np.concatenate([self.section(s, m) for s in ss])
        tris = []
        for i in range(rings - 1):
            for j in range(m):
                a, b = i * m + j, i * m + (j + 1) % m
                tris += [(a, b, a + m), (b, b + m, a + m)]
        return v, np.array(tris, dtype=np.int64)

    def inside(self, points: np.ndarray) -> np.ndarray:
        points = np.atleast_2d(points)
        s = self.locate(points)
        out = np.empty(len(points), dtype=bool)
        for i, (p, si) in enumerate(zip(points, s, strict=True)):
            c, t, _, _ = self.frame(si)
            d = p - c
            ok_axial = 0.0 <= np.dot(p - self.centre(0.0), self.frame(0.0)[1]) and \
                np.dot(p - self.centre(self.length_m), self.frame(self.length_m)[1]) <= 0.0
            out[i] = ok_axial and np.linalg.norm(d - np.dot(d, t) * t) < float(self.radius(si))
        return out


def straight_tube(length: float = 3.0, radius: float = 0.4) -> CircleDuct:
    return CircleDuct(length, 0.0, radius)


def s_duct(length: float = 3.0, offset: float = 0.35, radius: float = 0.4) -> CircleDuct:
    return CircleDuct(length, offset, radius)


def waisted_tube(length: float = 3.0, radius: float = 0.4, waist_s: float = 1.5, waist_r: float = 0.12,
                 waist_len: float = 0.3) -> CircleDuct:
    """A straight tube whose radius drops to ``waist_r`` over ``waist_len`` around ``waist_s``."""

    def r(s):
        x = np.clip(1.0 - np.abs(s - waist_s) / waist_len, 0.0, 1.0)
        return radius - (radius - waist_r) * np.minimum(1.0, 2.0 * x)

    return CircleDuct(length, 0.0, r)
