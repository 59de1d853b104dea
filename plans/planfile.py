"""The plan file: a YAML manifest plus binary arrays (numpy ``.npz``), versioned and checksummed.

A plan is a folder::

    <plan>/manifest.yaml   human-readable: what made it, joints and limits, segments, gun events, figures
    <plan>/arrays-<sha>.npz  t (N,) [s], q (N, n) [m|rad], qd (N, n) [m/s|rad/s] (named by the manifest)

The manifest holds the arrays' file name and sha256 (written by :mod:`ductpaint.plans.planwrite`). The joint trajectory
is the piecewise cubic Hermite spline through (t, q, qd); a planner that writes the knots of a C2 cubic spline
with its exact derivatives gets that spline back exactly. :class:`Trajectory` samples it at any time.

Loading checks everything a streamer relies on and raises :class:`PlanError` with the file, the joint, the
time and the value: the format version, the checksum, shapes, finiteness, strictly increasing times, and,
against a cell, the joint names and kinds, the limits the plan assumed, and positions, velocities,
accelerations and jerks of the trajectory within the cell's limits.
"""

from __future__ import annotations

import bisect
import hashlib
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ductpaint.cell import CellConfig
from ductpaint.cell.config import UNIT_OF_KIND
from ductpaint.cell.yamlread import MAGNITUDE_MAX, os_reason, short_path
from ductpaint.plans import spline
from ductpaint.plans._reader import Reader, kind_of, many, read_bytes, read_yaml
from ductpaint.plans.errors import PlanError

FORMAT = "ductpaint-plan"
VERSION = 1
MANIFEST = "manifest.yaml"
ARRAYS = "arrays.npz"
SEGMENT_KINDS = ("entry", "ring", "transition", "exit")
PASSES = ("A", "B")
MANIFEST_MAX_BYTES = 64 << 20
ARRAYS_MAX_BYTES = 2 << 30
DURATION_MAX_S = 86_400.0  # a day: no job is longer
LIMIT_TOLERANCE = 0.01  # a trajectory may touch a limit; 1 % over is refused
_REL = 1e-9


@dataclass(frozen=True)
class JointSpec:
    """A joint as the plan knows it: name, kind, and the limits the planner assumed (SI)."""

    name: str
    kind: str
    position_min: float
    position_max: float
    velocity_max: float
    acceleration_max: float
    jerk_max: float

    @property
    def unit(self) -> str:
        return "m" if self.kind == "prismatic" else "rad"

    @classmethod
    def from_cell(cls, cell: CellConfig) -> tuple[JointSpec, ...]:
        return tuple(
            cls(j.name, j.kind, j.position_min, j.position_max, j.velocity_max, j.acceleration_max, j.jerk_max)
            for j in cell.joints
        )


@dataclass(frozen=True)
class Segment:
    kind: str  # entry | ring | transition | exit
    t_start: float
    t_end: float
    pass_: str | None = None  # "A" | "B" for rings
    ring: int | None = None  # global ring index, 0-based, painting order
    nozzle_speed_m_s: float | None = None  # planned speed of the spray-pattern centre on a ring


@dataclass(frozen=True)
class GunEvent:
    t: float
    on: bool
    flux_l_min: float  # flux while on; 0 for an off event
    ring: int | None = None


@dataclass(frozen=True)
class Plan:
    name: str
    joints: tuple[JointSpec, ...]
    t: np.ndarray  # (N,) s, strictly increasing, t[0] == 0
    q: np.ndarray  # (N, n)
    qd: np.ndarray  # (N, n)
    segments: tuple[Segment, ...] = ()
    gun_events: tuple[GunEvent, ...] = ()
    made_by: dict[str, Any] = field(default_factory=dict)
    figures: dict[str, Any] = field(default_factory=dict)
    created: str = ""

    @property
    def duration_s(self) -> float:
        return float(self.t[-1])

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def rings(self) -> tuple[Segment, ...]:
        return tuple(s for s in self.segments if s.kind == "ring")

    def gun_on_s(self) -> float:
        return sum(b.t - a.t for a, b in _gun_intervals(self.gun_events))

    def paint_l(self) -> float:
        return sum((b.t - a.t) * a.flux_l_min / 60.0 for a, b in _gun_intervals(self.gun_events))

    def trajectory(self) -> Trajectory:
        return Trajectory(self.t, self.q, self.qd)


def _gun_intervals(events: Sequence[GunEvent]) -> list[tuple[GunEvent, GunEvent]]:
    return [(a, b) for a, b in zip(events[::2], events[1::2], strict=False) if a.on and not b.on]


# --- the spline ----------------------------------------------------------------------------------------------


class Trajectory:
    """Piecewise cubic Hermite spline through (t, q, qd) (:mod:`ductpaint.plans.spline`), sampled with
    derivatives up to jerk."""

    def __init__(self, t: np.ndarray, q: np.ndarray, qd: np.ndarray) -> None:
        self.t = np.ascontiguousarray(t, dtype=float)
        self._qd = np.asarray(qd, dtype=float)
        self._c0, self._c1, self._c2, self._c3 = spline.coefficients(self.t, q, qd)
        self._end_q = np.array(q[-1], dtype=float)
        self._end_qd = np.array(qd[-1], dtype=float)
        self._hint = 0
        # the streamer samples once per cycle: knot times as Python floats (no numpy scalar per comparison)
        self._tl = self.t.tolist()
        self._t_first, self._t_last = self._tl[0], self._tl[-1]

    @property
    def duration_s(self) -> float:
        return float(self.t[-1])

    @property
    def n_joints(self) -> int:
        return self._c0.shape[1]

    def _segment(self, t: float) -> int:
        """The interval k with t_k <= t < t_k+1 (t within the plan): the last one or the next, else bisection."""
        k = self._hint
        ts = self._tl
        if ts[k] <= t < ts[k + 1]:
            return k
        if k + 2 < len(ts) and ts[k + 1] <= t < ts[k + 2]:
            self._hint = k + 1
            return k + 1
        k = bisect.bisect_right(ts, t) - 1
        k = min(max(k, 0), len(ts) - 2)
        self._hint = k
        return k

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """q, dq/dt, d2q/dt2, d3q/dt3 at time t (clamped to the plan: constant outside it)."""
        t = float(t)
        if t >= self._t_last:
            z = np.zeros_like(self._end_q)
            return self._end_q.copy(), z, z, z
        if t <= self._t_first:
            t = self._t_first
        k = self._segment(t)
        x = t - self._tl[k]
        c0, c1, c2, c3 = self._c0[k], self._c1[k], self._c2[k], self._c3[k]
        q = c0 + x * (c1 + x * (c2 + x * c3))
        v = c1 + x * (2.0 * c2 + 3.0 * x * c3)
        a = 2.0 * c2 + 6.0 * x * c3
        return q, v, a, 6.0 * c3

    def position(self, t: float) -> np.ndarray:
        """q at time t (as ``sample(t)[0]``, without the derivatives: the streamer's once-per-cycle call)."""
        t = float(t)
        if t >= self._t_last:
            return self._end_q.copy()
        if t <= self._t_first:
            t = self._t_first
        k = self._segment(t)
        x = t - self._tl[k]
        return self._c0[k] + x * (self._c1[k] + x * (self._c2[k] + x * self._c3[k]))

    def sample_many(self, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised q, qd, qdd at the times ``ts`` (within the plan)."""
        ts = np.clip(np.asarray(ts, dtype=float), self.t[0], self.t[-1])
        k = np.clip(np.searchsorted(self.t, ts, side="right") - 1, 0, len(self.t) - 2)
        x = (ts - self.t[k])[:, None]
        c0, c1, c2, c3 = self._c0[k], self._c1[k], self._c2[k], self._c3[k]
        q = c0 + x * (c1 + x * (c2 + x * c3))
        v = c1 + x * (2.0 * c2 + 3.0 * x * c3)
        a = 2.0 * c2 + 6.0 * x * c3
        return q, v, a

    def interval_peaks(self) -> spline.IntervalPeaks:
        """Per knot interval and joint: the largest |velocity|, |acceleration| and |jerk|."""
        return spline.interval_peaks(self.t, self._qd, spline.Coefficients(self._c0, self._c1, self._c2, self._c3))

    def position_range(self) -> tuple[np.ndarray, np.ndarray]:
        """Per knot interval and joint, the least and greatest position of the spline."""
        return spline.position_range(self.t, spline.Coefficients(self._c0, self._c1, self._c2, self._c3))

    def peaks(self) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
        """Per joint, the largest |velocity|, |acceleration| and |jerk| of the spline and the time of each."""
        pk = self.interval_peaks()
        t0 = np.broadcast_to(self.t[:-1, None], pk.velocity.shape)
        cols = np.arange(self.n_joints)
        out = []
        for values, times in ((pk.velocity, t0 + pk.x_velocity), (pk.acceleration, t0), (pk.jerk, t0)):
            k = np.argmax(values, axis=0)
            out.append((values[k, cols], times[k, cols]))
        return tuple(out)


# --- loading -------------------------------------------------------------------------------------------------


def load_plan(folder: str | Path, cell: CellConfig | None = None) -> Plan:
    """Read and validate a plan; with ``cell``, also check it against the cell's joints and limits."""
    folder = Path(folder)
    mpath = folder / MANIFEST
    try:
        is_dir = folder.is_dir()
    except OSError as exc:  # a name too long, a loop of links
        raise PlanError(f"{short_path(folder)}: cannot read the plan folder: {os_reason(exc)}") from None
    if not is_dir:
        raise PlanError(f"{short_path(folder)}: not a plan folder (expected {MANIFEST} and {ARRAYS} inside)")
    where = short_path(mpath)
    m = Reader(where, read_yaml(mpath, max_bytes=MANIFEST_MAX_BYTES))
    m.mapping(_TOP_KEYS, _TOP_KEYS)
    fmt = m.data["format"]
    if fmt != FORMAT:
        raise m.fail(f"expected {FORMAT!r}, got {kind_of(fmt)}", "format")
    version = m.int("version")
    if version != VERSION:
        raise m.fail(f"plan format version {version} is not supported (this reads {VERSION})", "version")
    name = m.str("name")
    joints = _joints(m)
    arrays = m.sub("arrays")
    arrays.mapping({"file", "sha256", "samples"}, {"file", "sha256", "samples"})
    file = arrays.str("file")
    if "/" in file or "\\" in file or file.startswith(".") or "\0" in file:
        raise arrays.fail(f"must be a file name inside the plan folder, got {file!r}", "file")
    sha = arrays.str("sha256")
    apath = folder / file
    data = read_bytes(apath, "the arrays", ARRAYS_MAX_BYTES)
    actual = hashlib.sha256(data).hexdigest()
    if actual != sha:
        raise PlanError(f"{short_path(apath)}: checksum mismatch (manifest says {sha[:12]}…, file is {actual[:12]}…): "
                        "the arrays were changed or truncated; plan again or restore the file")
    t, q, qd = _read_arrays(apath, data, len(joints))
    samples = arrays.int("samples", lo=2)
    if samples != t.shape[0]:
        raise arrays.fail(f"manifest says {samples} samples, arrays have {t.shape[0]}", "samples")
    _check_times(apath, t)
    duration = m.num("duration_s", lo=0.0, lo_open=True, hi=DURATION_MAX_S)
    if not math.isclose(duration, float(t[-1]), rel_tol=1e-9, abs_tol=1e-9):
        raise m.fail(f"says {duration} s but the trajectory ends at {t[-1]:.6f} s", "duration_s")
    segments = _segments(m, float(t[-1]))
    gun = _gun_events(m, float(t[-1]))
    made_by, figures = m.plain("made_by"), m.plain("figures")
    created = m.data["created"]
    if not isinstance(created, str):
        raise m.fail(f"expected a date and time (a string), got {kind_of(created)}", "created")
    plan = Plan(name, joints, t, q, qd, segments, gun, made_by, figures, created)
    if cell is not None:
        check_against_cell(plan, cell, where=short_path(folder))
    return plan


_TOP_KEYS = {"format", "version", "name", "created", "made_by", "duration_s", "joints", "arrays", "segments",
             "gun_events", "figures"}
_JOINT_KEYS = {"name", "kind", "unit", "position_min", "position_max", "velocity_max", "acceleration_max",
               "jerk_max"}


def _joints(m: Reader) -> tuple[JointSpec, ...]:
    out = []
    names = set()
    for jm in m.items("joints", min_length=1):
        jm.mapping(_JOINT_KEYS, _JOINT_KEYS)
        name = jm.str("name")
        if name in names:
            raise jm.fail(f"joint {name!r} listed twice", "name")
        names.add(name)
        kind = jm.str("kind", choices=("prismatic", "revolute"))
        unit = UNIT_OF_KIND[kind]
        if jm.data["unit"] != unit:
            raise jm.fail(f"a {kind} joint is in {unit}, got {kind_of(jm.data['unit'])}: plans are in SI "
                          "units (m, rad)", "unit")
        pmin, pmax = jm.num("position_min"), jm.num("position_max")
        if pmax <= pmin:
            raise jm.fail("must be greater than position_min", "position_max")
        limits = (jm.num(k, lo=0.0, lo_open=True) for k in ("velocity_max", "acceleration_max", "jerk_max"))
        out.append(JointSpec(name, kind, pmin, pmax, *limits))
    return tuple(out)


def _read_arrays(apath: Path, data: bytes, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            missing = [k for k in ("t", "q", "qd") if k not in z.files]
            if missing:
                raise PlanError(f"{short_path(apath)}: missing arrays: {', '.join(missing)}")
            t, q, qd = (np.asarray(z[k]) for k in ("t", "q", "qd"))
    except PlanError:
        raise
    except Exception as exc:  # numpy/zipfile raise many kinds for a damaged file
        reason = " ".join(str(exc).split())
        raise PlanError(f"{short_path(apath)}: cannot read the arrays ({type(exc).__name__}: {reason})") from None
    for name, arr in (("t", t), ("q", q), ("qd", qd)):
        if arr.dtype.kind not in "fi":
            raise PlanError(f"{short_path(apath)}: array {name} has dtype {arr.dtype}, expected float64")
    if t.ndim != 1 or t.shape[0] < 2:
        raise PlanError(f"{short_path(apath)}: t must be a 1-D array of at least 2 samples, got shape {t.shape}")
    for name, arr in (("q", q), ("qd", qd)):
        if arr.shape != (t.shape[0], n):
            raise PlanError(f"{short_path(apath)}: {name} has shape {arr.shape}, expected ({t.shape[0]}, {n}) "
                            f"for {t.shape[0]} samples of {n} joints")
    t, q, qd = (np.asarray(a, dtype=float) for a in (t, q, qd))
    for name, arr, bound in (("t", t, DURATION_MAX_S), ("q", q, MAGNITUDE_MAX), ("qd", qd, MAGNITUDE_MAX)):
        bad = ~(np.abs(arr) <= bound)  # NaN too
        if bad.any():
            idx = tuple(int(i) for i in np.argwhere(bad)[0])
            what = "a non-finite value" if not np.isfinite(arr[idx]) else f"{arr[idx]:g}, beyond ±{bound:g},"
            raise PlanError(f"{short_path(apath)}: array {name} has {what} at index {idx}")
    return t, q, qd


def _check_times(apath: Path, t: np.ndarray) -> None:
    if t[0] != 0.0:
        raise PlanError(f"{short_path(apath)}: the trajectory must start at t = 0, starts at {t[0]:g} s")
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0.0)
    if bad.size:
        k = int(bad[0])
        raise PlanError(f"{short_path(apath)}: times not strictly increasing at sample {k + 1} "
                        f"(t = {t[k]:.6f} s then {t[k + 1]:.6f} s)")


def _segments(m: Reader, duration: float) -> tuple[Segment, ...]:
    out: list[Segment] = []
    prev_end = 0.0
    for sm in m.items("segments", min_length=1):
        sm.mapping(_SEGMENT_KEYS, {"kind", "t_start", "t_end"})
        kind = sm.str("kind", choices=SEGMENT_KINDS)
        t0, t1 = sm.num("t_start"), sm.num("t_end")
        if not (0.0 <= t0 < t1 <= duration * (1 + _REL) + 1e-9):
            raise sm.fail(f"segment [{t0:g}, {t1:g}] s is empty or outside the plan [0, {duration:g}] s", "t_end")
        if t0 < prev_end - 1e-9:
            raise sm.fail(f"segment starts at {t0:g} s, before the previous one ends ({prev_end:g} s)", "t_start")
        prev_end = t1
        pass_ = None if sm.data.get("pass") is None else sm.str("pass", choices=PASSES)
        ring = sm.opt_int("ring", lo=0)
        if kind == "ring" and ring is None:
            raise sm.fail("a ring segment needs its ring index", "ring")
        speed = sm.opt_num("nozzle_speed_m_s", lo=0.0, lo_open=True, hi=10.0)
        out.append(Segment(kind, t0, t1, pass_, ring, speed))
    if not any(s.kind == "ring" for s in out):
        raise m.fail("the plan paints no ring (no segment of kind ring)", "segments")
    return tuple(out)


_SEGMENT_KEYS = {"kind", "t_start", "t_end", "pass", "ring", "nozzle_speed_m_s"}


def _gun_events(m: Reader, duration: float) -> tuple[GunEvent, ...]:
    out: list[GunEvent] = []
    for i, em in enumerate(m.items("gun_events")):
        em.mapping({"t", "on", "flux_l_min", "ring"}, {"t", "on", "flux_l_min"})
        t = em.num("t")
        if not 0.0 <= t <= duration:
            raise em.fail(f"gun event at {t:g} s is outside the plan [0, {duration:g}] s", "t")
        on = em.bool("on")
        flux = em.num("flux_l_min", lo=0.0, hi=100.0)
        ring = em.opt_int("ring", lo=0)
        if out and t <= out[-1].t:
            raise em.fail(f"gun events out of order: {t:g} s after {out[-1].t:g} s", "t")
        expected_on = i % 2 == 0
        if on != expected_on:
            raise em.fail(f"expected an {'on' if expected_on else 'off'} event (events alternate on, off)", "on")
        if on and flux <= 0:
            raise em.fail(f"an on event needs a positive flux, got {flux:g}", "flux_l_min")
        out.append(GunEvent(t, on, flux, ring))
    if out and out[-1].on:
        raise m.fail(f"the gun is left on at the end of the plan (last event at {out[-1].t:g} s)", "gun_events")
    return tuple(out)


def check_against_cell(plan: Plan, cell: CellConfig, where: str = "plan") -> None:
    """Refuse a plan made for other joints, for looser limits, or that leaves the cell's limits.

    Raises one :class:`PlanError`: the first problem "(and N more)", all of them in ``problems_of(exc)``.
    """
    problems = plan_problems(plan, cell, where)
    if problems:
        raise many(PlanError, problems)


def spline_limit_problems(traj: Trajectory, cell: CellConfig) -> list[tuple[str, str]]:
    """(joint, text) for each joint whose spline leaves the cell's limits between the knots, at its first such
    interval (within 1e-9 of the joint's range)."""
    lo, hi = traj.position_range()
    out = []
    for i, j in enumerate(cell.joints):
        tol = 1e-9 * (j.position_max - j.position_min)
        bad = np.flatnonzero((lo[:, i] < j.position_min - tol) | (hi[:, i] > j.position_max + tol))
        if bad.size:
            k = int(bad[0])
            x = lo[k, i] if lo[k, i] < j.position_min - tol else hi[k, i]
            out.append((j.name, f"joint {j.name} between t = {traj.t[k]:.3f} and {traj.t[k + 1]:.3f} s: the spline "
                                f"between the knots reaches {x:.6g} {j.unit}, outside its limits "
                                f"[{j.position_min:g}, {j.position_max:g}]"))
    return out


def plan_problems(plan: Plan, cell: CellConfig, where: str = "plan") -> list[str]:
    names = plan.joint_names
    if names != cell.joint_names:
        return [f"{where}: made for joints {', '.join(names)}; the cell {cell.name!r} has "
                f"{', '.join(cell.joint_names)}"]
    problems: list[str] = []
    for pj, cj in zip(plan.joints, cell.joints, strict=True):
        if pj.kind != cj.kind:
            problems.append(f"{where}: joint {pj.name} is {pj.kind} in the plan, {cj.kind} in the cell")
            continue
        for k in ("velocity_max", "acceleration_max", "jerk_max", "position_max", "position_min"):
            pv, cv = getattr(pj, k), getattr(cj, k)
            looser = pv < cv if k == "position_min" else pv > cv
            if looser and not math.isclose(pv, cv, rel_tol=_REL, abs_tol=1e-12):
                problems.append(f"{where}: joint {pj.name}: the plan assumed {k} = {pv:g} {pj.unit}, the cell "
                                f"allows {cv:g}: plan again for this cell")
    if problems:
        return problems
    traj = plan.trajectory()
    knots_out = set()
    for i, j in enumerate(cell.joints):
        span = j.position_max - j.position_min
        bad = np.flatnonzero((plan.q[:, i] < j.position_min - 1e-9 * span)
                             | (plan.q[:, i] > j.position_max + 1e-9 * span))
        if bad.size:
            k = int(bad[0])
            knots_out.add(j.name)
            problems.append(f"{where}: joint {j.name} at t = {plan.t[k]:.3f} s: position {plan.q[k, i]:.6g} "
                            f"{j.unit} outside its limits [{j.position_min:g}, {j.position_max:g}]")
    # the spline between the knots too: it is what the cycle sends
    problems += [f"{where}: {text} (the cell would hold it there as a fault): plan again"
                 for name, text in spline_limit_problems(traj, cell) if name not in knots_out]
    vmax, amax, jmax = traj.peaks()
    for label, (peak, at), key, unit in (
        ("velocity", vmax, "velocity_max", "/s"),
        ("acceleration", amax, "acceleration_max", "/s²"),
        ("jerk", jmax, "jerk_max", "/s³"),
    ):
        for i, j in enumerate(cell.joints):
            lim = getattr(j, key)
            if peak[i] > lim * (1 + LIMIT_TOLERANCE):
                problems.append(f"{where}: joint {j.name} at t = {at[i]:.3f} s: {label} {peak[i]:.4g} "
                                f"{j.unit}{unit} exceeds the cell's limit {lim:g} {j.unit}{unit}")
    for e in plan.gun_events:
        if e.on and not cell.gun.flux_min_l_min <= e.flux_l_min <= cell.gun.flux_max_l_min:
            problems.append(f"{where}: gun event at t = {e.t:.3f} s (ring {e.ring}): flux {e.flux_l_min:g} "
                            f"L/min outside the gun's range [{cell.gun.flux_min_l_min:g}, "
                            f"{cell.gun.flux_max_l_min:g}]")
    return problems
