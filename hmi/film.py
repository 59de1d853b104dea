"""What the operator's screen draws of a job: the planned rings on the unrolled duct wall (station × angle),
each painted, in progress or to do, and the film predicted from the executed motion so far.

The film is Planner I's 1-D stroke model (:mod:`ductpaint.plans.coating`: every gun-on interval a stroke,
parabolic across it, the wall's transfer efficiency and the actual spray-centre speed) on the actual joint
positions of the ``…/state`` stream (25 Hz) through the arm's FK (the plan's ``made_by`` rebuilds duct,
process and arm, :func:`ductpaint.plans.provenance.rebuild`). Strokes add, so the film is updated ring by ring:
when the job leaves a ring, that ring's samples are deposited onto the film so far. The 3-D model of
``ductpaint report`` takes every cycle's positions from the run record's joint log, which a screen on another
machine does not have, and about 30 s of CPU per whole reference job (``python bench/bench_film.py``); the 1-D
model on a ring's 25 Hz samples is cheap enough to run as each ring ends.

No Zenoh, no web here: :class:`FilmView` takes the state dictionaries and gives plain data for the page.
"""

from __future__ import annotations

import base64
import bisect
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ductpaint.plans.errors import PlanError
from ductpaint.plans.planfile import Plan, load_plan

GRID_M = 0.005  # the screen's wall grid: a fifth of a pattern's 23 cm width is plenty for the eye
IMAGE_MAX = (96, 160)  # rows (angle) × columns (station) of the film image sent to the page
RING_POINTS = 90  # points of a ring's trace on the unrolled wall
FILM_SPAN = 2.0  # the image's bytes 1..255 map film 0 … FILM_SPAN (1 = the design film); 0 = no paint
SETTLE_S = 0.3  # a ring is deposited no sooner than this after the job left it (the valve's off delay) …
EVENT_WAIT_S = 5.0  # … and once the gun-off event is in, which events that come late are waited for this long
MIN_STEP_M = 1e-4  # samples whose spray centre moved less than this are dropped (a pause with the gun on)


@dataclass
class _Sample:
    t: float
    q: np.ndarray
    on: bool
    flux: float
    pass_: str | None
    plan_t: float | None = None  # the state's plan time (the path parameter), when it has one


@dataclass
class FilmView:
    """The rings and film of one plan, fed by the states of a job of it."""

    plan: Plan
    source: str
    duct: Any = None
    process: Any = None
    robot: Any = None
    design_m: float = 0.0
    note: str | None = None
    layout: dict[str, Any] = field(default_factory=dict)
    version: int = 0  # counts film updates
    _grid: Any = None
    _thickness: np.ndarray | None = None
    _pending: list[_Sample] = field(default_factory=list)
    _ring: int | None = None
    _rings_painted: set[int] = field(default_factory=set)
    valve_delays_s: tuple[float, float] = (0.0, 0.0)  # the cell's valve on and off delays
    _valve: list[tuple[float, bool, float]] = field(default_factory=list)  # (valve time, on, flux), sorted
    _due: float | None = None
    _before: _Sample | None = None  # the latest sample  # service time at which a ring that was left is deposited
    _painted_s: dict[str | None, list[float]] = field(default_factory=dict)  # per pass: spray-centre stations, gun on
    _traj: Any = None  # the plan's joint spline, made once

    @classmethod
    def open(cls, folder: str | Path, valve_delays_s: tuple[float, float] = (0.0, 0.0)) -> FilmView:
        """The view of the plan in ``folder``; a plan without the record of its duct (a synthetic one) gets the
        rings by plan time only, and :attr:`note` says why. Raises PlanError/OSError for a folder that is no
        plan."""
        plan = load_plan(Path(folder))
        v = cls(plan, str(folder), valve_delays_s=valve_delays_s)
        try:
            from ductpaint.plans.provenance import rebuild

            v.duct, v.process, v.robot, v.design_m, _ = rebuild(plan.made_by or {})
        except PlanError as exc:
            v.note = f"no unrolled wall and no film: {exc}"
        v.layout = v._layout()
        return v

    # --- the plan ------------------------------------------------------------------------------------------------
    def _trajectory(self):
        if self._traj is None:
            self._traj = self.plan.trajectory()
        return self._traj

    def _spray_centres(self, q: np.ndarray) -> np.ndarray:
        out = np.empty((len(q), 3))
        for k, qk in enumerate(q):
            m = self.robot.nozzle(qk)
            out[k] = m.translation + self.process.standoff_m * m.rotation[:, 2]
        return out

    def _layout(self) -> dict[str, Any]:
        rings = []
        traj = self._trajectory()
        for seg in self.plan.rings:
            r: dict[str, Any] = {"ring": seg.ring, "pass": seg.pass_, "t0": round(seg.t_start, 3),
                                 "t1": round(seg.t_end, 3)}
            if self.duct is not None:
                ts = np.linspace(seg.t_start, seg.t_end, RING_POINTS)
                q = traj.sample_many(ts)[0]
                s, th, _ = self.duct.wall_coords(self._spray_centres(q))
                r["pts"] = [[round(float(a), 4), round(math.degrees(float(b)), 2)] for a, b in zip(s, th, strict=True)]
            rings.append(r)
        out: dict[str, Any] = {"plan": self.plan.name, "source": self.source, "duration_s": self.plan.duration_s,
                               "rings": rings, "note": self.note, "duct": None}
        if self.duct is not None:
            out["duct"] = {"name": self.duct.name, "length_m": round(self.duct.length_m, 4),
                           "edge_band_m": self.process.edge_band_m, "tolerance": self.process.tolerance,
                           "film_span": FILM_SPAN}
        return out

    def ring_status(self, state: dict[str, Any]) -> dict[int, str]:
        """Each planned ring: "painted" (its ring_done said complete, or before the job's count of rings done),
        "in progress" (the job is on it) or "to do"."""
        done = int(state.get("rings_done") or 0)
        now = state.get("ring") if state.get("segment") == "ring" else None
        out = {}
        for k, seg in enumerate(self.plan.rings):
            if seg.ring in self._rings_painted or k < done:
                out[seg.ring] = "painted"
            elif seg.ring == now:
                out[seg.ring] = "in progress"
            else:
                out[seg.ring] = "to do"
        return out

    def ring_done(self, ring: int, complete: bool) -> None:
        if complete:
            self._rings_painted.add(ring)

    # --- the film -----------------------------------------------------------------------------------------------
    def gun_event(self, t: float, on: bool, flux_l_min: float) -> None:
        """A gun event of the job (the valve command at service time ``t``): the valve follows it by the cell's
        on or off delay. With these the strokes start and end where the valve did, not at the next state."""
        tv = float(t) + self.valve_delays_s[0 if on else 1]
        bisect.insort(self._valve, (tv, bool(on), float(flux_l_min)))

    def _valve_at(self, t: float) -> tuple[bool, float] | None:
        k = bisect.bisect_right(self._valve, (t, True, math.inf)) - 1
        return (self._valve[k][1], self._valve[k][2]) if k >= 0 else None

    def add_state(self, state: dict[str, Any]) -> bool:
        """Take one state of the job; True when a ring was left (:data:`SETTLE_S` later, and once the gun events
        of its end are in: states and events come by separate subscriptions, and under load the gun-off event may
        come after states of the move beyond the ring; waited for at most :data:`EVENT_WAIT_S`) or the job came to
        rest, and its samples are ready for :meth:`update`."""
        if self.duct is None or state.get("plan") != self.plan.name:
            return False
        q = state.get("q_act") or state.get("q_cmd")
        t = state.get("t")
        if isinstance(t, bool) or not isinstance(t, int | float) or not isinstance(q, list) \
                or len(q) != len(self.plan.joints):
            return False
        t = float(t)
        gun = state.get("gun") or {}
        ring = state.get("ring") if state.get("segment") == "ring" else None
        if self._ring is not None and ring != self._ring and self._due is None:
            self._due = t + SETTLE_S
        self._ring = ring
        if self._pending and t <= self._pending[-1].t:
            return False
        valve = self._valve_at(t)
        on = bool(gun.get("on")) or bool(valve and valve[0])
        flux = gun.get("flux_l_min") if gun.get("on") else 0.0
        flux = float(flux) if isinstance(flux, int | float) and not isinstance(flux, bool) else 0.0
        pt = state.get("plan_time_s")
        pt = float(pt) if isinstance(pt, int | float) and not isinstance(pt, bool) and math.isfinite(pt) else None
        sample = _Sample(t, np.asarray(q, float), on, flux, state.get("pass"), pt)
        if on and not self._pending and self._before is not None:
            self._pending.append(self._before)  # the valve may have opened since the sample before
        if on or (self._pending and self._pending[-1].on):  # the first sample after closes the stroke
            self._pending.append(sample)
        self._before = sample
        if self._due is not None and t >= self._due:
            # the valve record says closed (or the screen has no gun events: the states' flags it is)
            if valve is None or not valve[0] or t >= self._due - SETTLE_S + EVENT_WAIT_S:
                self._due = None
                return bool(self._pending)
            return False
        return not on and bool(self._pending) and state.get("state") not in ("running", "pausing")

    def _with_valve(self, samples: list[_Sample]) -> list[_Sample]:
        """The samples as the valve sprayed: every interval the valve record has the gun open within the samples'
        span, sampled at the states' own spacing from the moment the valve opened to the moment it closed
        (flux linear between the states), the closing sample off. Evenly spaced, so that the spray centre's
        speed (the film's 1/V) is as good at a stroke's ends as within it. Between two states the joints follow the
        plan's spline at the plan time (linear between the states' plan times) plus the following error (linear
        between the states'): the state stream is latest-value and a busy screen or network loses states, and a
        straight line in joint space across a lost stretch of ring is a chord that paints the wrong place. Samples
        the screen has no gun event for (it joined mid-ring) keep the states' own gun flags."""
        t = np.array([x.t for x in samples])
        inside = [v for v in self._valve if t[0] < v[0] < t[-1]]
        start = self._valve_at(t[0])
        if start is None:  # no gun event before: closed until the first one if that one opens it
            if not inside or not inside[0][1]:
                return samples
            start = (False, 0.0)
        changes = [(t[0], *start), *inside]
        dt = float(np.median(np.diff(t)))
        q = np.array([x.q for x in samples])
        pt = np.array([np.nan if x.plan_t is None else x.plan_t for x in samples])
        along = bool(np.isfinite(pt).all())
        if along:
            traj = self._trajectory()
            err = q - traj.sample_many(np.clip(pt, traj.t[0], traj.t[-1]))[0]  # the following error at the states
        # the flux as the states report it: it follows the nozzle's actual speed (a speed override), which the
        # gun event's flux, taken when the valve opened, does not
        fl = np.array([x.flux for x in samples])
        t_fl, fl = t[fl > 0], fl[fl > 0]
        out: list[_Sample] = []
        for (ta, on, flux), nxt in zip(changes, [*changes[1:], (t[-1], False, 0.0)], strict=True):
            tb = nxt[0]
            if not on or tb - ta <= 1e-6:
                continue
            ts = np.append(np.arange(ta, tb - dt / 4, dt), tb)
            if along:
                ps = np.clip(np.interp(ts, t, pt), traj.t[0], traj.t[-1])
                qs = traj.sample_many(ps)[0] + np.column_stack([np.interp(ts, t, err[:, j])
                                                                for j in range(q.shape[1])])
            else:
                qs = np.column_stack([np.interp(ts, t, q[:, j]) for j in range(q.shape[1])])
            fs = np.interp(ts, t_fl, fl) if t_fl.size else np.full(ts.size, flux)
            near = np.clip(np.searchsorted(t, ts), 0, len(samples) - 1)
            out += [_Sample(float(tk), qk, k < len(ts) - 1, float(fk), samples[n].pass_)
                    for k, (tk, qk, fk, n) in enumerate(zip(ts, qs, fs, near, strict=True))]
        return out

    def update(self) -> bool:
        """Deposit the samples taken since the last update; True when the film changed."""
        from ductpaint.plans import coating

        samples = self._pending
        self._pending = samples[-1:] if samples and samples[-1].on else []  # an open stroke goes on from there
        if len(samples) < 2:
            return False
        samples = self._with_valve(samples)
        if not any(x.on for x in samples):
            return False
        centres = self._spray_centres(np.array([x.q for x in samples]))
        keep = [0]
        for k in range(1, len(samples)):
            if np.linalg.norm(centres[k] - centres[keep[-1]]) >= MIN_STEP_M:
                keep.append(k)
        if len(keep) < 2:
            return False
        sel = [samples[k] for k in keep]
        q = np.array([x.q for x in sel])
        frames = [self.robot.nozzle(qk).copy() for qk in q]  # nozzle() returns pinocchio's own, updated in place
        record = coating.SprayRecord(np.array([x.t for x in sel]), np.array([m.translation for m in frames]),
                                     np.array([m.rotation[:, 2] for m in frames]), np.array([x.on for x in sel]),
                                     np.array([x.flux for x in sel]), np.array([m.rotation[:, 0] for m in frames]))
        if self._grid is None:
            self._grid = coating.WallGrid.for_duct(self.duct, GRID_M)
            self._thickness = np.zeros((self._grid.s.size, self._grid.theta.size))
        try:
            strokes = coating.strokes_on_duct(self.duct, record, self.process)
        except PlanError as exc:
            self.note = f"film: samples up to t = {sel[-1].t:.2f} s left out: {exc}"
            return False
        self._thickness += coating.deposit(self._grid, strokes)
        on = [k for k in keep if samples[k].on]
        stations = self.duct.wall_coords(centres[on])[0] if on else []
        for k, station in zip(on, stations, strict=True):
            span = self._painted_s.setdefault(samples[k].pass_, [float(station)] * 2)
            span[0], span[1] = min(span[0], float(station)), max(span[1], float(station))
        self.version += 1
        return True

    def film(self) -> dict[str, Any] | None:
        """The film so far for the page: a byte image (rows = angle 0…360°, columns = station 0…L), the band
        judged so far with its thin and thick cells flagged, and the thinnest and thickest spot there.

        The band is where every pass of the plan has painted: the stations between the painted spray centres of
        each pass (a pass's overlapping rings leave an even film between their centres), the intersection over
        the passes, within the edge bands. Only there is the design film due: after pass A alone there is no
        band yet, and the map shows about half the design film."""
        if self._thickness is None:
            return None
        g, p = self._grid, self.process
        f = self._thickness / self.design_m  # (ns, nt)
        passes = {seg.pass_ for seg in self.plan.rings}
        spans = [self._painted_s[x] for x in passes if x in self._painted_s]
        if len(spans) == len(passes):
            lo = max(max(a for a, _ in spans), p.edge_band_m)
            hi = min(min(b for _, b in spans), self.duct.length_m - p.edge_band_m)
        else:
            lo, hi = 1.0, 0.0  # not every pass painted yet: nothing to judge
        band = (g.s >= lo) & (g.s <= hi)
        img = np.where(f > 0.02, 1 + np.round(np.clip(f / FILM_SPAN, 0, 1) * 254), 0).T  # (nt, ns): angle rows
        flags = np.zeros_like(f, np.uint8)
        tol = p.tolerance
        flags[band[:, None] & (f < 1 - tol)] = 1
        flags[band[:, None] & (f > 1 + tol)] = 2
        out: dict[str, Any] = {"version": self.version, "band_m": None, "spots": None}
        img_ds, flags_ds = _downsample(img, IMAGE_MAX, np.mean), _downsample(flags.T, IMAGE_MAX, np.max)
        out["image"] = {"rows": img_ds.shape[0], "cols": img_ds.shape[1],
                        "film": base64.b64encode(np.round(img_ds).astype(np.uint8).tobytes()).decode(),
                        "flags": base64.b64encode(flags_ds.astype(np.uint8).tobytes()).decode()}
        if band.any():
            fb = f[band]
            area = g.area[band]
            sb = g.s[band]
            spots = {}
            for name, pick in (("thinnest", np.argmin), ("thickest", np.argmax)):
                i, j = divmod(int(pick(fb)), fb.shape[1])
                spots[name] = {"s_m": round(float(sb[i]), 3), "theta_deg": round(math.degrees(float(g.theta[j])), 1),
                               "film": round(float(fb[i, j]), 4)}
            out["band_m"] = [round(lo, 3), round(hi, 3)]
            out["spots"] = spots
            out["mean"] = round(float(np.sum(fb * area) / np.sum(area)), 4)
            out["in_tolerance"] = round(float(np.sum(area[np.abs(fb - 1) <= tol]) / np.sum(area)), 4)
            out["thin_share"] = round(float(np.sum(area[fb < 1 - tol]) / np.sum(area)), 4)
            out["thick_share"] = round(float(np.sum(area[fb > 1 + tol]) / np.sum(area)), 4)
        return out


def _downsample(a: np.ndarray, shape: tuple[int, int], how) -> np.ndarray:
    """``a`` reduced by whole blocks to at most ``shape`` (block mean or max)."""
    fr, fc = max(1, math.ceil(a.shape[0] / shape[0])), max(1, math.ceil(a.shape[1] / shape[1]))
    r, c = a.shape[0] // fr * fr, a.shape[1] // fc * fc
    return how(how(a[:r, :c].astype(float).reshape(r // fr, fr, c // fc, fc), axis=3), axis=1)
