"""Planner II's solver: the IK along every block by gradient projection with the intertwining objective (paper
eqs. 25–27), clearance per ring block (in worker processes while the IK goes on), Step 6's re-tunes of a
colliding block, and the timing of the pieces. :func:`ductpaint.plans.jointplan.plan_joints` drives it."""

from __future__ import annotations

import concurrent.futures
import itertools
import math
import multiprocessing
import os
import pickle
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ductpaint.cell import CellConfig
from ductpaint.plans.clearance import DEFAULT_MINIMUM_M, Clearance, WallBarrier
from ductpaint.plans.errors import PlanError
from ductpaint.plans.ik import IKSettings, IKSolver
from ductpaint.plans.intertwining import Centreline, Intertwining
from ductpaint.plans.ringpath import Block, Stretch, ring_blocks
from ductpaint.plans.robot import BOOM_BEHIND_INLET_M, JOINTS, ROLLS, Robot, load_robot
from ductpaint.plans.timing import (
    path_spline,
    rest_to_rest_duration,
    runup_distance,
    septic,
)

Progress = Callable[[int, int, str], None]


@dataclass(frozen=True)
class JointPlanSettings:
    ik: IKSettings = field(default_factory=IKSettings)
    min_clearance_m: float = DEFAULT_MINIMUM_M
    runup_deg: float = 10.0  # run-up and run-out along each ring, gun off
    off_dt_s: float = 0.02  # knot spacing of time-scaled (gun-off) moves
    relax_steps: int = 40  # null-space steps at each ring's start, holding the pose (arm centred)
    retries: int = 3  # Step 6: re-tune and solve a colliding ring block again this many times (_RETUNES)
    wall_margin_m: float = 0.015  # … with a barrier on the short links' wall distance within this of the minimum
    # (twice as wide at each attempt)
    wall_gain: float = 5e4  # … κ of that barrier [1/m] (WallBarrier), 4 times stiffer at each attempt
    time_margin: float = 1.03  # gun-off moves this much slower than the limits allow
    behind_m: float = BOOM_BEHIND_INLET_M  # placement: the boom base behind the inlet, on its axis …
    height_m: float = 0.0  # … the boom axis above the inlet axis (the fixture's height adjustment)
    lateral_m: float = 0.0  # … and to its right (looking downstream: the duct's b)
    check_clearance: bool = True
    workers: int = 1  # processes checking clearance while the IK goes on (0: in this process)
    # True (default): a ring that the joint limits cannot follow at its planned speed is painted slower by
    # one factor f over the whole ring, its run-up and its run-out, with its flux divided by f so the film
    # stays the same (thickness ∝ flux / speed); refused if that leaves the gun's flux range. False: such a
    # ring fails the plan (the film holds either way; only the cycle time differs).
    slow_rings: bool = True
    # the pattern roll about the spray axis while painting: the IK's roll task weight on the ring blocks (run-up,
    # ring, run-out) and while the arm settles at each ring's start (gun off, time-scaled: there the roll
    # unwinds what it strayed on the free gun-off move). None: the IK settings' roll_weight everywhere.
    ring_roll_weight: float | None = 0.8
    # … roll errors within this are left alone (smoothly), and μ of the roll row (where the null space turns the
    # roll weakly, let go). Held this tight because the film is: the 3-D spray model finds the reference's film
    # +4.6 / −5.6 % with a 1.5° band and μ 0.3 (roll up to 4.6°), +2.4 / −2.7 % with these (docs/planner2.md)
    ring_roll_deadband_deg: float = 0.25
    ring_roll_damping: float = 0.05
    ring_roll_centring: float | None = 1.0  # … the rolls' pull to mid-range (shares the hose twist, keeps j10 off
    # its barrier while the roll is held; None: the IK settings')
    hold_roll_on_transitions: bool = True  # the ring roll task also on the gun-off moves between rings
    film: bool = True  # figures["film_from_joints"]: the film from the plan's own FK (≈ 1 s; needs a Duct)


LIMIT_INSET = 1e-4  # share of a joint's range the plan keeps inside each of its limits (0.125 mm of the boom's)


def robot_for(duct, cell: CellConfig, hose_limit_deg: float, settings: JointPlanSettings) -> Robot:
    robot = load_robot(duct, behind_m=settings.behind_m, hose_limit_deg=hose_limit_deg,
                       height_m=settings.height_m, lateral_m=settings.lateral_m)
    if cell.joint_names != JOINTS:
        raise PlanError(f"cell {cell.name!r} has joints {', '.join(cell.joint_names)}; the arm "
                        f"({robot.urdf.name}) has {', '.join(JOINTS)}")
    for i, j in enumerate(cell.joints):
        kind = "prismatic" if i < 3 else "revolute"
        if j.kind != kind:
            raise PlanError(f"cell {cell.name!r}: joint {j.name} is {j.kind}, the arm's is {kind}")
        # plan within both the arm's and the cell's range, LIMIT_INSET of it inside: a joint the IK holds on a
        # limit (the boom retracted at the exit) rests there, and the C2 spline through such knots dips past
        # them between (the steep S: 2.2 µm), which the cell's limit guard holds as a fault
        lo, hi = max(robot.lower[i], j.position_min), min(robot.upper[i], j.position_max)
        if lo >= hi:
            raise PlanError(f"cell {cell.name!r}: joint {j.name} range [{j.position_min:g}, {j.position_max:g}]"
                            " does not overlap the arm's")
        robot.lower[i], robot.upper[i] = lo + LIMIT_INSET * (hi - lo), hi - LIMIT_INSET * (hi - lo)
    return robot


# Step 6's alternative postures for a ring block whose clearance is short, tried in this order. Each one
# also pushes the links found short so far away from the wall (WallBarrier in the IK's null space): first
# that alone, then with a stronger pull to the centreline (λ doubled), then with the pattern roll held at a
# quarter of its weight. Not let go: a roll let go strays (family-0-008's ring 33: 48.7° along the ring, the film
# ±23 %), and the pattern must lie across the stroke; a quarter held it within 7.3° there (film +3.3 / −3.7 %).
_RETUNES = (
    lambda st: {},
    lambda st: {"lam": min(1.0, st.lam * 2.0)},
    lambda st: {"lam": min(1.0, st.lam * 2.0), "roll_weight": 0.25 * st.roll_weight},
)

_WORKER: dict = {}


def _die_with_parent() -> None:
    """In a worker: end with the planner. A killed ``ductpaint plan`` (SIGKILL: no shutdown runs) would
    otherwise leave its workers idle for minutes; on Linux the kernel sends SIGKILL on the parent's death."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    parent = multiprocessing.parent_process()
    if parent is not None and os.getppid() != parent.pid:  # the parent died before the prctl
        os._exit(1)


def _worker_init(duct, placement: tuple[float, float, float], hose_half_rad: float) -> None:
    _die_with_parent()
    robot = load_robot(duct, behind_m=placement[0], hose_limit_deg=math.degrees(2.0 * hose_half_rad),
                       height_m=placement[1], lateral_m=placement[2])
    _WORKER["clearance"] = Clearance(robot, duct)


def _worker_check(Q: np.ndarray):
    return _WORKER["clearance"].check(Q)


def _where(b: Block) -> str:
    """A block as a refusal names it."""
    if b.kind != "off":
        return f"ring {b.ring} (pass {b.pass_}, {b.kind})"
    return "the exit" if b.ring is None else f"the {b.label} to ring {b.ring}"


def seed(robot: Robot, roll0: float) -> np.ndarray:
    """Boom retracted, arm straight, the three rolls sharing the gun's starting rotation.

    The task plan's roll turns from the section's b toward n, about −t: the arm's rolls turn about +x (the
    boom, along t), so the hose twist starts at −roll0.
    """
    q = np.zeros(robot.nq)
    q[list(ROLLS)] = -roll0 / 3.0
    return np.clip(q, robot.lower, robot.upper)


class Planner:
    def __init__(self, tp, duct, cell: CellConfig, hose_limit_deg: float, settings: JointPlanSettings,
                 progress: Progress | None) -> None:
        self.tp, self.duct, self.cell, self.s = tp, duct, cell, settings
        self.progress = progress
        self.robot = robot_for(duct, cell, hose_limit_deg, settings)
        self.centreline = Centreline(duct)
        self.G = Intertwining(self.robot, self.centreline, settings.ik.weights)
        self.ik = IKSolver(self.robot, self.G, settings.ik)
        w = settings.ring_roll_weight
        self.ik_ring = self.ik if w is None else self.ik.with_settings(
            roll_weight=w, roll_deadband_rad=math.radians(settings.ring_roll_deadband_deg),
            roll_damping=settings.ring_roll_damping,
            roll_centring=settings.ring_roll_centring if settings.ring_roll_centring is not None
            else settings.ik.roll_centring)
        self.clearance = Clearance(self.robot, duct, self.centreline) if settings.check_clearance else None
        self.vmax = np.array([j.velocity_max for j in cell.joints])
        self.amax = np.array([j.acceleration_max for j in cell.joints])
        self.jmax = np.array([j.jerk_max for j in cell.joints])
        self.timers = {"ik_s": 0.0, "clearance_s": 0.0, "timing_s": 0.0}
        self.retunes: list[str] = []
        self.ik_steps = 0
        self._steps_seen: dict[int, int] = {}
        self.ring_slow: dict[int, float] = {}  # ring → time factor (settings.slow_rings)
        self._off_paths: dict[int, Stretch] = {}  # gun-off block → its path before the settling was added
        self._q_off: dict[int, np.ndarray] = {}  # gun-off block → the configuration it starts from
        # ring → a posture change of the IK for that ring block and the gun-off move before it (``resolve``)
        self.ring_tunes: dict[int, Callable[[IKSolver], IKSolver]] = {}

    # --- IK (Steps 1–6) ---------------------------------------------------------------------------------

    def _track(self, ik: IKSolver, q: np.ndarray, b: Block, hold_first: bool = True) -> np.ndarray:
        t0 = time.perf_counter()
        res = ik.track(q, b.path.P, b.path.A, b.path.X, hold_first=hold_first)
        self.timers["ik_s"] += time.perf_counter() - t0
        self.ik_steps += ik.steps - self._steps_seen.get(id(ik), 0)
        self._steps_seen[id(ik)] = ik.steps
        b.Q = res.q
        b.stats = {"pos_err_m": float(res.pos_err_m.max()), "axis_err_rad": float(res.axis_err_rad.max()),
                   "roll_dev_rad": float(np.abs(res.roll_dev_rad).max()),
                   "iterations": float(res.iterations.mean()), "G_max": float(np.nanmax(res.G))
                   if np.isfinite(res.G).any() else float("nan")}
        return res.q[-1]

    def _clear(self, Q: np.ndarray):
        t0 = time.perf_counter()
        res = self.clearance.check(Q)
        self.timers["clearance_s"] += time.perf_counter() - t0
        return res

    def _group(self, ik: IKSolver, q: np.ndarray, group: list[Block]) -> np.ndarray:
        for g in group:
            q = self._track(ik, q, g)
        return q

    def _pending_bad(self, blocks: list[Block], pi: int, futs, off_checks: dict) -> tuple | None:
        """The first block short of clearance among the ring block at ``pi`` and the gun-off move before it."""
        if futs is None:
            return None
        return self._bad([blocks[pi - 1], *blocks[pi:pi + 3]], [off_checks[pi - 1].result()]
                         + [f.result() for f in futs])

    def _bad(self, group: list[Block], results) -> tuple | None:
        for g, res in zip(group, results, strict=True):
            g.stats["clearance"] = res
            if res.min_m.min() < self.s.min_clearance_m or (res.outside >= 0).any():
                return g, res
        return None

    def _off(self, i: int, b: Block, q: np.ndarray, tune: Callable[[IKSolver], IKSolver] | None = None
             ) -> np.ndarray:
        """Track the gun-off block ``i`` from ``q`` and, before a ring, hold that ring's start while the arm
        settles toward the centre; ``tune`` re-tunes the IK for it (Step 6). Returns the last configuration."""
        b.path = self._off_paths.setdefault(i, b.path)  # solved again: from the block's own path
        oik = self.ik_ring if (b.label == "transition" and self.s.hold_roll_on_transitions) else self.ik
        settle = self.ik_ring
        if tune is not None:
            oik, settle = tune(oik), tune(settle)
        q = self._track(oik, q, b, hold_first=i > 0)
        if b.label != "exit":
            tgt = b.path.target(len(b.path) - 1)
            extra = [q]
            for _ in range(self.s.relax_steps):
                q, _, _, _ = settle.solve(q, tgt)
                extra.append(q)
            b.Q = np.concatenate([b.Q, np.array(extra[1:])])
            n_extra = len(extra) - 1
            b.path = Stretch(*(np.concatenate([v[: len(b.Q) - n_extra], np.repeat(v[-1:], n_extra, 0)])
                             for v in (b.path.P, b.path.A, b.path.X)))
        return q

    def _redo(self, blocks: list[Block], pi: int, q_off: np.ndarray, bad, check, off_checks: dict) -> np.ndarray:
        """Step 6's "return to Step 2": re-tune and re-solve the ring block at ``pi`` together with the gun-off
        move before it (which sets the ring's starting posture; ``q_off``: where that move starts) until
        their clearance holds (``_retune`` raises PlanError once the retries are spent); returns the block's
        last configuration."""
        group, off = blocks[pi:pi + 3], blocks[pi - 1]
        short: set[int] = set()
        attempt = 0
        while bad is not None:
            tune = self._retune(group, bad, attempt, short, self.ring_tunes.get(group[1].ring))
            attempt += 1
            q = self._off(pi - 1, off, q_off, tune)
            off_checks[pi - 1] = check(off.Q)
            q = self._group(tune(self.ik_ring), q, group)
            bad = self._bad([off, *group], [off_checks[pi - 1].result()] + [check(g.Q).result() for g in group])
        return q

    def _retune(self, group: list[Block], bad, attempt: int, short: set[int],
                base: Callable[[IKSolver], IKSolver] | None = None) -> Callable[[IKSolver], IKSolver]:
        """Step 6 → Step 2: the next alternative posture for the ring block (``_RETUNES``), as a change of
        the IK (after ``base``, the ring's own change if it has one): the wall barrier on every link found
        short so far (``short``, updated) and the attempt's settings."""
        g, res = bad
        if attempt >= min(self.s.retries, len(_RETUNES)):
            self._check_block(g, res, _where(g), tried=attempt)
        below = (res.min_m < self.s.min_clearance_m) | (res.outside >= 0)
        short.update(int(c) for c in np.where(res.outside >= 0, res.outside, res.link)[below])
        # wider and stiffer each time: the links are pushed off the wall earlier and harder
        wall = WallBarrier(self.clearance, tuple(short), self.s.min_clearance_m + self.s.wall_margin_m * 2.0**attempt,
                           self.s.wall_gain * 4.0**attempt)
        kw = _RETUNES[attempt]

        def tune(ik: IKSolver) -> IKSolver:
            ik = base(ik) if base is not None else ik
            return ik.with_settings(**kw(ik.s)).with_wall(wall)

        st = tune(self.ik_ring).s
        names = ", ".join(self.robot.capsules[c].name for c in wall.capsules)
        self.retunes.append(f"ring {group[1].ring}: clearance {res.min_m.min() * 1000:.1f} mm at {_where(g)}, "
                            f"solved again with the wall barrier on {names}, lambda {st.lam:g}, roll weight "
                            f"{st.roll_weight:g}")
        return tune

    def resolve(self, rings: dict[int, Callable[[IKSolver], IKSolver]]) -> list[Block]:
        """After :meth:`solve`: solve again from the earliest of ``rings`` on, each of those ring blocks (and
        the gun-off move before it) with its posture change (``ring_tunes``); returns the blocks."""
        self.ring_tunes.update(rings)
        start = min(i for i, b in enumerate(self.blocks) if b.kind == "off" and b.ring in rings)
        return self.solve(start)

    def solve(self, start: int = 0) -> list[Block]:
        """Steps 1–6 along all blocks (from the gun-off move ``start`` on, after a first solve). Clearance
        (Step 6) of a ring block runs in a worker process while the IK goes on with the next one; a block
        that collides is re-tuned and solved again, and what was solved after it is solved again from
        there."""
        n_rings = len(self.tp.rings)
        t0 = time.perf_counter()
        if start == 0:
            blocks = ring_blocks(self.tp, self.s.runup_deg)
            q = seed(self.robot, float(self.tp.roll[0]))
            first = blocks[0].path.target(0)
            q = self.ik.reach(q, first)
            q = self.ik.relax(q, first, iters=self.s.relax_steps)
        else:
            blocks = self.blocks
            q = self._q_off[start]
        check = self._checker()
        try:
            off_checks: dict[int, object] = {}
            pending = None  # (index, q where the gun-off move before it starts, futures) of the last ring block
            q_off = q
            i = start
            while i < len(blocks):
                b = blocks[i]
                if b.kind == "off":
                    q_off = self._q_off[i] = q
                    q = self._off(i, b, q, self.ring_tunes.get(b.ring) if b.label != "exit" else None)
                    if check is not None:
                        off_checks[i] = check(b.Q)
                    i += 1
                    continue
                group = blocks[i:i + 3]
                tune = self.ring_tunes.get(group[1].ring)
                q = self._group(tune(self.ik_ring) if tune else self.ik_ring, q, group)
                futs = [check(g.Q) for g in group] if check is not None else None
                if pending is not None:
                    pi, pq, pf = pending
                    pgroup = blocks[pi:pi + 3]
                    bad = self._pending_bad(blocks, pi, pf, off_checks)
                    if bad is not None:  # redo that ring block (re-tuned), then everything after it
                        q = self._redo(blocks, pi, pq, bad, check, off_checks)
                        pending = None
                        i = pi + 3
                        continue
                    if self.progress:
                        self.progress(pgroup[1].ring + 1, n_rings, f"ring {pgroup[1].ring} (pass {pgroup[1].pass_})")
                pending = (i, q_off, futs)
                i += 3
            if pending is not None:
                pi, pq, pf = pending
                pgroup = blocks[pi:pi + 3]
                bad = self._pending_bad(blocks, pi, pf, off_checks)
                if bad is not None:  # the last ring block: redo it and the exit
                    q = self._redo(blocks, pi, pq, bad, check, off_checks)
                    q = self._off(pi + 3, blocks[pi + 3], q)
                    off_checks[pi + 3] = check(blocks[pi + 3].Q)
                if self.progress:
                    self.progress(pgroup[1].ring + 1, n_rings, f"ring {pgroup[1].ring} (pass {pgroup[1].pass_})")
            for k in sorted(off_checks):
                self._check_block(blocks[k], off_checks[k].result(), _where(blocks[k]))
        finally:
            self._close()
        self.timers["solve_s"] = self.timers.get("solve_s", 0.0) + time.perf_counter() - t0
        return blocks

    # --- clearance in a worker process ------------------------------------------------------------------

    def _checker(self):
        """A function Q → future of its ClearanceResult: in a worker process when the duct can be sent to one
        (``workers`` ≥ 1), else here."""
        self._pool = None
        self._pool_used = False
        if self.clearance is None:
            return None
        if self.s.workers > 0:
            try:
                pickle.dumps(self.duct)
            except (pickle.PicklingError, TypeError, AttributeError):
                pass
            else:
                # fork: the worker starts with the duct and modules already in memory (Linux, the cell PC)
                ctx = multiprocessing.get_context("fork" if sys.platform.startswith("linux") else "spawn")
                self._pool = concurrent.futures.ProcessPoolExecutor(
                    self.s.workers, mp_context=ctx, initializer=_worker_init,
                    initargs=(self.duct, (self.s.behind_m, self.s.height_m, self.s.lateral_m),
                              self.robot.hose_limit_rad))

                self._pool_used = True

                def remote(Q: np.ndarray):
                    return self._pool.submit(_worker_check, Q)

                return remote

        def local(Q: np.ndarray):
            f = concurrent.futures.Future()
            f.set_result(self._clear(Q))
            return f

        return local

    def _close(self) -> None:
        if getattr(self, "_pool", None) is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def _check_block(self, b: Block, res, where: str, tried: int = 0) -> None:
        b.stats["clearance"] = res
        bad = np.flatnonzero((res.min_m < self.s.min_clearance_m) | (res.outside >= 0))
        if bad.size:
            out = bad[res.outside[bad] >= 0]
            k = int(out[0]) if out.size else int(bad[np.argmin(res.min_m[bad])])  # the worst sample
            ci = int(res.outside[k]) if res.outside[k] >= 0 else int(res.link[k])
            link = self.robot.capsules[ci].name
            p = b.path.P[min(k, len(b.path) - 1)]
            what = ("is outside the duct (through the wall)" if res.outside[k] >= 0
                    else "cuts into the wall" if res.min_m[k] <= 0.0
                    else f"is {res.min_m[k] * 1000:.1f} mm from the wall")
            q = b.Q[min(k, len(b.Q) - 1)]
            stroke = float(np.sum(self.robot.upper[:3]))
            boom, boom_m = self._boom_clearance(q)
            if float(np.sum(q[:3])) > stroke - 0.01:  # the boom is out: the arm bends to reach, into the wall
                fix = (f"the boom is at its full stroke ({stroke:.2f} m): the ring is beyond the arm's reach; "
                       "place the duct nearer the boom base (the fixture's behind_range_m) or shorten the duct")
            elif boom_m < self.s.min_clearance_m + 0.01:  # no posture of the arm moves the boom off the wall
                fix = (f"the boom itself runs by the wall at that depth ({boom} {boom_m * 1000:.1f} mm from it): "
                       "place the boom axis farther from that wall (the fixture's height_range_m or "
                       "lateral_range_m: ductpaint plan --place auto)")
            else:
                fix = "the section is too narrow for the arm there (or lower the minimum clearance)"
            also = f" ({bad.size} of {len(res.min_m)} samples short" + (
                f", after {tried} re-tunes with a wall barrier on the short links)" if tried else ")")
            exc = PlanError(f"{where}: at sample {k} of {len(b.path)} (nozzle at {p[0]:.3f}, {p[1]:.3f}, "
                            f"{p[2]:.3f} m) link {link} {what}, below the minimum clearance "
                            f"{self.s.min_clearance_m * 1000:.0f} mm{also}: {fix}")
            exc.beyond_reach = fix.startswith("the boom")  # another posture won't help: another placement may
            exc.clearance = True  # Step 6 has re-solved the block in its alternative postures already
            raise exc

    def _boom_clearance(self, q: np.ndarray) -> tuple[str, float]:
        """The boom stage nearest the wall at ``q`` and its clearance [m] (inf without a clearance check here)."""
        if self.clearance is None:
            return "", math.inf
        per = self.clearance.configuration(q, all_links=True)[3]
        stages = [i for i, c in enumerate(self.robot.capsules) if c.joint <= 3]
        i = min(stages, key=lambda i: per[i])
        return self.robot.capsules[i].name, float(per[i])

    # --- timing and the spline (Step 7) -----------------------------------------------------------------

    def _off_knots(self, b: Block, slow: float) -> tuple[np.ndarray, np.ndarray]:
        """Knot times (from 0) and joint positions of a gun-off move: rest to rest on each of its legs.

        The nozzle path of a gun-off move has corners (the entry runs along the centreline, then out to the
        wall) and ends with the arm settling at a fixed nozzle pose: the joint path is smooth only between
        those, so the move stops at each break and every leg is timed on its own.
        """
        P = b.path.P
        dP = np.diff(P, axis=0)
        ln = np.linalg.norm(dP, axis=1)
        moving = ln > 1e-9
        breaks = {0, len(P) - 1}
        for k in range(1, len(dP)):
            turn = moving[k] and np.dot(dP[k], dP[k - 1]) < math.cos(math.radians(20.0)) * ln[k] * ln[k - 1]
            if moving[k] != moving[k - 1] or turn:
                breaks.add(k)
        idx = sorted(breaks)
        tt_all, qq_all = [np.zeros(1)], [b.Q[:1]]
        t0 = 0.0
        for a, z in itertools.pairwise(idx):
            tt, qq = self._leg_knots(b, b.Q[a:z + 1], slow)
            tt_all.append(t0 + tt[1:])
            qq_all.append(qq[1:])
            t0 += float(tt[-1])
        return np.concatenate(tt_all), np.concatenate(qq_all)

    def _leg_knots(self, b: Block, Q: np.ndarray, slow: float) -> tuple[np.ndarray, np.ndarray]:
        """Knot times (from 0) and joint positions of a rest-to-rest move along the joint path Q."""
        step = (np.abs(np.diff(Q, axis=0)) / self.vmax).max(axis=1)  # [s] at full speed
        keep = np.concatenate([[True], step > 1e-4])  # samples that barely move make the spline ring
        keep[-1] = True
        Q = Q[keep]
        step = (np.abs(np.diff(Q, axis=0)) / self.vmax).max(axis=1)
        d = np.concatenate([[0.0], np.cumsum(step + 1e-9)])
        if d[-1] < 1e-6:  # nothing moves
            return np.array([0.0, self.s.off_dt_s]), Q[[0, -1]]
        u = d / d[-1]
        qu = path_spline(u, Q)
        T, _, _ = rest_to_rest_duration(qu, self.vmax, self.amax, self.jmax)
        T = max(T * self.s.time_margin * slow, 10 * self.s.off_dt_s)  # short legs still get enough knots
        if T > 600.0:
            where = "the exit" if b.ring is None else f"the {b.label} to ring {b.ring}"
            raise PlanError(f"{where}: the gun-off move would take {T:.0f} s within the "
                            "joint limits; its joint path is not smooth (check the duct and the arm)")
        n = max(3, math.ceil(T / self.s.off_dt_s) + 1)
        tt = np.linspace(0.0, T, n)
        return tt, np.clip(qu(septic(tt / T)[0]), self.robot.lower, self.robot.upper)

    def _speed_knots(self, b: Block, start_at_rest: bool) -> tuple[np.ndarray, np.ndarray]:
        """Run-up (rest → V) or run-out (V → rest) along the ring's curve, knots every ``off_dt_s``."""
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(b.spot, axis=0), axis=1))])
        L = arc[-1]
        V = b.speed / self.ring_slow.get(b.ring, 1.0)
        if not V > 1e-3:
            raise PlanError(f"ring {b.ring}: the task plan gives it no sweep speed ({V:g} m/s)")
        T = 2.0 * L / V
        n = max(3, math.ceil(T / self.s.off_dt_s) + 1)
        tt = np.linspace(0.0, T, n)
        share = runup_distance(tt / T) if start_at_rest else 1.0 - runup_distance(1.0 - tt / T)
        qu = path_spline(arc / L, b.Q)
        return tt, np.clip(qu(share), self.robot.lower, self.robot.upper)

    def time(self) -> tuple[np.ndarray, np.ndarray, list[tuple[str, float, float, Block]]]:
        t_parts, q_parts, spans = [], [], []
        t0 = 0.0
        for b in self.blocks:
            if b.kind == "off":
                tt, qq = self._off_knots(b, b.stats.get("slow", 1.0))
            elif b.kind == "runup":
                tt, qq = self._speed_knots(b, True)
            elif b.kind == "runout":
                tt, qq = self._speed_knots(b, False)
            else:
                tt, qq = b.t_rel * self.ring_slow.get(b.ring, 1.0), b.Q
            skip = 1 if t_parts else 0
            t_parts.append(t0 + tt[skip:])
            q_parts.append(qq[skip:])
            spans.append((b.kind, t0, t0 + float(tt[-1]), b))
            t0 += float(tt[-1])
        return np.concatenate(t_parts), np.concatenate(q_parts), spans
