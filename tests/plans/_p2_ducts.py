"""Small ducts with circular sections for the Planner II tests (the Duct API of docs/internals.md).

They stand in for ``ductpaint.plans.duct.Duct`` where a test needs a duct whose geometry is known exactly: a straight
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

    def mesh(self, ds_m: float = 0.02, m: int = 128):
        rings = max(2, int(np.ceil(self.length_m / ds_m)) + 1)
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
            ok_axial = np.dot(p - self.centre(0.0), self.frame(0.0)[1]) >= 0.0 and \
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


def task_plan(duct: CircleDuct, stations=(0.6, 0.8), samples: int = 120, standoff: float = 0.16,
              speed: float = 0.125, entry_m: float = 0.5, step: float = 0.01):
    """A task plan (``ductpaint.plans.tasks.TaskPlan``) of rings at ``stations`` in a circular duct, built by hand.

    Rings start at the bottom (−n, roll −π) and alternate direction; entry and exit run along the
    centreline from ``entry_m`` before the inlet, as Planner I's plans do.
    """
    import math

    from ductpaint.plans.process import Process
    from ductpaint.plans.tasks import GunEvent, TaskPlan, TaskSegment

    cols = {k: [] for k in ("t", "nozzle", "axis", "pattern", "spot", "spot_speed", "gun_on", "flux", "ring",
                            "segment", "roll", "s")}
    segs, events = [], []
    state = {"t": 0.0, "n": 0}

    def add(nozzle, axis, pattern, speeds, ring, seg_i, roll, skip):
        k0 = 1 if skip else 0
        n = len(nozzle)
        if ring >= 0:
            d = np.linalg.norm(np.diff(nozzle + standoff * axis, axis=0), axis=1)
            dt = d / speed
        else:
            dt = np.linalg.norm(np.diff(nozzle, axis=0), axis=1) / 0.1
        t = state["t"] + np.concatenate([[0.0], np.cumsum(dt)])
        for name, v in (("t", t), ("nozzle", nozzle), ("axis", axis), ("pattern", pattern),
                        ("spot", nozzle + standoff * axis), ("spot_speed", np.full(n, speeds)),
                        ("gun_on", np.full(n, ring >= 0)), ("flux", np.full(n, 0.17 if ring >= 0 else 0.0)),
                        ("ring", np.full(n, ring)), ("segment", np.full(n, seg_i)), ("roll", roll),
                        ("s", np.zeros(n))):
            cols[name].append(np.asarray(v)[k0:])
        i0 = state["n"] - (1 if skip else 0)
        state["n"] += n - k0
        t0 = state["t"]
        state["t"] = float(t[-1])
        return i0, state["n"] - 1, t0, state["t"]

    def line(p0, p1):
        n = max(2, int(np.ceil(np.linalg.norm(p1 - p0) / step)) + 1)
        u = np.linspace(0, 1, n)[:, None]
        return p0 + u * (p1 - p0)

    rings = []
    for r, s in enumerate(stations):
        c, t, nn, b = duct.frame(s)
        direction = 1 if r % 2 == 0 else -1
        roll = -math.pi + direction * np.linspace(0.0, 2 * math.pi, samples + 1) if direction > 0 else \
            math.pi - np.linspace(0.0, 2 * math.pi, samples + 1)
        # roll 0 = spray up (n); roll turns from b toward n (about −t), as Planner I's rings do
        radial = np.cos(roll)[:, None] * nn - np.sin(roll)[:, None] * b
        radius = float(duct.radius(s))
        noz = c + (radius - standoff) * radial
        rings.append((noz, radial, np.repeat(t[None], samples + 1, 0), roll))
    # entry
    noz0, ax0, pat0, roll0 = rings[0]
    c0 = duct.centre(stations[0])
    p_in = duct.centre(0.0) - entry_m * duct.frame(0.0)[1]
    path = np.concatenate([line(p_in, c0), line(c0, noz0[0])[1:]])
    n = len(path)
    i0, i1, t0, t1 = add(path, np.repeat(ax0[:1], n, 0), np.repeat(pat0[:1], n, 0), 0.0, -1, 0,
                         np.full(n, roll0[0]), False)
    segs.append(TaskSegment("entry", i0, i1, t0, t1))
    for r, (noz, ax, pat, roll) in enumerate(rings):
        if r > 0:
            prev = cols["nozzle"][-1][-1]
            path = line(prev, noz[0])
            n = len(path)
            u = np.linspace(0, 1, n)[:, None]
            a = (1 - u) * cols["axis"][-1][-1] + u * ax[0]
            a /= np.linalg.norm(a, axis=1, keepdims=True)
            i0, i1, t0, t1 = add(path, a, np.repeat(pat[:1], n, 0), 0.0, -1, len(segs), np.full(n, roll[0]),
                                 True)
            segs.append(TaskSegment("transition", i0, i1, t0, t1))
        i0, i1, t0, t1 = add(noz, ax, pat, speed, r, len(segs), roll, True)
        segs.append(TaskSegment("ring", i0, i1, t0, t1, "A", r, 1 if r % 2 == 0 else -1, speed))
        events += [GunEvent(t0, True, 0.17, r), GunEvent(t1, False, 0.0, r)]
    last = cols["nozzle"][-1][-1]
    cl = duct.centre(stations[-1])
    path = np.concatenate([line(last, cl), line(cl, p_in)[1:]])
    n = len(path)
    i0, i1, t0, t1 = add(path, np.repeat(cols["axis"][-1][-1:], n, 0), np.repeat(cols["pattern"][-1][-1:], n, 0),
                         0.0, -1, len(segs), np.full(n, rings[-1][3][-1]), True)
    segs.append(TaskSegment("exit", i0, i1, t0, t1))
    arr = {k: np.concatenate(v) for k, v in cols.items()}
    arr["gun_on"] = arr["gun_on"].astype(bool)
    return TaskPlan(**arr, segments=tuple(segs), gun_events=tuple(events), process=Process(),
                    duct_name="test-tube", c=0.0, d=0.3, pitch_m=0.16, offset_m=0.0)
