"""The job's hold-to-run jog: the ``jog`` command (joint or nozzle axis, deadman, reduced speed) and its start. A
mixin of :class:`ductpaint.streamer.job.Job`; the motion itself is :mod:`ductpaint.streamer.jog`."""

from __future__ import annotations

from typing import Any

import numpy as np

from ductpaint.streamer.interface import (
    JOG_STATES,
    EventKind,
    Refused,
    State,
)
from ductpaint.streamer.jog import (
    HOLD_S,
    NOZZLE_AXES,
    NOZZLE_JOG_M_S,
)


class JobJog:
    """A part of the job (a mixin of ``Job``)."""

    # --- jog ---------------------------------------------------------------------------------------------------
    def _cmd_jog(self, args: dict) -> dict:
        joint, direction, pct = args.get("joint"), args.get("direction"), args.get("speed_percent", 100)
        jogging = self.state == State.JOGGING or (self.state == State.ENABLING
                                                  and self._after_enable == State.JOGGING)
        if not jogging and self.state not in JOG_STATES:
            raise Refused(f"jog is not possible in state {self.state} (possible in: {', '.join(JOG_STATES)})")
        axis = args.get("axis")
        if (joint is None) == (axis is None) or (joint is not None and joint not in self.names) or (
                axis is not None and axis not in NOZZLE_AXES):
            raise Refused(f"jog needs {{\"joint\" or \"axis\", \"direction\": 1 | -1, \"speed_percent\"}}: "
                          f"joint one of {', '.join(self.names)}, or axis one of {', '.join(NOZZLE_AXES)}; got "
                          f"joint {joint!r}, axis {axis!r}")
        if direction not in (1, -1) or isinstance(direction, bool):
            raise Refused(f"jog direction must be 1 or -1, got {direction!r}")
        if isinstance(pct, bool) or not isinstance(pct, (int, float)) or not 0 < pct <= 100:
            raise Refused(f"jog speed_percent must be a number in (0, 100], got {pct!r}")
        self._not_homing("jog")
        if self._jog_caps is None or self._nozzle is None:
            raise Refused(self._jog_refusal)
        reply: dict[str, Any] = {"direction": int(direction), "speed_percent": float(pct)}
        if joint is not None:
            i = self.names.index(joint)
            q = self.q_cmd[i]
            j = self.cell.joints[i]
            if (direction > 0 and q >= j.position_max - 1e-6) or (direction < 0 and q <= j.position_min + 1e-6):
                raise Refused(f"jog {joint}: at its {'upper' if direction > 0 else 'lower'} limit "
                              f"{j.position_max if direction > 0 else j.position_min:g} {j.unit}: jog the other way")
            self._jog_want = np.zeros(len(self.names))
            self._jog_want[i] = direction * pct / 100.0 * self._jog_caps[i]
            reply |= {"joint": joint, "velocity": float(self._jog_want[i]), "position_min": j.position_min,
                      "position_max": j.position_max}
        else:
            reply |= {"axis": axis, "speed_m_s": pct / 100.0 * NOZZLE_JOG_M_S}
        cmd = (joint or axis, int(direction), float(pct))
        if axis is not None and cmd != self._jog_cmd:
            self._nozzle_for = None  # its joint velocities are made in the next cycle
        self._jog_refused = ""
        if cmd != self._jog_cmd:
            self._event(EventKind.JOG, action="jog", **({"joint": joint} if joint else {"axis": axis}),
                        direction=int(direction), speed_percent=float(pct))
        self._jog_cmd = cmd
        self._jog_axis = axis
        self._jog_until = self.t + HOLD_S
        if self.state == State.IDLE:
            self._start_enabling(State.JOGGING)
        elif self.state in (State.READY, State.STOPPED):
            if self.state == State.STOPPED and self.in_path:
                self.in_path = False
                self.interrupted = None
                self._event(EventKind.JOB, action="ended", reason="jog: the arm leaves the plan's path")
            self._begin_jog()
        return {"jog": reply}

    def _begin_jog(self) -> None:
        self.jog.start(self.q_cmd)
        self.monitor.at_rest(self.q_cmd, 3)
        self._goto(State.JOGGING, "hold-to-run jog")
