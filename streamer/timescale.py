"""Time scaling along the planned path: plan time s, its rate ṡ, and the joint setpoints q(s).

Inside a duct there is no room to leave the path, so pausing, resuming, slowing and stopping all scale time
instead of braking joints one by one. The streamer keeps the path parameter s (plan time, [s]) and its rate
ṡ (dimensionless: 1 = the planned speed). A 1-DOF Ruckig drives ṡ (jerk-limited) towards a target in
[0, override]; the setpoint is q(s) from the plan's spline.

By the chain rule, with q', q'', q''' the plan's derivatives with respect to plan time::

    q̇ = q' ṡ
    q̈ = q'' ṡ² + q' s̈
    q⃛ = q''' ṡ³ + 3 q'' ṡ s̈ + q' s⃛

With V, A, J the largest |q'|, |q''|, |q'''| of a joint over the stretch of path that can be reached before
the next bound update, and u the largest ṡ of the move (the current or the target rate), the joint stays
within its limits (v_max, a_max, j_max) if::

    u ≤ v_max / V,   u² A + V s̈_max ≤ a_max,   u³ J + 3 u A s̈_max + V s⃛_max ≤ j_max

:class:`PathBounds` solves these for s̈_max and s⃛_max, taking the tightest joint, and for the largest
steady u (the allowed rate), per block of plan time (:data:`BLOCK_S`). Half of the jerk left after u³J goes
to the s̈ term, half to s⃛. At ṡ = 1 steady, s̈ = s⃛ = 0: the setpoints are the plan's own, so a plan within
the cell's limits runs at 100 % unchanged.

The rate target is the override, or less where the allowed rate profile says so: a per-plan profile made at
load with a backward pass, so that the rate is down before a stretch where the plan uses its limits fully
(see :class:`PathBounds`); per cycle it is one lookup. The s̈, s⃛ bounds use the blocks within
:data:`LOOKAHEAD_S` on both sides of s (both sides: retracting runs the path backwards), each at the rate it
can have there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from ruckig import ControlInterface, InputParameter, OutputParameter, Result, Ruckig

from ductpaint.plans.planfile import Plan

BLOCK_S = 0.25  # plan time per block of precomputed peaks [s]
LOOKAHEAD_S = 4.0  # window of path the bounds cover on each side of s [s of plan time]; > any stopping distance
SPEED_MIN, SPEED_MAX = 0.10, 1.20  # operator speed override range (10 %–120 %)
SDD_FLOOR = 0.02  # smallest s̈ bound [1/s]: where a plan uses all its acceleration, pausing is slow, not stuck
SDDD_FLOOR = 0.05  # smallest s⃛ bound [1/s²]
U_GRID = 100  # the bounds' rate grid (1 %)
AHEAD_BLOCKS = 2  # the rate target looks this many blocks past the current one (see PathBounds.allowed)
LIMIT_KINDS = ("velocity", "acceleration", "jerk")
_TINY = 1e-12


@dataclass(frozen=True)
class Bounds:
    """The rate bounds at a point of the path: speed cap u_max, s̈_max [1/s], s⃛_max [1/s²]."""

    speed_cap: float
    sdd_max: float
    sddd_max: float


class PathBounds:
    """Per-block peaks of |q'|, |q''|, |q'''| of the plan's cubic Hermite spline, the rate bounds, and the
    largest rate the joint limits allow at each point of the path.

    The spline on [t_k, t_k+1] is the one :class:`ductpaint.plans.planfile.Trajectory` documents:
    c1 = qd_k, c2 = (3Δq/h − 2qd_k − qd_k+1)/h, c3 = (qd_k + qd_k+1 − 2Δq/h)/h².

    The allowed rate (precomputed at load, one lookup per cycle): at a steady rate u the joint motion is
    q'u, q''u², q'''u³, so block k (with its neighbours: a ramp crosses block edges) allows
    c_k = min over joints of (v_max/V, √(a_max/A), ∛(j_max/J)) — at least 1 for a plan within the limits,
    so 100 % runs the plan unchanged. Where c drops ahead, the rate has to be down before it gets there:
    backwards from the end, u_k = min(c_k, SPEED_MAX, u_k+1 + Δu_k), with Δu_k the drop of ṡ the bounds of
    block k (s̈_max = α, s⃛_max = β, evaluated at the highest rate the block can see) achieve within the
    block's own duration τ = BLOCK_S / u, ramps in and out included: α(τ − α/β) for τ ≥ 2α/β, else βτ²/4.
    Every block pays both ramps, so a brake over several blocks is slower in the profile than in fact.
    """

    def __init__(self, plan: Plan, v_max: np.ndarray, a_max: np.ndarray, j_max: np.ndarray,
                 safety: float = 0.995) -> None:
        t, q, qd = plan.t, plan.q, plan.qd
        h = np.diff(t)[:, None]
        slope = np.diff(q, axis=0) / h
        c1 = qd[:-1]
        c2 = (3.0 * slope - 2.0 * qd[:-1] - qd[1:]) / h
        c3 = (qd[:-1] + qd[1:] - 2.0 * slope) / (h * h)
        with np.errstate(divide="ignore", invalid="ignore"):
            xs = np.where(c3 != 0.0, -c2 / (3.0 * c3), 0.0)
        xs = np.where((xs > 0.0) & (xs < h), xs, 0.0)
        v = np.maximum.reduce([np.abs(c1), np.abs(qd[1:]), np.abs(c1 + xs * (2.0 * c2 + 3.0 * xs * c3))])
        a0 = 2.0 * c2
        a = np.maximum(np.abs(a0), np.abs(a0 + 6.0 * h * c3))
        j = np.abs(6.0 * c3)
        self.duration_s = float(t[-1])
        nblocks = max(1, math.ceil(self.duration_s / BLOCK_S))
        block = np.minimum((t[:-1] / BLOCK_S).astype(int), nblocks - 1)
        self._v = np.zeros((nblocks, q.shape[1]))
        self._a = np.zeros_like(self._v)
        self._j = np.zeros_like(self._v)
        np.maximum.at(self._v, block, v)
        np.maximum.at(self._a, block, a)
        np.maximum.at(self._j, block, j)
        # an interval longer than a block also counts in the blocks it spans
        end_block = np.minimum((t[1:] / BLOCK_S).astype(int), nblocks - 1)
        for k in np.flatnonzero(end_block > block):
            sl = slice(block[k], end_block[k] + 1)
            self._v[sl] = np.maximum(self._v[sl], v[k])
            self._a[sl] = np.maximum(self._a[sl], a[k])
            self._j[sl] = np.maximum(self._j[sl], j[k])
        self.v_max = np.asarray(v_max, dtype=float) * safety
        self.a_max = np.asarray(a_max, dtype=float) * safety
        self.j_max = np.asarray(j_max, dtype=float) * safety
        self._nblocks = nblocks
        self._span = span = math.ceil(LOOKAHEAD_S / BLOCK_S)
        # each block with its neighbours: what a cycle (or a ramp) starting in it can meet
        self._lv, self._la, self._lj = (_window(x, 1).max(axis=-1) for x in (self._v, self._a, self._j))
        ratios = np.stack([self.v_max / np.maximum(self._lv, _TINY),
                           np.sqrt(self.a_max / np.maximum(self._la, _TINY)),
                           np.cbrt(self.j_max / np.maximum(self._lj, _TINY))])  # (kind, block, joint)
        n = q.shape[1]
        flat = ratios.transpose(1, 0, 2).reshape(nblocks, 3 * n)
        which = flat.argmin(axis=1)
        self._cap = flat[np.arange(nblocks), which]  # the steady rate each block allows
        # the windows of LOOKAHEAD_S on both sides of each block, as views: (block, window[, joint])
        self._win_cap = _window(self._cap, span)
        self._win_v = _window(np.maximum(self._lv, _TINY), span).transpose(0, 2, 1)
        self._win_a = _window(self._la, span).transpose(0, 2, 1)
        self._win_j = _window(self._lj, span).transpose(0, 2, 1)
        self._wcap = self._win_cap.min(axis=1)
        self._cache: dict[tuple[int, int], Bounds] = {}
        self._allowed, self._why = self._profile(which % n, which // n)

    def _profile(self, joint: np.ndarray, kind: np.ndarray) -> tuple[list[float], list[tuple[int, int]]]:
        """The allowed rate per block, looked ahead (see the class), and what limits it: (joint, kind)."""
        nb = self._nblocks
        u = np.minimum(self._cap, SPEED_MAX)
        # the bounds each block's brake would get (bounds() at the block's highest rate, on its rate grid)
        al, be = self._rooms(np.arange(nb), np.ceil(u * U_GRID - 1e-9) / U_GRID)
        tau = BLOCK_S / u
        drop = np.where(tau >= 2.0 * al / be, al * (tau - al / be), be * tau * tau / 4.0).tolist()
        why = list(zip(joint.tolist(), kind.tolist(), strict=True))
        ul = u.tolist()
        for k in range(nb - 2, -1, -1):
            if ul[k + 1] + drop[k] < ul[k]:
                ul[k] = ul[k + 1] + drop[k]
                why[k] = why[k + 1]  # braking for what limits further on
        ahead = _window(np.array(ul + [ul[-1]] * AHEAD_BLOCKS), 0, AHEAD_BLOCKS)[:nb]
        first = ahead.argmin(axis=1)
        return ahead.min(axis=1).tolist(), [why[min(k + int(i), nb - 1)] for k, i in enumerate(first)]

    def _rooms(self, ks: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """s̈_max and s⃛_max for blocks ``ks`` and rates ``u`` from the room each block of the window leaves at
        the rate it can have there: u, or its own steady cap where that is lower (the rate is down to it before
        the block, see :meth:`allowed`; a goto runs at most at ``speed_cap``, the lowest cap of the window)."""
        V, A, J = self._win_v[ks], self._win_a[ks], self._win_j[ks]
        uu = np.minimum(u[:, None], self._win_cap[ks])[:, :, None]
        a_room = self.a_max - A * uu * uu
        j_room = self.j_max - J * uu**3
        au = A * uu
        with np.errstate(divide="ignore"):
            sdd_j = np.where(au > _TINY, 0.5 * j_room / np.maximum(3.0 * au, _TINY), np.inf)
        sdd = np.maximum(np.minimum((a_room / V).min(axis=(1, 2)), sdd_j.min(axis=(1, 2))), SDD_FLOOR)
        sddd = np.maximum(((j_room - 3.0 * au * sdd[:, None, None]) / V).min(axis=(1, 2)), SDDD_FLOOR)
        return sdd, sddd

    def allowed(self, s: float) -> tuple[float, tuple[int, int]]:
        """The largest rate the joint limits allow from s on (through the next AHEAD_BLOCKS blocks), and what
        limits it there: (joint index, index into LIMIT_KINDS)."""
        k = min(max(int(s / BLOCK_S), 0), self._nblocks - 1)
        return self._allowed[k], self._why[k]

    def bounds(self, s: float, u: float) -> Bounds:
        """Rate bounds around s for a move whose rate stays within [0, u] (u ≥ 0).

        u is rounded up to a grid of 1/U_GRID (the bounds only get tighter as u grows), so the bounds of
        a block are computed once per grid value and cached.
        """
        k = min(max(int(s / BLOCK_S), 0), self._nblocks - 1)
        ui = math.ceil(max(u, 0.0) * U_GRID - 1e-9)
        b = self._cache.get((k, ui))
        if b is None:
            b = self._cache[(k, ui)] = self._bounds(k, ui / U_GRID)
        return b

    def _bounds(self, k: int, u: float) -> Bounds:
        sdd, sddd = self._rooms(np.array([k]), np.array([u]))
        return Bounds(float(self._wcap[k]), float(sdd[0]), float(sddd[0]))


def _window(x: np.ndarray, before: int, after: int | None = None) -> np.ndarray:
    """Sliding windows over the first axis, ``before`` rows back and ``after`` (default ``before``) ahead,
    the ends padded with the edge rows (a min or max over a window is then over the rows that exist): a view of
    shape (len(x), *x.shape[1:], before + after + 1)."""
    after = before if after is None else after
    pad = [(before, after)] + [(0, 0)] * (x.ndim - 1)
    return np.lib.stride_tricks.sliding_window_view(np.pad(x, pad, mode="edge"), before + after + 1, axis=0)


@dataclass
class Rate:
    """The time-scaling state after a step: s [s], ṡ [–], s̈ [1/s], s⃛ [1/s²]."""

    s: float
    sd: float
    sdd: float
    sddd: float


class TimeScale:
    """s and ṡ driven by a 1-DOF Ruckig; plain data in and out, one :meth:`step` per cycle.

    Two modes: ``rate`` (velocity interface: ṡ → target, s keeps running; for run, pause, resume, speed
    changes and stops) and ``goto`` (position interface: s → a target plan time at rest; for retract).
    """

    def __init__(self, bounds: PathBounds, period_s: float, s0: float = 0.0) -> None:
        self.bounds = bounds
        self.period_s = period_s
        self._otg = Ruckig(1, period_s)
        self._inp = InputParameter(1)
        self._out = OutputParameter(1)
        self._inp.current_position = [s0]
        self._inp.current_velocity = [0.0]
        self._inp.current_acceleration = [0.0]
        self._inp.target_acceleration = [0.0]
        self._inp.target_velocity = [0.0]
        self._inp.target_position = [s0]
        self.state = Rate(s0, 0.0, 0.0, 0.0)
        self.target_rate = 0.0
        self.goal: float | None = None  # goto target, None in rate mode
        self.end_s = bounds.duration_s
        self.clamped = 0  # steps where ṡ would have gone below zero in rate mode (see step)
        self.want = 0.0  # the rate driven to in rate mode: the override, or less where the limits say so
        self.limited: tuple[int, int] | None = None  # (joint, LIMIT_KINDS index) while they do
        self._latched: Bounds | None = None
        self._latched_target = -1.0
        self._latched_s = 0.0

    # --- requests ----------------------------------------------------------------------------------------
    def set_rate(self, rate: float) -> None:
        """Drive ṡ towards ``rate`` (0 = stop along the path)."""
        self.goal = None
        self.target_rate = max(0.0, rate)

    def goto(self, s_target: float) -> None:
        """Move along the path to plan time ``s_target`` and stop there (either direction)."""
        self.goal = min(max(s_target, 0.0), self.end_s)

    @property
    def at_rest(self) -> bool:
        st = self.state
        return abs(st.sd) < 1e-9 and abs(st.sdd) < 1e-9

    # --- the step ------------------------------------------------------------------------------------------
    def step(self, speed: float) -> Rate:
        """Advance one period. ``speed`` is the operator override (the goto's rate limit)."""
        st = self.state
        inp, out = self._inp, self._out
        if self.goal is not None:
            b = self._latched
            if b is None or self._latched_target != -2.0 or abs(st.s - self._latched_s) > 0.5 * LOOKAHEAD_S:
                b = self.bounds.bounds(st.s, max(abs(st.sd), speed))  # latched, as for a transition below
                self._latched, self._latched_target, self._latched_s = b, -2.0, st.s
            inp.control_interface = ControlInterface.Position
            inp.target_position = [self.goal]
            inp.target_velocity = [0.0]
            inp.max_velocity = [max(min(speed, b.speed_cap), 1e-3)]
        else:
            # A transition (start, pause, resume, speed change, stop) keeps the bounds it started with: they
            # cover the path within LOOKAHEAD_S, more than it travels. Bounds that change under Ruckig mid-way
            # (looser as ṡ falls, tighter as new blocks enter the window) make it brake late and end below zero.
            # the override, or less where the joint limits allow less (looked ahead: the 1-DOF Ruckig brakes
            # into a binding stretch, see PathBounds)
            allowed, why = self.bounds.allowed(st.s)
            want = min(self.target_rate, allowed)
            self.limited = why if allowed < self.target_rate else None
            self.want = want
            b = self._latched
            target = want
            if b is None or target != self._latched_target or abs(st.s - self._latched_s) > 0.5 * LOOKAHEAD_S:
                b_new = self.bounds.bounds(st.s, max(st.sd, target))
                if (b is not None and st.sdd < 0.0 and target > st.sd
                        and st.sd - st.sdd * st.sdd / (2.0 * b_new.sddd_max) < 0.0):
                    # late in a stop: turning s̈ around at the new jerk bound would take ṡ below zero (the
                    # path backwards), so the stop finishes with its own bounds; the new rate follows from rest
                    target = 0.0
                else:
                    b = b_new
                    self._latched, self._latched_target, self._latched_s = b, target, st.s
            inp.control_interface = ControlInterface.Velocity
            inp.target_velocity = [target]
            inp.max_velocity = [SPEED_MAX * 2]
        inp.max_acceleration = [b.sdd_max]
        inp.max_jerk = [b.sddd_max]
        inp.current_position = [st.s]
        inp.current_velocity = [st.sd]
        inp.current_acceleration = [st.sdd]
        result = self._otg.update(inp, out)
        if result not in (Result.Working, Result.Finished):
            # Ruckig refused the input (should not happen with positive bounds): hold the rate, report it
            raise ArithmeticError(f"time scaling: Ruckig returned {result} at s = {st.s:.4f} s, ṡ = {st.sd:.4f}")
        s, sd, sdd = out.new_position[0], out.new_velocity[0], out.new_acceleration[0]
        sddd = (sdd - st.sdd) / self.period_s
        if self.goal is not None and result == Result.Finished:
            s, sd, sdd = self.goal, 0.0, 0.0
        if self.goal is None and sd < 0.0:
            # never backwards in rate mode (a bound that tightened mid-stop): hold at rest where ṡ crossed 0
            self.clamped += 1
            s, sd, sdd = max(s, st.s), 0.0, 0.0
        if s >= self.end_s:  # the plan ends at rest: clamp s, the joints are already still
            s, sd, sdd = self.end_s, 0.0, 0.0
        elif s <= 0.0 and sd <= 0.0:
            s, sd, sdd = 0.0, 0.0, 0.0
        if abs(sd) < 1e-12 and abs(sdd) < 1e-9 and self.goal is None and self.target_rate == 0.0:
            sd, sdd = 0.0, 0.0
        self.state = Rate(s, sd, sdd, sddd)
        return self.state

    def reset(self, s: float) -> None:
        """Hold still at plan time s (after a free move or a fault)."""
        self.state = Rate(min(max(s, 0.0), self.end_s), 0.0, 0.0, 0.0)
        self.target_rate = 0.0
        self.goal = None
        self.want = 0.0
        self.limited = None
        self._latched: Bounds | None = None
        self._latched_target = -1.0
        self._latched_s = 0.0


def joint_motion(sample: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], r: Rate
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Joint position, velocity, acceleration and jerk of q(s(t)) (the chain rule above)."""
    q, d1, d2, d3 = sample
    v = d1 * r.sd
    a = d2 * r.sd * r.sd + d1 * r.sdd
    j = d3 * r.sd**3 + 3.0 * d2 * r.sd * r.sdd + d1 * r.sddd
    return q, v, a, j
