"""The task plan: what the spray gun does, sample by sample (Planner II's input).

:func:`plan_tasks` chains entry, the rings of pass A (upstream to downstream), pass B (back upstream),
the gun-off transitions between them, and the exit. Every sample carries the nozzle position, the spray
axis (unit, from the nozzle to the wall), the pattern's long axis (unit, across the stroke), the spray
centre on the wall and its planned speed, the gun state and flux, and the gun's cumulative rotation about
the duct axis. Segments tile the time line and share their boundary samples (a ring's last sample is the
next transition's first). Times are nominal: rings at their planned sweep speeds, gun-off moves at the
process's transition speed, starting and stopping at rest; Planner II re-times the gun-off moves for the
arm, and must bring the spray centre up to the ring's speed before the gun-on event.

Saved as a folder (:func:`save_tasks`): ``tasks.yaml`` (human-readable manifest: what made it, process,
interlacing, segments, gun events, totals, with the sha256 of the arrays) and ``tasks.npz``.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import hashlib
import io
import math
import re
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ductpaint.cell.yamlread import short_path
from ductpaint.plans import interlacing
from ductpaint.plans._reader import Reader, kind_of, read_bytes, read_yaml
from ductpaint.plans.duct import Duct
from ductpaint.plans.errors import PlanError
from ductpaint.plans.planfile import ARRAYS_MAX_BYTES, MANIFEST_MAX_BYTES
from ductpaint.plans.planwrite import plain, swap_in
from ductpaint.plans.process import Process, parse_process
from ductpaint.plans.rings import RingPath, RingPlane, geodesic_curvature, ring_path, ring_planes, wall_pitch_ratio
from ductpaint.plans.speeds import axis_rate_factor, ring_speeds

FORMAT = "ductpaint-tasks"
VERSION = 1
MANIFEST = "tasks.yaml"
ARRAYS = "tasks.npz"  # the arrays' name before they were named by their content (still read)
# what a rewrite removes once the new manifest is in: older arrays and what a killed writer left
_LEFTOVER = re.compile(r"(tasks(-[0-9a-f]{16})?\.npz|tasks\.yaml)(\.tmp)?")
OFF_MOVE_STEP_M = 0.005  # sample spacing of gun-off moves
SPEED_COMPENSATED = ("normal-speed", "parallel-speed", "offset-speed")  # sweep speed also follows the local wall pitch
# the interlaced film's largest relative ripple (√v / f̄) over a duct's range of local wall pitch above which
# plan_tasks takes a larger overlap (the paper's pair had 2.3 % over the reference's range, and a ±4.6 % film)
RIPPLE_BUDGET = 0.025
# the task plan's own film (1-D model, where it is judged): beyond this largest deviation from its mean the
# chosen pair gives way to more overlap (plan_tasks, _even_film). The joint plan and the 3-D spray add a few
# tenths of a point (docs/planner1.md), against the ±5 % film target of a family duct (the reference: 2.3 %)
FILM_BUDGET = 0.04
FILM_SEARCH_D = (0.45, 0.47, 0.50)
MIN_OFF_MOVE_S = 0.5  # a gun-off move takes at least this long (pass B repainting pass A's last ring)
ARRAY_NAMES = ("t", "nozzle", "axis", "pattern", "spot", "spot_speed", "gun_on", "flux", "ring", "segment",
               "roll", "s")


@dataclass(frozen=True)
class TaskSegment:
    kind: str  # entry | ring | transition | exit
    i_start: int  # first sample (shared with the previous segment)
    i_end: int  # last sample (shared with the next segment)
    t_start: float
    t_end: float
    pass_: str | None = None  # "A" | "B" for rings
    ring: int | None = None  # painting order, 0-based
    direction: int | None = None  # +1 counter-clockwise looking downstream, −1 clockwise
    speed_m_s: float | None = None  # mean planned spray-centre speed on a ring
    plane_point: tuple[float, float, float] | None = None
    plane_normal: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class GunEvent:
    t: float
    on: bool
    flux_l_min: float
    ring: int


@dataclass
class TaskPlan:
    """Per-sample arrays (N samples) plus segments, gun events and figures. SI units.

    t (N,) s · nozzle (N, 3) m · axis (N, 3) unit spray axis, nozzle → wall · pattern (N, 3) unit long axis
    of the spray pattern (across the stroke, along the duct) · spot (N, 3) m spray centre on the wall (on
    gun-off moves: nozzle + standoff · axis) · spot_speed (N,) m/s planned spray-centre speed (0 off
    rings) · gun_on (N,) bool · flux (N,) L/min · ring (N,) painting index or −1 · segment (N,) index into
    ``segments`` (a shared boundary sample belongs to the later segment) · roll (N,) rad cumulative gun
    rotation about the duct axis (0 = pointing up, rings sweep −π → π or back) · s (N,) m station of spot.
    """

    t: np.ndarray
    nozzle: np.ndarray
    axis: np.ndarray
    pattern: np.ndarray
    spot: np.ndarray
    spot_speed: np.ndarray
    gun_on: np.ndarray
    flux: np.ndarray
    ring: np.ndarray
    segment: np.ndarray
    roll: np.ndarray
    s: np.ndarray
    segments: tuple[TaskSegment, ...]
    gun_events: tuple[GunEvent, ...]
    process: Process
    duct_name: str
    c: float  # interlacing distance / W
    d: float  # overlap / W
    pitch_m: float
    offset_m: float
    warnings: tuple[str, ...] = ()
    figures: dict[str, Any] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return float(self.t[-1])

    @property
    def rings(self) -> tuple[TaskSegment, ...]:
        return tuple(s for s in self.segments if s.kind == "ring")

    def gun_on_s(self) -> float:
        return float(sum(s.t_end - s.t_start for s in self.rings))

    def paint_l(self) -> float:
        return float(sum((off.t - on.t) * on.flux_l_min / 60.0
                         for on, off in zip(self.gun_events[::2], self.gun_events[1::2], strict=True)))

    def design_thickness_m(self) -> float:
        """Dry film both passes leave on a plane: 2 Q ζ η0 / (V0 P) [m]."""
        return self.process.design_film_m(self.pitch_m)

    def ring_samples(self, ring: int) -> slice:
        seg = next(s for s in self.rings if s.ring == ring)
        return slice(seg.i_start, seg.i_end + 1)

    def resample(self, step_s: float) -> dict[str, np.ndarray]:
        """The arrays at a uniform time step (linear; unit vectors renormalised; flags held)."""
        tt = np.arange(0.0, self.duration_s + 1e-12, step_s)
        out: dict[str, np.ndarray] = {"t": tt}
        for name in ("nozzle", "axis", "pattern", "spot"):
            a = getattr(self, name)
            v = np.stack([np.interp(tt, self.t, a[:, k]) for k in range(3)], axis=1)
            if name in ("axis", "pattern"):
                v /= np.linalg.norm(v, axis=1, keepdims=True)
            out[name] = v
        for name in ("spot_speed", "flux", "roll", "s"):
            out[name] = np.interp(tt, self.t, getattr(self, name))
        idx = np.clip(np.searchsorted(self.t, tt, side="right") - 1, 0, self.t.size - 1)
        for name in ("gun_on", "ring", "segment"):
            out[name] = getattr(self, name)[idx]
        return out


def interlacing_choice(process: Process) -> tuple[float, float]:
    """(c, d) of the process: as set, or the evenest pair (:func:`.interlacing.choose_even`); c = 0 if
    disabled."""
    if process.overlap_d is None:
        c, d = interlacing.choose_even()
    else:
        c, d = process.interlacing_c, process.overlap_d
    return (c if process.interlacing else 0.0), d


class _Builder:
    def __init__(self) -> None:
        self.cols: dict[str, list[np.ndarray]] = {k: [] for k in ARRAY_NAMES}
        self.n = 0
        self.t_end = 0.0

    def add(self, skip_first: bool, **arrays: np.ndarray) -> None:
        k0 = 1 if skip_first else 0
        m = arrays["t"].shape[0] - k0
        for name in ARRAY_NAMES:
            self.cols[name].append(np.asarray(arrays[name])[k0:])
        self.n += m
        self.t_end = float(arrays["t"][-1])

    def last(self, name: str) -> np.ndarray:
        return self.cols[name][-1][-1]

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.concatenate(v) for k, v in self.cols.items()}


def _off_move(b: _Builder, path_pts: np.ndarray, axis0, axis1, pattern0, pattern1, speed: float,
              standoff: float, roll: float, seg: int, duct: Duct) -> None:
    """Append a gun-off move through ``path_pts`` (K, 3) from the current last sample (shared)."""
    seglen = np.linalg.norm(np.diff(path_pts, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seglen)])
    n = max(2, math.ceil(arc[-1] / OFF_MOVE_STEP_M) + 1)
    want = np.linspace(0.0, arc[-1], n)
    noz = np.stack([np.interp(want, arc, path_pts[:, k]) for k in range(3)], axis=1)
    u = (want / arc[-1])[:, None] if arc[-1] > 0 else np.zeros((n, 1))
    ax = (1 - u) * axis0 + u * axis1
    ax /= np.linalg.norm(ax, axis=1, keepdims=True)
    pa = (1 - u) * pattern0 + u * pattern1
    pa /= np.linalg.norm(pa, axis=1, keepdims=True)
    duration = max(arc[-1] / speed, MIN_OFF_MOVE_S)
    frac = want / arc[-1] if arc[-1] > 1e-9 else np.linspace(0.0, 1.0, n)  # a pause in place
    t = b.t_end + frac * duration
    spot = noz + standoff * ax
    b.add(True, t=t, nozzle=noz, axis=ax, pattern=pa, spot=spot, spot_speed=np.zeros(n),
          gun_on=np.zeros(n, bool), flux=np.zeros(n), ring=np.full(n, -1), segment=np.full(n, seg),
          roll=np.full(n, roll), s=duct.locate(spot))


def spray_pose(path: RingPath, process: Process) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nozzle, spray axis and pattern long axis along a ring: the axis on the inward wall normal at the
    standoff, tilted about the spray centre, across the stroke, towards the centre of the ring's geodesic
    curvature κg by α = atan(h0 κg / 4), at most ``process.tilt_max_rad`` (0: no tilt).

    Why that angle: a stroke that curves within the wall sweeps its inner side more slowly than the spray
    centre, so its profile p(x) across it (x towards the centre of curvature) becomes p(x) / (1 − κg x) ≈
    p(x) (1 + κg x): besides a shift, which moves neighbouring rings alike and leaves the interlaced film,
    a skew −4 κg x³ / W² for the parabola p = 1 − 4x²/W². A cone tilted by α towards +x lays
    p(h0 tan(φ − α)) cos²φ / cos²(φ − α) on the wall (x = h0 tan φ): to first order in α a shift and a skew
    +16 α x³ / (h0 W²), the near side compressed and denser. They cancel at α = h0 κg / 4, independent of
    W; the 3-D model (:mod:`.spray3d`) judges it (docs/planner1.md, curvature compensation).
    """
    spot, normal, across = path.wall, path.normal, path.across
    axis = -normal
    if process.tilt_max_rad > 0.0:
        kg = geodesic_curvature(path, process.pattern_length_m)  # the footprint's length averages it anyway
        alpha = np.clip(np.arctan(process.standoff_m * kg / 4.0), -process.tilt_max_rad, process.tilt_max_rad)
        axis = -np.cos(alpha)[:, None] * normal + np.sin(alpha)[:, None] * across
    pattern = across - np.sum(across * axis, axis=1, keepdims=True) * axis
    pattern /= np.linalg.norm(pattern, axis=1, keepdims=True)
    return spot - process.standoff_m * axis, axis, pattern


def plan_tasks(duct: Duct, process: Process,
               progress: Callable[[int, int, str], None] | None = None,
               speed_factor: list[np.ndarray] | None = None,
               pair: tuple[float, float] | None = None) -> TaskPlan:
    """Rings, speeds, transitions, gun events for ``duct`` with ``process``. ``progress(done, total, what)``
    is called as rings are made. ``speed_factor``: per ring in painting order, a factor on the sweep speed at
    each of its samples (the curvature compensation of :mod:`ductpaint.plans.flux_follow`; clamped to the speed
    limits). ``pair``: the interlacing (c, d) an earlier plan of this duct took (the rings as then); else the
    process's, or chosen (:func:`interlacing_choice`, then more overlap where the duct's rings keep their wall
    pitch loosely, then, where the film the rings leave is still uneven, the pair that evens it:
    :func:`_even_film`). Raises :class:`PlanError` (sections too small, hose limit too tight)."""
    tp = _plan_tasks(duct, process, progress, speed_factor, pair)
    if pair is None and _auto_pair(process) and len(tp.rings) > 2:
        tp = _even_film(duct, process, tp, progress)
    return tp


def _auto_pair(process: Process) -> bool:
    return process.interlacing and process.overlap_d is None and process.interlacing_c is None


def _judged_deviation(duct: Duct, tp: TaskPlan) -> float:
    """The task plan's own film (1-D model): its largest deviation from the mean where a film is judged
    (:func:`.coating.judged_band_m`); inf where nothing is judged."""
    from ductpaint.plans import coating

    c = coating.simulate_tasks(duct, tp)
    mask = coating.judged_mask(c.grid, duct.length_m, tp.process)
    if not mask.any():
        return math.inf
    st = coating.statistics(c.film, c.grid.area, mask, tp.process.tolerance)
    return math.inf if st["dev_pos"] is None else max(st["dev_pos"], st["dev_neg"])


def _even_film(duct: Duct, process: Process, tp: TaskPlan, progress) -> TaskPlan:
    """Where the chosen pair's film deviates more than :data:`FILM_BUDGET` (the rings' wall pitch, or where the
    last rings end against the outlet), plan the rings again with more overlap: B halfway between A's rings
    (c = (1 − d)/2, the offset least sensitive to pitch) at each d of :data:`FILM_SEARCH_D` beyond the chosen
    one, the least d within the budget, else the evenest; the figures ``interlacing_film`` say what was tried."""
    dev = _judged_deviation(duct, tp)
    tried = [{"interlacing_c": round(tp.c, 4), "overlap_d": round(tp.d, 4), "deviation_pct": round(100 * dev, 2)}]
    best, best_dev = tp, dev
    if dev > FILM_BUDGET:
        for d in (x for x in FILM_SEARCH_D if x > tp.d + 0.01):
            c = 0.5 * (1.0 - d)
            other = _plan_tasks(duct, process, progress, None, (c, d))
            dev_o = _judged_deviation(duct, other)
            tried.append({"interlacing_c": round(c, 4), "overlap_d": round(d, 4),
                          "deviation_pct": round(100 * dev_o, 2)})
            if dev_o < best_dev:
                best, best_dev = other, dev_o
            if dev_o <= FILM_BUDGET:
                break
    best.figures["interlacing_film"] = {"budget_pct": round(100 * FILM_BUDGET, 2), "tried": tried,
                                        "taken": {"interlacing_c": round(best.c, 4), "overlap_d": round(best.d, 4)}}
    if best is not tp and "interlacing_robustness" in tp.figures:
        best.figures["interlacing_robustness"] = tp.figures["interlacing_robustness"]
    return best


def _plan_tasks(duct: Duct, process: Process, progress, speed_factor, pair) -> TaskPlan:
    duct.check_standoff(process.standoff_m, str(duct.source or duct.name))
    if process.hose_limit_rad < 2 * math.pi - 1e-9:
        raise PlanError(f"hose limit {math.degrees(process.hose_limit_rad):.0f}° is less than one turn: "
                        "a closed ring cannot be painted")
    c, d = interlacing_choice(process) if pair is None else pair
    W = process.width_m
    pitch, offset = W * (1.0 - d), W * c
    planes_a, planes_b = ring_planes(duct, pitch, offset, process.ring_method)
    if not planes_a:
        raise PlanError(f"{duct.name}: no ring fits in the duct (length {duct.length_m:.3f} m)")
    robust = None
    if pair is None and _auto_pair(process) and len(planes_a) > 1:
        # where this duct's rings keep their wall pitch only loosely (planes tilted against a steep wall) the
        # ripple grows; then the least overlap whose best pair holds the ripple over the duct's pitch range is
        # taken (docs/planner1.md, Interlacing)
        lo, hi = _pitch_ratio_range(duct, planes_a, pitch)
        worst = interlacing.worst_relative_std(c, d, lo, hi)
        robust = {"pitch_ratio": [round(lo, 4), round(hi, 4)], "ripple_pct": round(100 * worst, 2)}
        if worst > RIPPLE_BUDGET:
            c2, d2, w2 = interlacing.choose_robust(lo, hi, d, RIPPLE_BUDGET)
            if w2 < worst:
                robust["taken"] = {"overlap_d": round(d2, 4), "interlacing_c": round(c2, 4),
                                   "ripple_pct": round(100 * w2, 2)}
                c, d = c2, d2
                pitch, offset = W * (1.0 - d), W * c
                planes_a, planes_b = ring_planes(duct, pitch, offset, process.ring_method)
    order: list[tuple[str, int, RingPlane, RingPlane | None, RingPlane | None]] = []
    for name, planes, ks in (("A", planes_a, range(len(planes_a))),
                             ("B", planes_b, range(len(planes_b) - 1, -1, -1))):
        for k in ks:
            order.append((name, k, planes[k], planes[k - 1] if k > 0 else None,
                          planes[k + 1] if k + 1 < len(planes) else None))
    total = len(order)
    M = process.samples_per_ring
    standoff = process.standoff_m
    b = _Builder()
    segments: list[TaskSegment] = []
    events: list[GunEvent] = []
    warnings: list[str] = []
    paths: list[tuple[RingPath, np.ndarray, float]] = []
    for i, (pass_, _k, plane, prv, nxt) in enumerate(order):
        direction = 1 if i % 2 == 0 else -1
        path = ring_path(duct, plane, M, direction)
        ratio = None
        if process.ring_method in SPEED_COMPENSATED:
            ratio = wall_pitch_ratio(duct, path, pitch, prv, nxt)
        sp = ring_speeds(duct, path, process, i, ratio)
        if sp.warning:
            warnings.append(sp.warning)
        v = sp.speed_m_s
        if speed_factor is not None:
            v = np.clip(v * speed_factor[i], process.speed_min_m_s, process.speed_max_m_s)
        k_slow, warn = axis_rate_factor(path, v, process, i)
        if warn:
            warnings.append(warn)
        paths.append((path, v * k_slow, process.flux_l_min * k_slow, spray_pose(path, process)))
        if progress:
            progress(i + 1, total, f"ring {i} (pass {pass_})")
    # entry: along the centreline from outside the inlet to the first ring's station, then out to the nozzle
    first_path = paths[0][0]
    nozzle0, axis0, pat0 = (a[0] for a in paths[0][3])
    s_in = np.linspace(-process.entry_m, first_path.plane.s_centre, 50)
    entry_pts = np.concatenate([duct.centre(s_in), nozzle0[None, :]])
    spot0 = entry_pts[:1] + standoff * axis0
    b.add(False, t=np.zeros(1), nozzle=entry_pts[:1], axis=axis0[None], pattern=pat0[None], spot=spot0,
          spot_speed=np.zeros(1), gun_on=np.zeros(1, bool), flux=np.zeros(1), ring=np.full(1, -1),
          segment=np.zeros(1, int), roll=np.full(1, first_path.roll[0]), s=duct.locate(spot0))
    _off_move(b, entry_pts, axis0, axis0, pat0, pat0, process.transition_speed_m_s, standoff,
              float(first_path.roll[0]), 0, duct)
    segments.append(TaskSegment("entry", 0, b.n - 1, 0.0, b.t_end))
    for i, ((pass_, _k, plane, _, _), (path, v, flux, (noz, axis, pattern))) in enumerate(zip(order, paths,
                                                                                           strict=True)):
        if i > 0:
            i0 = b.n - 1
            prev_axis, prev_pat = b.last("axis"), b.last("pattern")
            _off_move(b, np.stack([b.last("nozzle"), noz[0]]), prev_axis, axis[0], prev_pat,
                      pattern[0], process.transition_speed_m_s, standoff, float(path.roll[0]),
                      len(segments), duct)
            segments.append(TaskSegment("transition", i0, b.n - 1, 0.0, 0.0))
        i0 = b.n - 1
        t_start = b.t_end
        dt = np.diff(path.arc) / (0.5 * (v[1:] + v[:-1]))
        t = t_start + np.concatenate([[0.0], np.cumsum(dt)])
        m = t.size
        seg = len(segments)
        b.add(True, t=t, nozzle=noz, axis=axis, pattern=pattern, spot=path.wall,
              spot_speed=v, gun_on=np.ones(m, bool), flux=np.full(m, flux),
              ring=np.full(m, i), segment=np.full(m, seg), roll=path.roll, s=path.s)
        segments.append(TaskSegment("ring", i0, b.n - 1, t_start, b.t_end, pass_, i, path.direction,
                                    float(path.length_m / (t[-1] - t[0])), tuple(map(float, plane.point)),
                                    tuple(map(float, plane.normal))))
        events.append(GunEvent(t_start, True, flux, i))
        events.append(GunEvent(b.t_end, False, 0.0, i))
    # exit: in to the centre of the last ring's station, then back out along the centreline
    last_path = paths[-1][0]
    s_out = np.linspace(last_path.plane.s_centre, -process.entry_m, 50)
    exit_pts = np.concatenate([b.last("nozzle")[None, :], duct.centre(s_out)])
    i0 = b.n - 1
    _off_move(b, exit_pts, b.last("axis"), b.last("axis"), b.last("pattern"), b.last("pattern"),
              process.transition_speed_m_s, standoff, float(last_path.roll[-1]), len(segments), duct)
    segments.append(TaskSegment("exit", i0, b.n - 1, 0.0, 0.0))
    arr = b.arrays()
    # discrete fields hold from a sample to the next (a shared boundary sample starts the later segment):
    # the gun goes on at a ring's first sample and off at its last
    for k, sgm in enumerate(segments):
        stop = sgm.i_end if k + 1 < len(segments) else sgm.i_end + 1
        sl = slice(sgm.i_start, stop)
        arr["segment"][sl] = k
        is_ring = sgm.kind == "ring"
        arr["gun_on"][sl] = is_ring
        arr["flux"][sl] = paths[sgm.ring][2] if is_ring else 0.0
        arr["ring"][sl] = sgm.ring if is_ring else -1
    for i, sgm in enumerate(s for s in segments if s.kind == "ring"):
        arr["spot_speed"][sgm.i_start] = paths[i][1][0]
    # segment times from their boundary samples
    fixed = []
    for sgm in segments:
        fixed.append(TaskSegment(**{**asdict(sgm), "t_start": float(arr["t"][sgm.i_start]),
                                    "t_end": float(arr["t"][sgm.i_end])}))
    roll = arr["roll"]
    if roll.max() - roll.min() > process.hose_limit_rad + 1e-9:
        raise PlanError(f"the gun would turn {math.degrees(roll.max() - roll.min()):.0f}° about the duct "
                        f"axis, beyond the hose limit {math.degrees(process.hose_limit_rad):.0f}°")
    plan = TaskPlan(**arr, segments=tuple(fixed), gun_events=tuple(events), process=process,
                    duct_name=duct.name, c=c, d=d, pitch_m=pitch, offset_m=offset, warnings=tuple(warnings))
    plan.figures.update(summary(plan))
    if robust is not None:
        plan.figures["interlacing_robustness"] = robust
    return plan


def _pitch_ratio_range(duct: Duct, planes: list[RingPlane], pitch: float, samples: int = 72) -> tuple[float, float]:
    """Least and largest local wall pitch / nominal over the rings ``planes`` (one pass)."""
    lo, hi = math.inf, -math.inf
    for k, plane in enumerate(planes):
        path = ring_path(duct, plane, samples, 1)
        r = wall_pitch_ratio(duct, path, pitch, planes[k - 1] if k > 0 else None,
                             planes[k + 1] if k + 1 < len(planes) else None)
        lo, hi = min(lo, float(r.min())), max(hi, float(r.max()))
    return lo, hi


def check_flux(plan: TaskPlan, cell) -> None:
    """Refuse rings whose flux (slowed rings run at less) the cell's gun cannot give."""
    lo, hi = cell.gun.flux_min_l_min, cell.gun.flux_max_l_min
    bad = [e for e in plan.gun_events if e.on and not lo <= e.flux_l_min <= hi]
    if bad:
        e = bad[0]
        raise PlanError(f"ring {e.ring}: flux {e.flux_l_min:.4g} L/min is outside the gun's range [{lo:g}, "
                        f"{hi:g}] L/min ({len(bad)} ring(s)); raise speed.axis_rate_max_rad_s or the flux")


def summary(plan: TaskPlan) -> dict[str, Any]:
    rings = plan.rings
    return {
        "rings": len(rings),
        "rings_pass_a": sum(1 for r in rings if r.pass_ == "A"),
        "rings_pass_b": sum(1 for r in rings if r.pass_ == "B"),
        "samples": int(plan.t.size),
        "duration_s": round(plan.duration_s, 3),
        "gun_on_s": round(plan.gun_on_s(), 3),
        "paint_l": round(plan.paint_l(), 4),
        "design_film_um": round(plan.design_thickness_m() * 1e6, 2),
        "pitch_m": round(plan.pitch_m, 5),
        "offset_m": round(plan.offset_m, 5),
        "c": round(plan.c, 5),
        "d": round(plan.d, 5),
        "v": round(interlacing.variance(plan.c, plan.d), 7),
        "ring_method": plan.process.ring_method,
        "speed_min_m_s": round(float(plan.spot_speed[plan.gun_on].min()), 5),
        "speed_max_m_s": round(float(plan.spot_speed[plan.gun_on].max()), 5),
        "roll_min_deg": round(math.degrees(float(plan.roll.min())), 2),
        "roll_max_deg": round(math.degrees(float(plan.roll.max())), 2),
        "clamped_rings": len(plan.warnings),
    }


# --- saving and loading -------------------------------------------------------------------------------------


def save_tasks(plan: TaskPlan, folder: str | Path, made_by: dict[str, Any] | None = None) -> Path:
    """Write ``tasks.yaml`` + ``tasks-<sha>.npz`` into ``folder`` (created), checksummed, so that the folder
    holds the old task plan or the new one at every instant: the arrays under their content's name first,
    then the manifest that names them (one rename), then the old arrays are removed."""
    folder = Path(folder)
    made = not folder.is_dir()
    folder.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez(buf, **{k: getattr(plan, k) for k in ARRAY_NAMES})
    data = buf.getvalue()
    sha = hashlib.sha256(data).hexdigest()
    arrays = f"tasks-{sha[:16]}.npz"
    proc = {k: v for k, v in asdict(plan.process).items() if k != "source"}
    manifest = {
        "format": FORMAT,
        "version": VERSION,
        "duct": plan.duct_name,
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "made_by": made_by or {},
        "interlacing": {"c": plan.c, "d": plan.d, "pitch_m": plan.pitch_m, "offset_m": plan.offset_m},
        "process": proc,
        "arrays": {"file": arrays, "sha256": sha, "samples": int(plan.t.size)},
        "segments": [{k: v for k, v in asdict(s).items() if v is not None} for s in plan.segments],
        "gun_events": [asdict(e) for e in plan.gun_events],
        "warnings": list(plan.warnings),
        "figures": plan.figures,
    }
    for s in manifest["segments"]:
        if "pass_" in s:
            s["pass"] = s.pop("pass_")
    text = yaml.safe_dump(plain(manifest), sort_keys=False, width=110).encode()
    swap_in(folder, made, (arrays, data), (MANIFEST, text), _LEFTOVER)
    return folder


def load_tasks(folder: str | Path) -> TaskPlan:
    """Read a task plan saved by :func:`save_tasks`; checks every key, the checksum and the arrays' shapes.

    A damaged folder raises :class:`PlanError` in one line naming the file and the key."""
    folder = Path(folder)
    mpath = folder / MANIFEST
    m = Reader(short_path(mpath), read_yaml(mpath, max_bytes=MANIFEST_MAX_BYTES))
    if not isinstance(m.data, dict) or m.data.get("format") != FORMAT:
        raise PlanError(f"{short_path(mpath)}: not a task plan (format {FORMAT!r} expected)")
    m.mapping(_TOP_KEYS, _TOP_KEYS - {"warnings", "figures", "made_by", "created"})
    if m.int("version") != VERSION:
        raise m.fail(f"version {m.data['version']} is not supported (this reads {VERSION})", "version")
    if "created" in m.data:
        m.str("created")
    ar = m.sub("arrays")
    ar.mapping({"file", "sha256", "samples"}, {"sha256", "samples"})
    file = ar.str("file") if "file" in ar.data else ARRAYS
    if file in ("", ".", "..") or "/" in file or "\0" in file:
        raise ar.fail(f"must be a file name inside the task plan folder, got {file!r}", "file")
    apath = folder / file
    data = read_bytes(apath, "the task arrays", ARRAYS_MAX_BYTES)
    sha = hashlib.sha256(data).hexdigest()
    if sha != ar.str("sha256"):
        raise PlanError(f"{short_path(apath)}: checksum mismatch (manifest {ar.data['sha256'][:12]}…, file "
                        f"{sha[:12]}…): the arrays were changed or truncated; plan again")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            arrays = {k: np.asarray(z[k]) for k in ARRAY_NAMES}
    except Exception as exc:  # numpy and zipfile raise many kinds for a damaged file
        reason = " ".join(str(exc).split())
        raise PlanError(f"{short_path(apath)}: cannot read the arrays ({type(exc).__name__}: {reason})") from None
    n = arrays["t"].shape[0] if arrays["t"].ndim == 1 else -1
    for k, a in arrays.items():
        if a.ndim == 0 or a.shape[0] != n or a.dtype.kind not in "biuf":
            raise PlanError(f"{short_path(apath)}: array {k} has shape {a.shape} and dtype {a.dtype}, expected "
                            f"{n} numeric samples like t")
    if ar.int("samples") != n:
        raise ar.fail(f"manifest says {ar.data['samples']} samples, arrays have {n}", "samples")
    il = m.sub("interlacing")
    il.mapping({"c", "d", "pitch_m", "offset_m"}, {"c", "d", "pitch_m", "offset_m"})
    segs = tuple(_task_segment(sr) for sr in m.items("segments", min_length=1))
    events = []
    for er in m.items("gun_events"):
        er.mapping({"t", "on", "flux_l_min", "ring"}, {"t", "on", "flux_l_min", "ring"})
        events.append(GunEvent(er.num("t", lo=0.0), er.bool("on"), er.num("flux_l_min", lo=0.0, hi=100.0),
                               er.int("ring", lo=-1)))
    warnings = m.data.get("warnings", [])
    if not isinstance(warnings, list) or not all(isinstance(w, str) for w in warnings):
        raise m.fail(f"expected a list of strings, got {kind_of(warnings)}", "warnings")
    figures = m.plain("figures", {})
    m.plain("made_by", {})
    return TaskPlan(**arrays, segments=segs, gun_events=tuple(events), process=_process(m.sub("process")),
                    duct_name=m.str("duct"), c=il.num("c", lo=0.0, hi=1.0), d=il.num("d", lo=0.0, hi=1.0),
                    pitch_m=il.num("pitch_m", lo=0.0, lo_open=True, hi=10.0),
                    offset_m=il.num("offset_m", lo=-10.0, hi=10.0), warnings=tuple(warnings), figures=figures)


_TOP_KEYS = {"format", "version", "duct", "created", "made_by", "interlacing", "process", "arrays", "segments",
             "gun_events", "warnings", "figures"}
_SEGMENT_KEYS = {"kind", "i_start", "i_end", "t_start", "t_end", "pass", "ring", "direction", "speed_m_s",
                 "plane_point", "plane_normal"}


def _task_segment(r: Reader) -> TaskSegment:
    r.mapping(_SEGMENT_KEYS, {"kind", "i_start", "i_end", "t_start", "t_end"})
    point, normal = (None if r.data.get(k) is None else tuple(r.num_list(k, length=3, lo=-1000.0, hi=1000.0))
                     for k in ("plane_point", "plane_normal"))
    return TaskSegment(
        kind=r.str("kind", choices=("entry", "ring", "transition", "exit")),
        i_start=r.int("i_start", lo=0), i_end=r.int("i_end", lo=0),
        t_start=r.num("t_start", lo=0.0), t_end=r.num("t_end", lo=0.0),
        pass_=None if r.data.get("pass") is None else r.str("pass", choices=("A", "B")),
        ring=r.opt_int("ring", lo=0), direction=r.opt_int("direction", lo=-1, hi=1),
        speed_m_s=r.opt_num("speed_m_s", lo=0.0, hi=10.0), plane_point=point, plane_normal=normal)


def _process(r: Reader) -> Process:
    """The process as the task plan recorded it (every field, of its type; the ranges were checked when the
    process file was read)."""
    fields = {f.name: f.default for f in dataclasses.fields(Process) if f.name != "source"}
    r.mapping(set(fields), set(fields) - {"tilt_max_rad"})
    kw: dict[str, Any] = {}
    for k, default in fields.items():
        if k == "tilt_max_rad" and k not in r.data:
            kw[k] = 0.0  # a task plan from before the spray axis tilted (issue 15): it never did
        elif isinstance(default, bool):
            kw[k] = r.bool(k)
        elif isinstance(default, int):
            kw[k] = r.int(k, lo=0)  # the ranges: parse_process below
        elif isinstance(default, str):
            kw[k] = r.str(k)
        elif isinstance(default, tuple):
            kw[k] = tuple(r.num_list(k))
        elif default is None:
            kw[k] = r.opt_num(k)
        else:
            kw[k] = r.num(k)
    p = Process(**kw)
    # the ranges and relations of a process file, checked by its own parser on the same figures
    doc = {
        "spray": {"width_m": p.width_m, "pattern_length_m": p.pattern_length_m, "standoff_m": p.standoff_m,
                  "flux_l_min": p.flux_l_min, "solids_fraction": p.solids_fraction,
                  "tilt_max_deg": math.degrees(p.tilt_max_rad)},
        "speed": {"base_m_s": p.base_speed_m_s, "min_m_s": p.speed_min_m_s, "max_m_s": p.speed_max_m_s,
                  "transition_m_s": p.transition_speed_m_s, "axis_rate_max_rad_s": p.axis_rate_max_rad_s,
                  "flux_following_rounds": p.flux_following_rounds},
        "transfer_efficiency": {"curvature_per_m": list(p.efficiency_curvature_per_m),
                                "efficiency": list(p.efficiency)},
        "interlacing": {"enabled": p.interlacing, "overlap_d": "auto" if p.overlap_d is None else p.overlap_d,
                        "interlacing_c": "auto" if p.interlacing_c is None else p.interlacing_c},
        "rings": {"method": p.ring_method, "hose_limit_deg": round(math.degrees(p.hose_limit_rad), 9),
                  "samples_per_ring": p.samples_per_ring, "entry_m": p.entry_m},
        "coating": {"grid_m": p.coating_grid_m, "edge_band_m": p.edge_band_m, "tolerance": p.tolerance},
    }
    parse_process(doc, f"{r.file}: process")
    return p
