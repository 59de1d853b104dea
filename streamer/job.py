"""The job: state machine, commands, faults, and the setpoints of one cycle. Plain data in, plain data out.

``Job.update(Inputs) -> Outputs`` takes the feedback, the commands that arrived and the time, and returns
the joint setpoints, the gun output, requests to the drives, command replies and events. It has no clock,
no I/O and no threads: the cycle (``streamer/cycle.py``) feeds it, which is what lets a whole job run in
virtual time, deterministically.

States (DESIGN.md §3: in the duct every stop is along the path)::

    idle ─enable→ enabling ─(drives enabled)→ ready ─start→ approach ─(at plan start)→ running
    running ─pause→ pausing ─(ṡ = 0)→ paused ─resume→ resuming ─(ṡ = override)→ running
    running/pausing/resuming ─stop→ stopping ─(ṡ = 0)→ stopped ─retract→ retracting ─(s = 0)→ done
    running ─(end of plan)→ done;  any ─fault→ fault ─reset→ enabling → ready | stopped | approach (rejoin)

A command that does not fit the state is refused with the reason and changes nothing.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from ductpaint.cell import CellConfig
from ductpaint.plans.planfile import Plan, Segment, Trajectory
from ductpaint.streamer.freemove import FreeMove, OutsideLimits
from ductpaint.streamer.gun import GunTiming
from ductpaint.streamer.timescale import LIMIT_KINDS, SPEED_MAX, SPEED_MIN, PathBounds, TimeScale

STATES = ("idle", "enabling", "ready", "approach", "running", "pausing", "paused", "resuming", "stopping",
          "stopped", "retracting", "rewinding", "done", "fault")
VERBS = ("enable", "disable", "load", "start", "pause", "resume", "stop", "retract", "speed", "reset", "status")
PATH_STATES = ("running", "pausing", "resuming", "stopping", "retracting", "rewinding")
GUN_STATES = ("running", "pausing", "resuming", "stopping")
ENABLE_TIMEOUT_S = 5.0
ON_PATH_TOL = 1e-4  # [m|rad] the arm counts as on the path at s within this of q(s)
LIMIT_TOLERANCE = 0.01
# drive events that are reported, not faults (a garbage frame is counted and ignored by the drivers)
# "heartbeat": a lost heartbeat is back; "emcy_reset": a node's EMCY 0x0000 after its fault was reset
INFO_EVENTS = ("bad_frame", "heartbeat", "info", "warning", "emcy_reset")
# backward differences of the last four setpoints (oldest first): velocity, acceleration and jerk (times dt,
# dt², dt³). The setpoints live in a ring of four rows; _DIFF_AT[p] is _DIFF for the ring whose oldest row is p.
_DIFF = np.array([[0.0, 0.0, -1.0, 1.0], [0.0, 1.0, -2.0, 1.0], [-1.0, 3.0, -3.0, 1.0]])
_DIFF_AT = tuple(np.ascontiguousarray(_DIFF[:, [(r - p) % 4 for r in range(4)]]) for p in range(4))


def _index_of_max(a: list[float]) -> int:
    """The index of the largest of ``a`` (the first NaN if any): ``np.argmax`` without releasing the GIL.
    ``np.argmax`` releases it, and a waiting thread (the I/O thread publishing on Zenoh) would then run inside
    the control cycle until it blocks or the interpreter's switch interval (5 ms) takes the GIL back."""
    total = sum(a)  # NaN if any is (the values are absolute: no inf - inf)
    if total != total:
        return next(i for i, x in enumerate(a) if x != x)
    return a.index(max(a))


class Sample(NamedTuple):
    """The job's state at one cycle, as handed over to the I/O thread (see :meth:`Job.sample`)."""

    t: float
    state: str
    prepared: PreparedPlan | None
    s: float | None
    sd: float | None
    speed: float
    q_cmd: np.ndarray
    q_act: np.ndarray | None
    fe: np.ndarray
    fe_max_job: float
    gun_on: bool
    flux_l_min: float
    rings_done: int
    faults: tuple[dict[str, Any], ...]
    interrupted: dict[str, Any] | None
    names: Sequence[str]  # the cell's joint names
    limited: tuple[int, int, float] | None = None  # the override limited: (joint, LIMIT_KINDS index, allowed rate)


def _segment(prepared: PreparedPlan | None, s: float | None) -> dict[str, Any] | None:
    if prepared is None or s is None:
        return None
    k = bisect.bisect_right(prepared.seg_starts, s) - 1
    if k < 0:
        return None
    seg = prepared.plan.segments[k]
    return {"kind": seg.kind, "ring": seg.ring, "pass": seg.pass_}


def state_dict(x: Sample) -> dict[str, Any]:
    """The state as plain JSON-able data (the …/state payload, without the cycle figures)."""
    fe_abs = np.abs(x.fe).tolist()
    k = _index_of_max(fe_abs) if fe_abs else 0
    plan = x.prepared.plan if x.prepared else None
    seg = _segment(x.prepared, x.s)
    return {
        "t": round(x.t, 6),
        "state": x.state,
        "plan": plan.name if plan else None,
        "plan_time_s": round(x.s, 6) if x.s is not None else None,
        "rate": round(x.sd, 6) if x.sd is not None else None,
        "progress": round(x.s / plan.duration_s, 6) if (x.s is not None and plan) else None,
        "segment": seg["kind"] if seg else None,
        "ring": seg["ring"] if seg else None,
        "pass": seg["pass"] if seg else None,
        "speed_percent": round(x.speed * 100, 3),
        "q_cmd": x.q_cmd.tolist(),
        "q_act": x.q_act.tolist() if x.q_act is not None else None,
        "following_error_max": {"value": fe_abs[k] if fe_abs else 0.0,
                                "joint": x.names[k], "job_max": x.fe_max_job},
        "gun": {"on": x.gun_on, "flux_l_min": round(x.flux_l_min, 6)},
        "rings_done": x.rings_done,
        "faults": list(x.faults),
        "interrupted": x.interrupted,
        "speed_limited": None if x.limited is None else {
            "joint": x.names[x.limited[0]], "by": LIMIT_KINDS[x.limited[1]],
            "allowed_percent": round(x.limited[2] * 100, 3)},
    }


@dataclass(frozen=True)
class PreparedPlan:
    """A plan made ready for the cycle (built outside it: this takes milliseconds)."""

    plan: Plan
    source: str
    bounds: PathBounds
    gun: GunTiming
    seg_starts: tuple[float, ...]
    traj: Trajectory
    rings: tuple[Segment, ...]
    ring_starts: tuple[float, ...]


def prepare_plan(plan: Plan, cell: CellConfig, source: str = "") -> PreparedPlan:
    lim = [np.array([getattr(j, k) for j in cell.joints]) for k in ("velocity_max", "acceleration_max",
                                                                    "jerk_max")]
    return PreparedPlan(plan, source or plan.name, PathBounds(plan, *lim), GunTiming(plan, cell.gun),
                        tuple(s.t_start for s in plan.segments), plan.trajectory(), plan.rings,
                        tuple(r.t_start for r in plan.rings))


@dataclass(frozen=True)
class Command:
    verb: str
    args: dict[str, Any] = field(default_factory=dict)
    token: int = 0  # routes the reply back to whoever asked


@dataclass(frozen=True)
class Reply:
    token: int
    ok: bool
    state: str
    error: str | None
    extra: dict[str, Any] | None = None


@dataclass
class Inputs:
    """One cycle's input: time [s], feedback from the drives, commands, the cycle's own health."""

    t: float
    positions: np.ndarray | None = None  # actual joint positions (SI); None before the first feedback
    following_error: np.ndarray | None = None
    enabled: bool = False
    faulted: bool = False
    drive_events: Sequence[Any] = ()  # objects with node, joint, kind, text (drivers.DriveEvent)
    commands: Sequence[Command] = ()
    cycle_fault: str | None = None  # overrun streak, bus error: set by the cycle
    job_error: str | None = None  # an earlier update raised (the cycle held the last setpoints): set by the cycle


@dataclass
class Outputs:
    positions: np.ndarray
    gun_on: bool
    flux_l_min: float
    requests: list[tuple[str, tuple[str, ...] | None]]  # ("enable", None), ("quick_stop", ("j4",)), ...
    replies: list[Reply]
    events: list[dict[str, Any]]


class Refused(Exception):
    """A command that does not fit: the reason goes back in the reply."""


class Job:
    def __init__(self, cell: CellConfig) -> None:
        self.cell = cell
        self.period_s = cell.period_s
        n = len(cell.joints)
        self.names = cell.joint_names
        self.q_min = np.array([j.position_min for j in cell.joints])
        self.q_max = np.array([j.position_max for j in cell.joints])
        self._limits_of = (self.q_min.tolist(), self.q_max.tolist())  # plain floats for the per-cycle check
        self.lim = np.array([[j.velocity_max, j.acceleration_max, j.jerk_max] for j in cell.joints]).T
        dt = self.period_s
        self._inv_lim = 1.0 / (self.lim * np.array([[dt], [dt * dt], [dt**3]]))
        self.fe_window = np.array([j.following_error_window for j in cell.joints])
        self.state = "idle"
        self.prepared: PreparedPlan | None = None
        self.ts: TimeScale | None = None
        self.free = FreeMove(cell, self.period_s)
        self.speed = 1.0
        self.q_cmd = np.zeros(n)
        self.q_act: np.ndarray | None = None
        self.fe = np.zeros(n)
        self.fe_max_job = 0.0
        self.fe_max_joint: str | None = None
        self.in_path = False  # the arm is on the plan's path (somewhere in the duct)
        self.t = 0.0
        self.faults: list[dict[str, Any]] = []
        self._enable_since = 0.0
        self._after_enable = "ready"
        self._after_approach = "running"
        self._gun_on = False
        self._flux = 0.0
        self._hist = np.zeros((4, n))  # the last setpoints, a ring (see _monitor)
        self._hist_n = 0  # rows filled
        self._hist_next = 0  # the row the next setpoint goes to (the oldest once all four are filled)
        self.limit_violations = 0
        self.peak_ratio = np.zeros(3)  # largest |v|, |a|, |j| of the setpoints over the limits
        self._ring_idx = -1  # index into plan.rings of the ring being painted
        self._ring_ok = True
        self._ring_reason: str | None = None
        self.rings_done: list[dict[str, Any]] = []
        self.gun_on_s = 0.0
        self.paint_l = 0.0
        self._events: list[dict[str, Any]] = []
        self._requests: list[tuple[str, tuple[str, ...] | None]] = []
        self.interrupted: dict[str, Any] | None = None  # a job restored after a crash (see restore)
        self._rewind_ring: int | None = None
        self._sent: tuple[np.ndarray, float | None] = (self.q_cmd, None)  # the last setpoint returned, its s

    def restore(self, prepared: PreparedPlan, s: float, rings_done: Sequence[dict[str, Any]],
                info: dict[str, Any]) -> None:
        """Take up a job interrupted by a crash, before the cycle starts (the service's resume hook).

        The arm is on the plan's path near plan time ``s``; ``rings_done`` are the journal's finished rings,
        which are never painted again. ``enable`` then brings the job to ``stopped`` (moving back onto the path
        if an axis drifted), and ``resume`` rewinds along the path, gun closed, to before the first ring not
        completed and paints on from there.
        """
        self.prepared = prepared
        self.ts = TimeScale(prepared.bounds, self.period_s)
        self.ts.reset(min(max(s, 0.0), self.ts.end_s))
        self.in_path = True
        self.rings_done = [dict(r) for r in rings_done]
        self.interrupted = dict(info)
        self._ring_idx = -1

    def _resume_point(self) -> tuple[int | None, float]:
        """The first ring not completed, and the plan time to start from: the start of the segment before it."""
        assert self.prepared is not None
        done = {r["ring"] for r in self.rings_done if r.get("complete")}
        segs = self.prepared.plan.segments
        for i, seg in enumerate(segs):
            if seg.kind == "ring" and seg.ring not in done:
                before = segs[i - 1] if i > 0 and segs[i - 1].kind != "ring" else seg
                return seg.ring, before.t_start
        return None, self.ts.end_s if self.ts else 0.0

    # --- the cycle's entry point ------------------------------------------------------------------------
    def update(self, inp: Inputs) -> Outputs:
        self.t = inp.t
        self._events = []
        self._requests = []
        if inp.positions is not None:
            self.q_act = np.asarray(inp.positions, dtype=float)
        fe_abs = None
        if inp.following_error is not None:
            self.fe = np.asarray(inp.following_error, dtype=float)
            fe_abs = np.abs(self.fe)
            if self.state not in ("idle", "enabling"):
                a = fe_abs.tolist()
                k = _index_of_max(a)
                if a[k] > self.fe_max_job:
                    self.fe_max_job, self.fe_max_joint = a[k], self.names[k]
        if inp.job_error:
            self._held(inp.job_error)
        self._check_faults(inp, fe_abs)
        replies = [self._command(c) for c in inp.commands]
        self._advance(inp)
        q = self._setpoint()
        self._gun(q)
        self._monitor(q)
        self._sent = (q, self.ts.state.s if self.ts is not None else None)
        return Outputs(q, self._gun_on, self._flux, self._requests, replies, self._events)

    def _held(self, text: str) -> None:
        """An earlier update raised and the cycle held the last setpoint it got, gun closed: whatever that
        update changed before it raised (the path parameter, the free move) is taken back to that setpoint, at
        rest, so the next one continues from where the arm was held, without a jump. Then a fault as any."""
        q, s = self._sent
        self.q_cmd = q.copy()
        if self.ts is not None and s is not None:
            self.ts.reset(s)
        if not self.free.finished:
            self.free.start(q, np.zeros_like(q), np.zeros_like(q), None)
        self._hist[:] = q  # held: at rest
        self._hist_n, self._hist_next = 4, 0
        self._fault("job", text)

    # --- events and state ----------------------------------------------------------------------------
    def _event(self, kind: str, **data: Any) -> None:
        ev = {"t": round(self.t, 6), "kind": kind, **data}
        if self.ts is not None:
            ev.setdefault("plan_time", round(self.ts.state.s, 6))
        self._events.append(ev)

    def _goto(self, state: str, why: str = "") -> None:
        if state != self.state:
            self._event("state", previous=self.state, state=state, **({"reason": why} if why else {}))
            self.state = state

    # --- commands ----------------------------------------------------------------------------------------
    def _command(self, c: Command) -> Reply:
        try:
            if c.verb not in VERBS:
                raise Refused(f"unknown command {c.verb!r}; commands: {', '.join(VERBS)}")
            extra = getattr(self, f"_cmd_{c.verb}")(c.args)
        except Refused as exc:
            self._event("command", verb=c.verb, ok=False, error=str(exc))
            return Reply(c.token, False, self.state, str(exc))
        if c.verb != "status":
            self._event("command", verb=c.verb, ok=True)
        return Reply(c.token, True, self.state, None, extra)

    def _need(self, *states: str, verb: str) -> None:
        if self.state not in states:
            raise Refused(f"{verb} is not possible in state {self.state} (possible in: {', '.join(states)})")

    def _cmd_status(self, args: dict) -> dict:
        return {"status": self.snapshot()}

    def _cmd_enable(self, args: dict) -> None:
        self._need("idle", verb="enable")
        self._start_enabling("stopped" if self.in_path else "ready")

    def _start_enabling(self, then: str) -> None:
        self._requests.append(("enable", None))
        self._enable_since = self.t
        self._after_enable = then
        self._goto("enabling")

    def _cmd_disable(self, args: dict) -> None:
        self._need("ready", "done", "stopped", "paused", "enabling", verb="disable")
        if self.state == "paused":
            self._goto("stopped", "disable while paused: the job ends here")
        self._requests.append(("disable", None))
        self._goto("idle")

    def _cmd_load(self, args: dict) -> None:
        self._need("idle", "ready", "done", verb="load")
        prepared = args.get("prepared")
        if not isinstance(prepared, PreparedPlan):
            raise Refused("load needs a plan: {\"plan\": \"<plan folder>\"}")
        if prepared.plan.joint_names != self.names:
            raise Refused(f"plan {prepared.plan.name!r} is for joints {', '.join(prepared.plan.joint_names)}")
        self.prepared = prepared
        self.ts = TimeScale(prepared.bounds, self.period_s)
        self.in_path = False
        self.interrupted = None
        self._event("plan", plan=prepared.plan.name, source=prepared.source, duration_s=prepared.plan.duration_s,
                    rings=len(prepared.plan.rings))

    def _cmd_start(self, args: dict) -> None:
        self._need("ready", "done", verb="start")
        if self.prepared is None or self.ts is None:
            raise Refused("no plan loaded: load one first ({\"plan\": \"<plan folder>\"})")
        self._plan_approach(self.prepared.traj.position(0.0))  # refused before anything changes
        self.ts.reset(0.0)
        self._ring_idx = -1
        self.rings_done = []
        self.fe_max_job = 0.0
        self.limit_violations = 0
        self.peak_ratio[:] = 0.0
        self.gun_on_s = self.paint_l = 0.0
        self._event("job", action="start", plan=self.prepared.plan.name)
        self._begin_approach("running")

    def _plan_approach(self, target: np.ndarray) -> None:
        """The free move from the setpoint at rest to ``target``, checked against the position limits."""
        try:
            self.free.start(self.q_cmd, np.zeros_like(self.q_cmd), np.zeros_like(self.q_cmd), target)
        except OutsideLimits as exc:
            raise Refused(str(exc)) from None

    def _approach(self, target: np.ndarray, then: str) -> None:
        self._plan_approach(target)
        self._begin_approach(then)

    def _begin_approach(self, then: str) -> None:
        self._after_approach = then
        self._hist[:3] = self.q_cmd  # the move starts from rest
        self._hist_n, self._hist_next = 3, 3
        self._goto("approach")

    def _cmd_pause(self, args: dict) -> None:
        self._need("running", "resuming", verb="pause")
        assert self.ts is not None
        self.ts.set_rate(0.0)
        self._goto("pausing")

    def _cmd_resume(self, args: dict) -> None:
        if self.state == "stopped" and self.interrupted is not None and self.in_path and self.ts is not None:
            ring, s0 = self._resume_point()
            self.rings_done = [r for r in self.rings_done if r.get("complete")]
            self._rewind_ring = ring
            self.ts.goto(s0)
            self._event("rewind", ring=ring, to_plan_time=round(s0, 6))
            self._goto("rewinding", f"back along the path to before ring {ring}, gun closed")
            return
        self._need("paused", "pausing", verb="resume")
        assert self.ts is not None
        self.ts.set_rate(self.speed)
        self._goto("resuming")

    def _cmd_stop(self, args: dict) -> None:
        self._need("approach", "running", "pausing", "paused", "resuming", "retracting", "rewinding", verb="stop")
        if self.state == "approach":
            self.free.start(self.free.q, self.free.v, self.free.a, None)
            self._after_approach = "ready"
            self._goto("stopping", "stop during the approach: braking outside the duct")
            return
        assert self.ts is not None
        self.ts.set_rate(0.0)
        self._goto("stopping")

    def _cmd_retract(self, args: dict) -> None:
        self._need("paused", "stopped", verb="retract")
        if not self.in_path or self.ts is None:
            raise Refused("the arm is not on the plan's path: nothing to retract along")
        self.ts.goto(0.0)
        self._goto("retracting", "back along the path to the duct entry, gun closed")

    def _cmd_speed(self, args: dict) -> None:
        value = args.get("percent", args.get("value"))
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise Refused("speed needs {\"percent\": <number from 10 to 120>}")
        if not SPEED_MIN * 100 - 1e-9 <= value <= SPEED_MAX * 100 + 1e-9:
            raise Refused(f"speed {value:g} % is outside {SPEED_MIN * 100:g}–{SPEED_MAX * 100:g} %")
        self.speed = float(value) / 100.0
        if self.ts is not None and self.state in ("running", "resuming"):
            self.ts.set_rate(self.speed)
        self._event("speed", percent=float(value))

    def _cmd_reset(self, args: dict) -> None:
        joint = args.get("joint")
        if joint is not None and joint not in self.names:
            raise Refused(f"reset: no joint {joint!r} (joints: {', '.join(self.names)})")
        self._need("fault", *(() if joint else ("done",)), verb="reset")
        if self.state == "done":
            self._goto("ready")
            return
        if not self._at_rest():
            raise Refused("the arm is still stopping along the path; reset once it is at rest")
        if joint is not None:  # that axis alone: fault reset and enable; the others are not touched
            self.faults = [f for f in self.faults if f.get("joint") != joint]
            self._requests.append(("fault_reset", (joint,)))
            self._requests.append(("enable", (joint,)))
            if self.faults:  # other faults remain: the job stays in fault
                return
            self._enable_since = self.t
            self._after_enable = "stopped" if self.in_path else "ready"
            self._goto("enabling")
            return
        self.faults = []
        self._requests.append(("fault_reset", None))
        self._start_enabling("stopped" if self.in_path else "ready")

    # --- faults --------------------------------------------------------------------------------------------
    def _fault(self, source: str, text: str, joint: str | None = None, node: int | None = None) -> None:
        key = (source, joint)
        if any((f["source"], f.get("joint")) == key for f in self.faults):
            return
        f = {"source": source, "text": text, **({"joint": joint} if joint else {}),
             **({"node": node} if node is not None else {})}
        self.faults.append(f)
        self._event("fault", **f)
        if self.state == "fault":
            if joint is not None and joint in self.names:
                self._requests.append(("quick_stop", (joint,)))
            return
        if self._gun_on:  # at once: before anything else this cycle
            self._event("gun", on=False, flux_l_min=0.0, reason="fault")
        self._gun_on, self._flux = False, 0.0
        # quick stop is for axes: a fault of the gun node ("gun") closes the gun by the gun output (above) and
        # stops the axes along the path (below); asking the drivers to quick-stop "gun" fails the cycle's write
        if joint is not None and joint in self.names:
            self._requests.append(("quick_stop", (joint,)))
        elif source == "bus":
            self._requests.append(("quick_stop", None))
        if self.state == "approach" or (self.state == "stopping" and not self.free.finished):
            self.free.start(self.free.q, self.free.v, self.free.a, None)
        elif self.ts is not None and self.state in PATH_STATES:
            self.ts.set_rate(0.0)
        self._goto("fault", text)

    def _check_faults(self, inp: Inputs, fe_abs: np.ndarray | None) -> None:
        for ev in inp.drive_events:
            kind = str(getattr(ev, "kind", "fault"))
            if kind in INFO_EVENTS:
                self._event("drive", event=kind, text=str(getattr(ev, "text", "")),
                            joint=getattr(ev, "joint", None), node=getattr(ev, "node", None))
                continue
            self._fault(kind, str(getattr(ev, "text", kind)), getattr(ev, "joint", None),
                        getattr(ev, "node", None))
        if inp.cycle_fault:
            self._fault("bus" if inp.cycle_fault.startswith("bus error") else "cycle", inp.cycle_fault)
        # while enabling after a reset the drives need a few cycles to leave fault: the enable timeout judges that
        if inp.faulted and self.state not in ("idle", "fault", "enabling"):
            self._fault("drive", "a drive reports a fault (statusword)")
        if self.state in ("approach", *PATH_STATES, "paused", "stopped", "ready", "done"):
            over = (np.abs(self.fe) if fe_abs is None else fe_abs) > self.fe_window
            for i in np.flatnonzero(over) if over.any() else ():
                self._fault("following_error", f"joint {self.names[i]}: following error {self.fe[i]:.4g} "
                            f"exceeds its window {self.fe_window[i]:g}", self.names[i])
            if self.state not in ("ready", "done") and not inp.enabled and not inp.faulted and not self.faults:
                self._fault("drive", "the drives left operation enabled")

    # --- motion ------------------------------------------------------------------------------------------
    def _at_rest(self) -> bool:
        if self.state == "fault" and not self.free.finished:
            return False
        return self.ts is None or self.ts.at_rest

    def _advance(self, inp: Inputs) -> None:
        st = self.state
        if st == "enabling":
            if inp.enabled and not inp.faulted:
                if self._after_enable == "stopped" and self._off_path():
                    assert self.prepared is not None and self.ts is not None
                    target = self.prepared.traj.position(self.ts.state.s)
                    try:
                        self._approach(target, "stopped")
                    except Refused as exc:
                        self._fault("limit_guard", f"moving back onto the path: {exc}")
                        return
                    self._event("rejoin", reason="an axis left the path while stopped: moving back onto it")
                else:
                    self._goto(self._after_enable)
            elif self.t - self._enable_since > ENABLE_TIMEOUT_S:
                self._fault("enable", f"the drives did not reach operation enabled within {ENABLE_TIMEOUT_S:g} s")
        elif st == "approach" and self.free.finished:
            if self._after_approach == "running":
                assert self.ts is not None
                self.in_path = True
                self.ts.reset(0.0)
                self.ts.set_rate(self.speed)
                self._goto("running")
            else:
                self._goto(self._after_approach)

    def _off_path(self) -> bool:
        if self.q_act is None or self.prepared is None or self.ts is None:
            return False
        q = self.prepared.traj.position(self.ts.state.s)
        return bool(np.max(np.abs(self.q_act - q)) > ON_PATH_TOL * 10)

    def _setpoint(self) -> np.ndarray:
        st = self.state
        free_active = st == "approach" or (st in ("stopping", "fault") and not self.free.finished)
        if st in ("idle", "enabling"):
            if self.q_act is not None:
                self.q_cmd = self.q_act.copy()
            self._hist_n = self._hist_next = 0
            return self.q_cmd
        if free_active:
            self.q_cmd = self.free.step()
            if st == "stopping" and self.free.finished:
                self._goto(self._after_approach)
            return self.q_cmd
        ts = self.ts
        if ts is None or not (st in PATH_STATES or st == "fault"):
            return self.q_cmd
        if st == "fault" and ts.at_rest:
            return self.q_cmd
        r = ts.step(self.speed)
        assert self.prepared is not None
        self.q_cmd = self.prepared.traj.position(r.s)
        self._path_transitions()
        return self.q_cmd

    def _path_transitions(self) -> None:
        ts = self.ts
        assert ts is not None and self.prepared is not None
        r = ts.state
        st = self.state
        if st == "running" and r.s >= ts.end_s:
            self._ring_progress()
            self.in_path = False
            self._event("job", action="done", plan=self.prepared.plan.name)
            self._goto("done", "end of plan")
        elif st in ("pausing", "stopping") and ts.at_rest:
            self._goto("paused" if st == "pausing" else "stopped")
        elif st == "resuming" and abs(r.sd - ts.want) < 1e-9 and abs(r.sdd) < 1e-9:
            self._goto("running")
        elif st == "rewinding" and ts.at_rest and ts.goal is not None and abs(r.s - ts.goal) < 1e-9:
            self.interrupted = None
            ts.set_rate(self.speed)
            self._goto("resuming", f"painting on from ring {self._rewind_ring}")
        elif st == "retracting" and ts.at_rest and ts.goal is not None and abs(r.s - ts.goal) < 1e-9:
            self.in_path = False
            self.interrupted = None
            self._event("job", action="retracted", plan=self.prepared.plan.name)
            self._goto("done", "retracted to the duct entry")

    # --- gun -------------------------------------------------------------------------------------------------
    def _gun(self, q: np.ndarray) -> None:
        if self.prepared is None or self.ts is None or self.state not in (*GUN_STATES, "fault", "retracting"):
            self._set_gun(False, 0.0)
            return
        r = self.ts.state
        cmd = self.prepared.gun.command(r.s, r.sd, allowed=self.state in GUN_STATES)
        self._set_gun(cmd.on, cmd.flux_l_min)
        self._ring_progress(cmd)

    def _set_gun(self, on: bool, flux: float) -> None:
        if on != self._gun_on:
            self._event("gun", on=on, flux_l_min=round(flux, 6))
        self._gun_on, self._flux = on, flux
        if on:
            self.gun_on_s += self.period_s
            self.paint_l += flux * self.period_s / 60.0

    def _ring_progress(self, cmd: Any = None) -> None:
        """Mark rings started, completed and incomplete as the path moves forward."""
        assert self.prepared is not None and self.ts is not None
        rings = self.prepared.rings
        s = self.ts.state.s
        if self._ring_idx >= 0:
            ring = rings[self._ring_idx]
            interrupted = cmd is not None and (cmd.low_flux or (cmd.planned_on and self.state not in GUN_STATES))
            if interrupted and self._ring_ok and self.state != "retracting":
                self._ring_ok = False
                self._ring_reason = ("gun closed: flux below the gun's range at this speed" if cmd.low_flux
                                     else f"gun closed in state {self.state}")
                self._event("ring_incomplete", ring=ring.ring, reason=self._ring_reason)
            if s >= ring.t_end and self.state != "retracting":
                entry = {"ring": ring.ring, "pass": ring.pass_, "t_start": ring.t_start, "t_end": ring.t_end,
                         "complete": self._ring_ok, "reason": self._ring_reason, "speed": self.speed}
                self.rings_done.append(entry)
                self._event("ring_done", **entry)
                self._ring_idx = -1
        if self._ring_idx < 0 and self.state in GUN_STATES:
            k = bisect.bisect_right(self.prepared.ring_starts, s) - 1
            if k >= 0 and s < rings[k].t_end and all(d["ring"] != rings[k].ring for d in self.rings_done):
                self._ring_idx = k
                self._ring_ok, self._ring_reason = True, None
                self._event("ring_start", ring=rings[k].ring, pass_=rings[k].pass_)

    # --- limits ------------------------------------------------------------------------------------------------
    def _monitor(self, q: np.ndarray) -> None:
        """Finite differences of the setpoints against the limits; the last guard on positions."""
        lo, hi = self._limits_of
        i = next((i for i, (x, a, b) in enumerate(zip(q.tolist(), lo, hi, strict=True)) if x < a or x > b), -1)
        if i >= 0:
            q[:] = np.clip(q, self.q_min, self.q_max)
            self._fault("limit_guard", f"joint {self.names[i]}: setpoint outside its position limits: held")
        i = self._hist_next
        self._hist[i] = q
        self._hist_next = i = (i + 1) & 3
        if self._hist_n < 4:
            self._hist_n += 1
            if self._hist_n < 4:
                return
        ratio = (np.abs(_DIFF_AT[i] @ self._hist) * self._inv_lim).max(axis=1)  # v, a, j over their limits
        np.maximum(self.peak_ratio, ratio, out=self.peak_ratio)
        if max(ratio.tolist()) > 1 + LIMIT_TOLERANCE:
            self.limit_violations += 1
            if self.limit_violations <= 10:
                self._event("limit", ratio=[round(float(x), 4) for x in ratio])

    # --- the snapshot --------------------------------------------------------------------------------------------
    def segment(self) -> dict[str, Any] | None:
        return _segment(self.prepared, self.ts.state.s if self.ts else None)

    def sample(self) -> Sample:
        """What the state snapshot says, taken in a microsecond or two (copies of the arrays, references to
        data that does not change): the cycle hands this over and the I/O thread makes the dict of it."""
        ts = self.ts
        r = ts.state if ts else None
        limited = None
        if ts is not None and ts.limited is not None and self.state in ("running", "resuming"):
            limited = (*ts.limited, ts.want)
        return Sample(self.t, self.state, self.prepared, r.s if r else None, r.sd if r else None, self.speed,
                      self.q_cmd.copy(), self.q_act.copy() if self.q_act is not None else None, self.fe.copy(),
                      self.fe_max_job, self._gun_on, self._flux, len(self.rings_done), tuple(self.faults),
                      self.interrupted, self.names, limited)

    def snapshot(self) -> dict[str, Any]:
        """The state as plain JSON-able data (the …/state payload, without the cycle figures)."""
        return state_dict(self.sample())

    def summary(self) -> dict[str, Any]:
        plan = self.prepared.plan if self.prepared else None
        return {
            "state": self.state,
            "plan": plan.name if plan else None,
            "plan_time_s": self.ts.state.s if self.ts else None,
            "rings_painted": sum(1 for d in self.rings_done if d["complete"]),
            "rings_incomplete": sum(1 for d in self.rings_done if not d["complete"]),
            "rings_planned": len(plan.rings) if plan else 0,
            "gun_on_s": self.gun_on_s,
            "paint_l": self.paint_l,
            "following_error_max": self.fe_max_job,
            "following_error_max_joint": self.fe_max_joint,
            "limit_violations": self.limit_violations,
            "peak_over_limit": {"velocity": float(self.peak_ratio[0]), "acceleration": float(self.peak_ratio[1]),
                                "jerk": float(self.peak_ratio[2])},
            "faults": list(self.faults),
        }
