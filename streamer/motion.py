"""The job's motion: the path parameter advanced by the time scale, the setpoint each cycle (path, free move,
jog or hold), the path's segment transitions. A mixin of :class:`ductpaint.streamer.job.Job`."""

from __future__ import annotations

import numpy as np

from ductpaint.streamer.interface import (
    PATH_STATES,
    EventKind,
    Inputs,
    Refused,
    Request,
    State,
)
from ductpaint.streamer.jog import (
    NOZZLE_JOG_M_S,
    NOZZLE_UPDATE_CYCLES,
)

ENABLE_TIMEOUT_S = 5.0
ON_PATH_TOL = 1e-4  # [m|rad] the arm counts as on the path at s within this of q(s)


class Motion:
    """A part of the job (a mixin of ``Job``)."""

    # --- motion ------------------------------------------------------------------------------------------
    def _at_rest(self) -> bool:
        if self.state == State.FAULT and not self.free.finished:
            return False
        return self.ts is None or self.ts.at_rest

    def _advance(self, inp: Inputs) -> None:
        st = self.state
        if st == State.ENABLING:
            if inp.enabled and not inp.faulted:
                if self._after_enable == State.STOPPED and self._off_path():
                    assert self.prepared is not None and self.ts is not None
                    target = self.prepared.traj.position(self.ts.state.s)
                    try:
                        self._approach(target, State.STOPPED)
                    except Refused as exc:
                        self._fault("limit_guard", f"moving back onto the path: {exc}")
                        return
                    self._event(EventKind.REJOIN, reason="an axis left the path while stopped: moving back onto it")
                elif self._after_enable == State.JOGGING:
                    self._begin_jog()
                else:
                    self._goto(self._after_enable)
            elif self._after_enable == State.JOGGING and self.t > self._jog_until:
                self._requests.append((Request.DISABLE, None))  # the jog was let go before the drives were on
                self._goto(State.IDLE, "jog released while enabling")
            elif self.t - self._enable_since > ENABLE_TIMEOUT_S:
                self._fault("enable", f"the drives did not reach operation enabled within {ENABLE_TIMEOUT_S:g} s")
        elif st == State.HOMING:
            self._home_watch(inp)
        elif st == State.APPROACH and self.free.finished:
            if self._after_approach == State.RUNNING:
                assert self.ts is not None
                self.in_path = True
                self.ts.reset(0.0)
                self.ts.set_rate(self.speed)
                self._goto(State.RUNNING)
            else:
                self._goto(self._after_approach)

    def _off_path(self) -> bool:
        if self.q_act is None or self.prepared is None or self.ts is None:
            return False
        q = self.prepared.traj.position(self.ts.state.s)
        return bool(np.max(np.abs(self.q_act - q)) > ON_PATH_TOL * 10)

    def _setpoint(self) -> np.ndarray:
        st = self.state
        free_active = st == State.APPROACH or (st in (State.STOPPING, State.FAULT) and not self.free.finished)
        if st == State.JOGGING:
            want = np.zeros(len(self.names))
            if self.t <= self._jog_until:
                want = self._jog_want
                if self._jog_axis is not None and self._nozzle is not None and self._jog_cmd is not None:
                    # the Jacobian's solve costs ~0.1 ms on a loaded machine: every NOZZLE_UPDATE_CYCLES (the
                    # nozzle moves 4 mm at 0.1 m/s between them; Ruckig blends the joint velocities)
                    if self._nozzle_k % NOZZLE_UPDATE_CYCLES == 0 or self._nozzle_for != self._jog_cmd:
                        _, direction, pct = self._jog_cmd
                        self._jog_want = self._nozzle.velocities(self.q_cmd, self._jog_axis, direction,
                                                                 pct / 100 * NOZZLE_JOG_M_S)
                        self._nozzle_for = self._jog_cmd
                    self._nozzle_k += 1
                    want = self._jog_want
            self.q_cmd = self.jog.step(want, together=self._jog_axis is not None)
            if self.t > self._jog_until and self.jog.at_rest:
                self._jog_cmd = None
                self._event(EventKind.JOG, action="stopped", joint=None)
                self._goto(State.READY, "jog released: no jog command for 0.2 s, at rest")
            return self.q_cmd
        if st in (State.IDLE, State.ENABLING, State.HOMING):  # homing: the drive runs its own motion
            if self.q_act is not None:
                self.q_cmd = self.q_act.copy()
            self.monitor.restart()
            return self.q_cmd
        if free_active:
            self.q_cmd = self.free.step()
            if st == State.STOPPING and self.free.finished:
                self._goto(self._after_approach)
            return self.q_cmd
        ts = self.ts
        if ts is None or not (st in PATH_STATES or st == State.FAULT):
            return self.q_cmd
        if st == State.FAULT and ts.at_rest:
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
        if st == State.RUNNING and r.s >= ts.end_s:
            self.books.progress(self.prepared, r.s, self.state, self.speed)
            self.in_path = False
            self._event(EventKind.JOB, action=State.DONE, plan=self.prepared.plan.name)
            self._goto(State.DONE, "end of plan")
        elif st in (State.PAUSING, State.STOPPING) and ts.at_rest:
            self._goto(State.PAUSED if st == State.PAUSING else State.STOPPED)
            if st == State.PAUSING and self._resume_on_rest:
                self._resume_on_rest = False
                self._back_up_to_reopen()
        elif st == State.RESUMING and abs(r.sd - ts.want) < 1e-9 and abs(r.sdd) < 1e-9:
            self._goto(State.RUNNING)
        elif st == State.REWINDING and ts.at_rest and ts.goal is not None and abs(r.s - ts.goal) < 1e-9:
            self.interrupted = None
            ts.set_rate(self.speed)
            self._goto(State.RESUMING, f"painting on from ring {self._rewind_ring}")
        elif st == State.RETRACTING and ts.at_rest and ts.goal is not None and abs(r.s - ts.goal) < 1e-9:
            self.in_path = False
            self.interrupted = None
            self._event(EventKind.JOB, action="retracted", plan=self.prepared.plan.name)
            self._goto(State.DONE, "retracted to the duct entry")
