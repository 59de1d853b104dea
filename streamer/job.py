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
    idle ─home→ homing ─(every joint homed, or one failed, or stop)→ idle
    idle ─jog→ enabling → jogging;  ready | stopped ─jog→ jogging ─(no jog for 0.2 s, at rest)→ ready

Homing: see :mod:`.homing` (a mixin of the job); ``start`` is refused until every joint is homed or absolute.
Jog: see :mod:`.jog`.

A command that does not fit the state is refused with the reason and changes nothing. The vocabulary (states,
verbs, requests, event kinds) and the plain data in and out are in :mod:`.interface`; the books (rings, paint)
in :mod:`.accounting`; the last guard on the setpoints in :mod:`.limitmonitor`; the snapshot in :mod:`.snapshot`.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ductpaint.cell import CellConfig
from ductpaint.streamer.accounting import GUN_STATES, Accounting
from ductpaint.streamer.faults import Faults
from ductpaint.streamer.freemove import FreeMove, OutsideLimits
from ductpaint.streamer.homing import Homing
from ductpaint.streamer.interface import (
    VERBS,
    Command,
    EventKind,
    Inputs,
    Outputs,
    Refused,
    Reply,
    Request,
    State,
    Verb,
)
from ductpaint.streamer.jobjog import JobJog
from ductpaint.streamer.jobview import JobView
from ductpaint.streamer.jog import (
    Jog,
    NozzleJog,
    jog_caps,
    nozzle_levers,
)
from ductpaint.streamer.limitmonitor import LimitMonitor
from ductpaint.streamer.motion import Motion
from ductpaint.streamer.prepared import PreparedPlan
from ductpaint.streamer.resume import PaintStop, backup_point, hold_closed
from ductpaint.streamer.snapshot import index_of_max
from ductpaint.streamer.timescale import SPEED_MAX, SPEED_MIN, TimeScale


class Job(Homing, JobJog, Faults, Motion, JobView):
    def __init__(self, cell: CellConfig) -> None:
        self.cell = cell
        self.period_s = cell.period_s
        n = len(cell.joints)
        self.names = cell.joint_names
        self.monitor = LimitMonitor(cell)
        self.fe_window = np.array([j.following_error_window for j in cell.joints])
        self.state = State.IDLE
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
        self._after_enable = State.READY
        self._after_approach = State.RUNNING
        self._gun_on = False
        self._flux = 0.0
        self._events: list[dict[str, Any]] = []
        self._requests: list[tuple[Request, tuple[str, ...] | None]] = []
        self.books = Accounting(self.period_s, self._event)
        self._init_homing(cell)
        try:
            self._jog_caps: np.ndarray | None = jog_caps(cell, nozzle_levers(cell))
            self._jog_refusal = ""
            self._nozzle: NozzleJog | None = NozzleJog(self._jog_caps)
        except ValueError as exc:  # a cell of other joints than the shipped model: no bound, no jog
            self._jog_caps, self._jog_refusal, self._nozzle = None, str(exc), None
        self.jog = Jog(cell, self.period_s)
        self._jog_want = np.zeros(n)
        self._jog_until = -1.0
        self._jog_cmd: tuple[str, int, float] | None = None  # (joint or axis, direction, percent) of the latest
        self._jog_axis: str | None = None  # a nozzle jog: along "spray" or "boom"
        self._nozzle_k = 0  # cycles of the nozzle jog
        self._nozzle_for: tuple[str, int, float] | None = None  # the jog its joint velocities were made for
        self._jog_refused = ""  # the last jog refusal's reason (said once while it repeats)
        self.interrupted: dict[str, Any] | None = None  # a job restored after a crash (see restore)
        self._rewind_ring: int | None = None
        self._paint_stop = PaintStop()  # where a pause closed the valve mid-ring (streamer/resume.py)
        self._reopen_s: float | None = None  # the gun stays closed until the valve would open here
        self._resume_on_rest = False  # resume asked while pausing after the gun closed: back up once at rest
        self._sent: tuple[np.ndarray, float | None] = (self.q_cmd, None)  # the last setpoint returned, its s
        self._handlers: dict[str, Callable[[dict], dict | None]] = {
            Verb.ENABLE: self._cmd_enable, Verb.DISABLE: self._cmd_disable, Verb.LOAD: self._cmd_load,
            Verb.START: self._cmd_start, Verb.PAUSE: self._cmd_pause, Verb.RESUME: self._cmd_resume,
            Verb.STOP: self._cmd_stop, Verb.RETRACT: self._cmd_retract, Verb.SPEED: self._cmd_speed,
            Verb.RESET: self._cmd_reset, Verb.STATUS: self._cmd_status, Verb.HOME: self._cmd_home,
            Verb.JOG: self._cmd_jog,
        }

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
        self.books.rings_done = [dict(r) for r in rings_done]
        self.interrupted = dict(info)
        self.books.forget_current()

    def _resume_point(self) -> tuple[int | None, float]:
        """The first ring not completed, and the plan time to start from: the start of the segment before it."""
        assert self.prepared is not None
        done = {r["ring"] for r in self.books.rings_done if r.get("complete")}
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
            if self.state not in (State.IDLE, State.ENABLING):
                a = fe_abs.tolist()
                k = index_of_max(a)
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
        self.monitor.at_rest(q, 4)  # held: at rest
        self._fault("job", text)

    # --- events and state ----------------------------------------------------------------------------
    def _event(self, kind: EventKind, **data: Any) -> None:
        ev = {"t": round(self.t, 6), "kind": kind, **data}
        if self.ts is not None:
            ev.setdefault("plan_time", round(self.ts.state.s, 6))
        self._events.append(ev)

    def _goto(self, state: State, why: str = "") -> None:
        if state != self.state:
            self._event(EventKind.STATE, previous=self.state, state=state, **({"reason": why} if why else {}))
            self.state = state

    # --- commands ----------------------------------------------------------------------------------------
    def _command(self, c: Command) -> Reply:
        try:
            handler = self._handlers.get(c.verb)
            if handler is None:
                raise Refused(f"unknown command {c.verb!r}; commands: {', '.join(VERBS)}")
            extra = handler(c.args)
        except Refused as exc:
            # a jog held against a refusal repeats it 10 times a second: one event per reason
            if c.verb != Verb.JOG or str(exc) != self._jog_refused:
                self._event(EventKind.COMMAND, verb=c.verb, ok=False, error=str(exc))
            if c.verb == Verb.JOG:
                self._jog_refused = str(exc)
            return Reply(c.token, False, self.state, str(exc))
        # status, jog repeats and the service's homing polls come many times a second: no event for each
        if c.verb not in (Verb.STATUS, Verb.JOG) and c.args.get("_step") != "poll":
            self._event(EventKind.COMMAND, verb=c.verb, ok=True)
        return Reply(c.token, True, self.state, None, extra)

    def _need(self, *states: State, verb: str) -> None:
        if self.state not in states:
            raise Refused(f"{verb} is not possible in state {self.state} (possible in: {', '.join(states)})")

    def _cmd_status(self, args: dict) -> dict:
        return {"status": self.snapshot()}

    def _cmd_enable(self, args: dict) -> None:
        self._need(State.IDLE, verb="enable")
        self._not_homing("enable")
        self._start_enabling(State.STOPPED if self.in_path else State.READY)

    def _start_enabling(self, then: str) -> None:
        self._requests.append((Request.ENABLE, None))
        self._enable_since = self.t
        self._after_enable = then
        self._goto(State.ENABLING)

    def _cmd_disable(self, args: dict) -> None:
        self._need(State.READY, State.DONE, State.STOPPED, State.PAUSED, State.ENABLING, verb="disable")
        if self.state == State.PAUSED:
            self._goto(State.STOPPED, "disable while paused: the job ends here")
        self._requests.append((Request.DISABLE, None))
        self._goto(State.IDLE)

    def _cmd_load(self, args: dict) -> None:
        self._need(State.IDLE, State.READY, State.DONE, verb="load")
        prepared = args.get("prepared")
        if not isinstance(prepared, PreparedPlan):
            raise Refused("load needs a plan: {\"plan\": \"<plan folder>\"}")
        if prepared.plan.joint_names != self.names:
            raise Refused(f"plan {prepared.plan.name!r} is for joints {', '.join(prepared.plan.joint_names)}")
        self.prepared = prepared
        self.ts = TimeScale(prepared.bounds, self.period_s)
        self.in_path = False
        self.interrupted = None
        self._event(EventKind.PLAN, plan=prepared.plan.name, source=prepared.source,
                    duration_s=prepared.plan.duration_s, rings=len(prepared.plan.rings))

    def _cmd_start(self, args: dict) -> None:
        self._need(State.READY, State.DONE, verb="start")
        if self.prepared is None or self.ts is None:
            raise Refused("no plan loaded: load one first ({\"plan\": \"<plan folder>\"})")
        self._need_homed()
        self._plan_approach(self.prepared.traj.position(0.0))  # refused before anything changes
        self.ts.reset(0.0)
        self._forget_paint_stop()
        self.books.clear()
        self.monitor.clear()
        self.fe_max_job = 0.0
        self._event(EventKind.JOB, action="start", plan=self.prepared.plan.name)
        self._begin_approach(State.RUNNING)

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
        self.monitor.at_rest(self.q_cmd, 3)  # the move starts from rest
        self._goto(State.APPROACH)

    def _cmd_pause(self, args: dict) -> None:
        self._need(State.RUNNING, State.RESUMING, verb="pause")
        assert self.ts is not None
        self.ts.set_rate(0.0)
        self._goto(State.PAUSING)

    def _cmd_resume(self, args: dict) -> None:
        if self.state == State.STOPPED and self.interrupted is not None and self.in_path and self.ts is not None:
            # the service restarted: drives with incremental encoders may have lost power and their reference
            self._need_homed()
            ring, s0 = self._resume_point()
            self.books.rings_done = [r for r in self.books.rings_done if r.get("complete")]
            self._rewind_ring = ring
            self.ts.goto(s0)
            self._event(EventKind.REWIND, ring=ring, to_plan_time=round(s0, 6))
            self._goto(State.REWINDING, f"back along the path to before ring {ring}, gun closed")
            return
        self._need(State.PAUSED, State.PAUSING, verb="resume")
        assert self.ts is not None
        if self._paint_stop.s is not None or self._reopen_s is not None:
            if self.state == State.PAUSING:  # backing up needs rest: once there
                self._resume_on_rest = True
                return
            self._back_up_to_reopen()
            return
        self.ts.set_rate(self.speed)
        self._goto(State.RESUMING)

    def _back_up_to_reopen(self) -> None:
        """Resume a ring the pause interrupted: back along the path, gun closed, far enough to be at the ring's
        speed again where the paint stopped, and hold the gun closed until its valve opens there."""
        assert self.ts is not None and self.prepared is not None
        gun = self.prepared.gun
        x = self._paint_stop.s if self._paint_stop.s is not None else self._reopen_s
        assert x is not None
        i = bisect.bisect_right(gun.starts, x) - 1
        floor = gun.ends[i - 1] if i >= 1 else 0.0  # never back into the paint of the ring before
        back = min(backup_point(self.ts, x, self.speed, gun.d_on, floor), self.ts.state.s)
        self._paint_stop.clear()
        self._reopen_s = x
        self._rewind_ring = gun.rings[i] if i >= 0 else None
        self.ts.goto(back)
        self._event(EventKind.REWIND, ring=self._rewind_ring, to_plan_time=round(back, 6), reopen_plan_time=round(x, 6))
        self._goto(State.REWINDING, "back along the path, gun closed, to reopen it where the pause closed it")

    def _forget_paint_stop(self) -> None:
        self._paint_stop.clear()
        self._reopen_s = None
        self._resume_on_rest = False

    def _cmd_stop(self, args: dict) -> None:
        self._need(State.APPROACH, State.RUNNING, State.PAUSING, State.PAUSED, State.RESUMING, State.RETRACTING,
                   State.REWINDING, State.HOMING, State.JOGGING, verb="stop")
        if self.state == State.HOMING:
            self._home_failed("stopped by the operator: the drive halted (quick stop)")
            return
        if self.state == State.JOGGING:
            self._jog_until = -1.0  # brake now
            return
        if self.state == State.APPROACH:
            self.free.start(self.free.q, self.free.v, self.free.a, None)
            self._after_approach = State.READY
            self._goto(State.STOPPING, "stop during the approach: braking outside the duct")
            return
        assert self.ts is not None
        self.ts.set_rate(0.0)
        self._forget_paint_stop()
        self._goto(State.STOPPING)

    def _cmd_retract(self, args: dict) -> None:
        self._need(State.PAUSED, State.STOPPED, verb="retract")
        if not self.in_path or self.ts is None:
            raise Refused("the arm is not on the plan's path: nothing to retract along")
        self.ts.goto(0.0)
        self._goto(State.RETRACTING, "back along the path to the duct entry, gun closed")

    def _cmd_speed(self, args: dict) -> None:
        value = args.get("percent", args.get("value"))
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise Refused("speed needs {\"percent\": <number from 10 to 120>}")
        if not SPEED_MIN * 100 - 1e-9 <= value <= SPEED_MAX * 100 + 1e-9:
            raise Refused(f"speed {value:g} % is outside {SPEED_MIN * 100:g}–{SPEED_MAX * 100:g} %")
        self.speed = float(value) / 100.0
        if self.ts is not None and self.state in (State.RUNNING, State.RESUMING):
            self.ts.set_rate(self.speed)
        self._event(EventKind.SPEED, percent=float(value))

    def _cmd_reset(self, args: dict) -> None:
        joint = args.get("joint")
        if joint is not None and joint not in self.names:
            raise Refused(f"reset: no joint {joint!r} (joints: {', '.join(self.names)})")
        self._need(State.FAULT, *(() if joint else (State.DONE,)), verb="reset")
        self._not_homing("reset")
        if self.state == State.DONE:
            self._goto(State.READY)
            return
        if not self._at_rest():
            raise Refused("the arm is still stopping along the path; reset once it is at rest")
        if joint is not None:  # that axis alone: fault reset and enable; the others are not touched
            self.faults = [f for f in self.faults if f.get("joint") != joint]
            self._requests.append((Request.FAULT_RESET, (joint,)))
            self._requests.append((Request.ENABLE, (joint,)))
            if self.faults:  # other faults remain: the job stays in fault
                return
            self._enable_since = self.t
            self._after_enable = State.STOPPED if self.in_path else State.READY
            self._goto(State.ENABLING)
            return
        self.faults = []
        self._requests.append((Request.FAULT_RESET, None))
        self._start_enabling(State.STOPPED if self.in_path else State.READY)

    # --- gun -------------------------------------------------------------------------------------------------
    def _gun(self, q: np.ndarray) -> None:
        if self.prepared is None or self.ts is None or self.state not in (*GUN_STATES, State.FAULT, State.RETRACTING):
            self._set_gun(False, 0.0)
            return
        r = self.ts.state
        gun = self.prepared.gun
        cmd = gun.command(r.s, r.sd, allowed=self.state in GUN_STATES)
        if self._reopen_s is not None:  # resuming a paused ring: the valve opens where it closed
            if cmd.on and hold_closed(self._reopen_s, r.s, r.sd, gun.d_on, self.period_s):
                cmd = cmd._replace(on=False, flux_l_min=0.0)
            elif cmd.on or r.s >= self._reopen_s:
                self._reopen_s = None
        was_on = self._gun_on
        self._set_gun(cmd.on, cmd.flux_l_min)
        if was_on and not cmd.on and cmd.low_flux and self.state == State.PAUSING:
            self._paint_stop.closed(self.t, r.s, gun.d_off)  # the pause closed the gun mid-ring
        else:
            self._paint_stop.follow(self.t, r.s)
        self.books.progress(self.prepared, r.s, self.state, self.speed, cmd)

    def _set_gun(self, on: bool, flux: float) -> None:
        if on != self._gun_on:
            self._event(EventKind.GUN, on=on, flux_l_min=round(flux, 6))
        self._gun_on, self._flux = on, flux
        self.books.gun(on, flux)

    # --- limits ------------------------------------------------------------------------------------------------
    def _monitor(self, q: np.ndarray) -> None:
        """The limit monitor's verdict on this setpoint, as a fault (position) and events (v/a/j)."""
        outside, ratio = self.monitor.check(q)
        if outside >= 0:
            self._fault("limit_guard", f"joint {self.names[outside]}: setpoint outside its position limits: held")
        if ratio is not None and self.monitor.over(ratio) and self.monitor.violations <= 10:
            self._event(EventKind.LIMIT, ratio=[round(float(x), 4) for x in ratio])

    # --- what others read --------------------------------------------------------------------------------------
    @property
    def rings_done(self) -> list[dict[str, Any]]:
        return self.books.rings_done

    @property
    def limit_violations(self) -> int:
        return self.monitor.violations

    @property
    def gun_on(self) -> bool:
        return self._gun_on

