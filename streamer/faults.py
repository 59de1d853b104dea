"""The job's faults: a drive's, a limit's or its own; the fault state and the events that say what. A mixin of
:class:`ductpaint.streamer.job.Job`."""

from __future__ import annotations

import numpy as np

from ductpaint.streamer.interface import (
    PATH_STATES,
    EventKind,
    Inputs,
    Request,
    State,
)

# drive events that are reported, not faults (a garbage frame is counted and ignored by the drivers)
# "heartbeat": a lost heartbeat is back; "emcy_reset": a node's EMCY 0x0000 after its fault was reset
INFO_EVENTS = ("bad_frame", "heartbeat", "info", "warning", "emcy_reset")


class Faults:
    """A part of the job (a mixin of ``Job``)."""

    # --- faults --------------------------------------------------------------------------------------------
    def _fault(self, source: str, text: str, joint: str | None = None, node: int | None = None) -> None:
        key = (source, joint)
        if any((f["source"], f.get("joint")) == key for f in self.faults):
            return
        f = {"source": source, "text": text, **({"joint": joint} if joint else {}),
             **({"node": node} if node is not None else {})}
        self.faults.append(f)
        self._event(EventKind.FAULT, **f)
        if self.state == State.FAULT:
            if joint is not None and joint in self.names:
                self._requests.append((Request.QUICK_STOP, (joint,)))
            return
        if self._gun_on:  # at once: before anything else this cycle
            self._event(EventKind.GUN, on=False, flux_l_min=0.0, reason="fault")
        self._gun_on, self._flux = False, 0.0
        # quick stop is for axes: a fault of the gun node ("gun") closes the gun by the gun output (above) and
        # stops the axes along the path (below); asking the drivers to quick-stop "gun" fails the cycle's write
        if joint is not None and joint in self.names:
            self._requests.append((Request.QUICK_STOP, (joint,)))
        elif source == "bus":
            self._requests.append((Request.QUICK_STOP, None))
        if self.state == State.HOMING:
            self._home_failed(f"fault: {text}", then=None)
        if self.state == State.JOGGING:  # the jog's motion hands over to the brake of a free move
            self.free.start(self.jog.q, self.jog.v, self.jog.a, None)
        elif self.state == State.APPROACH or (self.state == State.STOPPING and not self.free.finished):
            self.free.start(self.free.q, self.free.v, self.free.a, None)
        elif self.ts is not None and self.state in PATH_STATES:
            self.ts.set_rate(0.0)
        self._goto(State.FAULT, text)

    def _check_faults(self, inp: Inputs, fe_abs: np.ndarray | None) -> None:
        for ev in inp.drive_events:
            kind = str(getattr(ev, "kind", "fault"))
            joint = getattr(ev, "joint", None)
            if kind == "bootup" and self.homing.get(joint) == "homed":  # the drive reset: its reference is gone
                self.homing[joint] = "unhomed"
            if kind in INFO_EVENTS:
                self._event(EventKind.DRIVE, event=kind, text=str(getattr(ev, "text", "")),
                            joint=getattr(ev, "joint", None), node=getattr(ev, "node", None))
                continue
            self._fault(kind, str(getattr(ev, "text", kind)), getattr(ev, "joint", None),
                        getattr(ev, "node", None))
        if inp.cycle_fault:
            self._fault("bus" if inp.cycle_fault.startswith("bus error") else "cycle", inp.cycle_fault)
        # while enabling after a reset the drives need a few cycles to leave fault: the enable timeout judges that
        if inp.faulted and self.state not in (State.IDLE, State.FAULT, State.ENABLING):
            self._fault("drive", "a drive reports a fault (statusword)")
        if self.state in (State.APPROACH, *PATH_STATES, State.PAUSED, State.STOPPED, State.READY, State.DONE,
                          State.JOGGING):
            over = (np.abs(self.fe) if fe_abs is None else fe_abs) > self.fe_window
            for i in np.flatnonzero(over) if over.any() else ():
                self._fault("following_error", f"joint {self.names[i]}: following error {self.fe[i]:.4g} "
                            f"exceeds its window {self.fe_window[i]:g}", self.names[i])
            if self.state not in (State.READY, State.DONE) and not inp.enabled and not inp.faulted and not self.faults:
                self._fault("drive", "the drives left operation enabled")
