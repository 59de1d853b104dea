"""Homing (CiA 402 mode 6), the job's part: which joints home, in which order, one at a time; each joint's
homing state for this run of the service; ``start`` refused until every joint is homed or absolute.

The service does the SDO part (:mod:`ductpaint.service.homing`: the drive's homing objects and mode, outside the
cycle) and steps the job through ``home`` commands (``_step``: begin, run, poll, failed, end); the job asks the
drives to home one joint (``Request.HOME``), watches their statusword (``Inputs.homing``) and times each joint
out on its own clock. A mixin of :class:`ductpaint.streamer.job.Job`: it uses the job's state, events and
requests.
"""

from __future__ import annotations

from typing import Any

from ductpaint.cell import CellConfig
from ductpaint.streamer.interface import EventKind, Inputs, Refused, Request, State


class Homing:
    """The homing half of the job (a mixin of ``Job``)."""

    def _init_homing(self, cell: CellConfig) -> None:
        # homing: per joint unhomed | homing | homed | absolute | failed, for this run of the service (a drive
        # that boots again forgets its reference: back to unhomed)
        # (a joint cell.yaml declares neither absolute nor with a homing block: "undeclared", never startable)
        self.homing = {j.name: "absolute" if j.absolute else "unhomed" if j.homing else "undeclared"
                       for j in cell.joints}
        self.homing_reason: dict[str, str] = {}
        self._home_queue: list[str] = []
        self._home_current: str | None = None
        self._home_since = 0.0
        self._home_busy = False  # from begin to end: the service still has drive modes to set back

    def _not_homing(self, verb: str) -> None:
        if self._home_busy:
            raise Refused(f"{verb} is not possible while a homing is under way or ending (the drives' modes are "
                          "being set back); try again once the job is idle")

    def _need_homed(self) -> None:
        undeclared = [n for n, st in self.homing.items() if st == "undeclared"]
        if undeclared:
            raise Refused(f"cell.yaml does not say how {', '.join(undeclared)} find their zero: give each "
                          "absolute: true (an absolute encoder) or a homing block (ductpaint check names them)")
        unhomed = [f"{n} ({st})" for n, st in self.homing.items() if st not in ("homed", "absolute")]
        if unhomed:
            raise Refused(f"not homed in this power cycle: {', '.join(unhomed)}; home them first "
                          "(ductpaint cmd home all)")

    def _cmd_home(self, args: dict) -> dict | None:
        step = args.get("_step")
        joint = args.get("joint")
        if step is None:
            self._need(State.IDLE, verb="home")
            raise Refused("home runs through the service, which sets the drives' homing mode by SDO: "
                          "ductpaint cmd home [JOINT|all]")
        if step == "begin":
            return self._home_begin(joint)
        if step == "end":
            self._home_busy = False
            failed = args.get("failed") or {}
            for j, why in failed.items():
                if j in self.homing:
                    self.homing[j], self.homing_reason[j] = "failed", str(why)
                    self._event(EventKind.HOMING, action="failed", joint=j, reason=str(why))
            if self.state == State.HOMING:
                self._goto(State.IDLE, "homing done")
            self._event(EventKind.HOMING, action="done", homing=dict(self.homing))  # what cmd home waits for
            return {"homing": dict(self.homing)}
        if step not in ("run", "poll", "failed") or joint not in self.homing:
            raise Refused(f"home: no step {step!r} for joint {joint!r}")
        if step == "poll":
            return {"homing": self.homing[joint], "reason": self.homing_reason.get(joint)}
        if self.state != State.HOMING or not self._home_queue or self._home_queue[0] != joint:
            raise Refused(f"home: {joint} is not the joint to home next (state {self.state})")
        if step == "failed":
            self._home_current = joint
            self._home_failed(str(args.get("reason") or "the service could not set the drive up for homing"))
            return None
        self._home_current, self._home_since = joint, self.t
        self.homing[joint] = "homing"
        self._requests.append((Request.HOME, (joint,)))
        self._event(EventKind.HOMING, action="start", joint=joint)
        return None

    def _home_begin(self, joint: Any) -> dict:
        """The joints a ``home`` names (one, or every joint with ``homing`` in the cell's order), checked."""
        self._need(State.IDLE, verb="home")
        if self._home_busy:
            raise Refused("home is not possible while the last homing is still ending; try again in a moment")
        if self.in_path:
            raise Refused("home is not possible with the arm on a plan's path in the duct; retract it first")
        order = list(self.cell.homing_order)
        if joint is None or joint == "all":
            if not order:
                raise Refused("home needs a joint with a homing block in cell.yaml: every encoder of this cell "
                              "is absolute")
            joints = order
        elif joint not in self.homing:
            raise Refused(f"home {joint}: no such joint (joints: {', '.join(self.names)}, or all)")
        elif joint not in order:
            raise Refused(f"home {joint}: no homing block in cell.yaml "
                          f"({'absolute: nothing to home' if self.homing[joint] == 'absolute' else 'undeclared'})")
        else:
            joints = [joint]
        for j in joints:
            self.homing[j] = "unhomed"
            self.homing_reason.pop(j, None)
        self._home_queue = list(joints)
        self._home_current = None
        self._home_busy = True
        self._event(EventKind.HOMING, action="begin", joints=list(joints))
        self._goto(State.HOMING, f"homing {', '.join(joints)}")
        return {"homing": {"joints": list(joints)}}

    def _home_watch(self, inp: Inputs) -> None:
        """The joint that homes: done, failed, or out of time (on the job's clock)."""
        joint = self._home_current
        if joint is None:
            return
        i = self.names.index(joint)
        status = inp.homing[i] if len(inp.homing) > i else ""
        timeout = self.cell.joints[i].homing.timeout_s
        if status == "homed":
            self.homing[joint] = "homed"
            self._home_queue.pop(0)
            self._home_current = None
            self._requests.append((Request.DISABLE, (joint,)))
            at = float(self.q_act[i]) if self.q_act is not None else None
            self._event(EventKind.HOMING, action="homed", joint=joint, position=at)
        elif status == "error":
            self._home_failed("the drive reports a homing error (statusword bit 13): check the method 0x6098 and "
                              "the speeds 0x6099")
        elif self.t - self._home_since > timeout:
            self._home_failed(f"not homed within {timeout:g} s (homing.timeout_s): halted")

    def _home_failed(self, reason: str, then: State | None = State.IDLE) -> None:
        """The joint that homes (or the next one) failed: it halts (quick stop), the others stay as they are, the
        homing ends (the service then sets the drive modes back and sends ``end``)."""
        joint = self._home_current or (self._home_queue[0] if self._home_queue else None)
        if joint is not None:
            self.homing[joint] = "failed"
            self.homing_reason[joint] = reason
            self._event(EventKind.HOMING, action="failed", joint=joint, reason=reason)
            if self._home_current is not None:
                self._requests.append((Request.QUICK_STOP, (joint,)))
        self._home_queue = []
        self._home_current = None
        if then is not None:
            self._goto(then, f"homing {joint} failed: {reason}")
