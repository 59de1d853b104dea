"""The nozzle paths Planner II follows: each ring with its run-up and run-out along its own curve (gun off),
and the straight gun-off moves between rings, as :class:`Block` s of :class:`Stretch` targets."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ductpaint.plans.errors import PlanError
from ductpaint.plans.ik import Target

OFF_STEP_M = 0.005  # nozzle path step of gun-off moves built here


@dataclass
class Stretch:
    """Targets of one stretch: nozzle P, axis A, pattern X (N, 3) each."""

    P: np.ndarray
    A: np.ndarray
    X: np.ndarray

    def __len__(self) -> int:
        return len(self.P)

    def target(self, i: int) -> Target:
        return Target(self.P[i], self.A[i], self.X[i])


@dataclass
class Block:
    kind: str  # "off" (time-scaled, rest to rest) | "runup" | "ring" | "runout"
    path: Stretch
    ring: int | None = None
    pass_: str | None = None
    label: str = ""  # entry | transition | exit (for off moves)
    t_rel: np.ndarray | None = None  # ring: task times from the ring's start
    spot: np.ndarray | None = None  # run-up/out and ring: spray centre points (speed law)
    speed: float = 0.0  # run-up: speed reached; run-out: speed left
    Q: np.ndarray | None = None  # IK solution (N, n)
    stats: dict = field(default_factory=dict)


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def line(p0, p1, a0, a1, x0, x1, step: float = OFF_STEP_M) -> Stretch:
    n = max(2, math.ceil(np.linalg.norm(p1 - p0) / step) + 1)
    u = np.linspace(0.0, 1.0, n)[:, None]
    return Stretch(p0 + u * (p1 - p0), unit((1 - u) * a0 + u * a1), unit((1 - u) * x0 + u * x1))


def concat(*paths: Stretch) -> Stretch:
    """Join paths that share their boundary samples."""
    parts = [paths[0]] + [Stretch(p.P[1:], p.A[1:], p.X[1:]) for p in paths[1:]]
    return Stretch(*(np.concatenate([getattr(p, k) for p in parts]) for k in ("P", "A", "X")))


def ring_blocks(tp, runup_deg: float) -> list[Block]:
    """Entry, then per ring run-up, ring, run-out and the move to the next ring, then exit."""
    rings = tp.rings
    if not rings:
        raise PlanError("the task plan has no rings")
    out: list[Block] = []
    prev_end: tuple | None = None
    for seg in rings:
        sl = slice(seg.i_start, seg.i_end + 1)
        P, A, X, S = tp.nozzle[sl], tp.axis[sl], tp.pattern[sl], tp.spot[sl]
        roll = tp.roll[sl]
        m = int(np.searchsorted(np.abs(roll - roll[0]), math.radians(runup_deg))) + 1
        m = min(max(m, 3), len(P) // 4)
        # the ring is closed (last sample = first): its last stretch leads into its start
        up = Block("runup", Stretch(P[-m:].copy(), A[-m:].copy(), X[-m:].copy()), seg.ring, seg.pass_,
                    spot=S[-m:].copy(), speed=float(tp.spot_speed[sl][1]))  # [0] is the shared sample
        down = Block("runout", Stretch(P[: m].copy(), A[: m].copy(), X[: m].copy()), seg.ring, seg.pass_,
                      spot=S[: m].copy(), speed=float(tp.spot_speed[sl][-1]))
        ring = Block("ring", Stretch(P.copy(), A.copy(), X.copy()), seg.ring, seg.pass_,
                      t_rel=tp.t[sl] - tp.t[sl][0], spot=S.copy())
        start = (up.path.P[0], up.path.A[0], up.path.X[0])
        if prev_end is None:
            e = next(s for s in tp.segments if s.kind == "entry")
            es = slice(e.i_start, e.i_end)  # without its last sample (the ring's start)
            entry = Stretch(tp.nozzle[es].copy(), tp.axis[es].copy(), tp.pattern[es].copy())
            leg = line(entry.P[-1], start[0], entry.A[-1], start[1], entry.X[-1], start[2])
            out.append(Block("off", concat(entry, leg), ring=seg.ring, label="entry"))
        else:
            out.append(Block("off", line(prev_end[0], start[0], prev_end[1], start[1], prev_end[2], start[2]),
                              ring=seg.ring, label="transition"))
        out += [up, ring, down]
        prev_end = (down.path.P[-1], down.path.A[-1], down.path.X[-1])
    x = next(s for s in tp.segments if s.kind == "exit")
    xs = slice(x.i_start + 1, x.i_end + 1)
    ex = Stretch(tp.nozzle[xs].copy(), tp.axis[xs].copy(), tp.pattern[xs].copy())
    leg = line(prev_end[0], ex.P[0], prev_end[1], ex.A[0], prev_end[2], ex.X[0])
    out.append(Block("off", concat(leg, ex), label="exit"))
    return out
