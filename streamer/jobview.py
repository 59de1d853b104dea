"""What the job shows others: its segment, the sample the cycle hands over, the status snapshot and the summary.
A mixin of :class:`ductpaint.streamer.job.Job`."""

from __future__ import annotations

from typing import Any

from ductpaint.streamer.accounting import GUN_STATES
from ductpaint.streamer.interface import (
    State,
)
from ductpaint.streamer.snapshot import Sample, segment_of, state_dict


class JobView:
    """A part of the job (a mixin of ``Job``)."""

    # --- the snapshot --------------------------------------------------------------------------------------------
    def segment(self) -> dict[str, Any] | None:
        return segment_of(self.prepared, self.ts.state.s if self.ts else None)

    def sample(self) -> Sample:
        """What the state snapshot says, taken in a microsecond or two (copies of the arrays, references to
        data that does not change): the cycle hands this over and the I/O thread makes the dict of it."""
        ts = self.ts
        r = ts.state if ts else None
        limited = None
        if ts is not None and ts.limited is not None and self.state in (State.RUNNING, State.RESUMING):
            limited = (*ts.limited, ts.want)
        return Sample(self.t, self.state, self.prepared, r.s if r else None, r.sd if r else None, self.speed,
                      self.q_cmd.copy(), self.q_act.copy() if self.q_act is not None else None, self.fe.copy(),
                      self.fe_max_job, self._gun_on, self._flux, len(self.books.rings_done), tuple(self.faults),
                      self.interrupted, self.names, limited,
                      self._at_rest() and self.free.finished and (self.state != State.JOGGING or self.jog.at_rest),
                      tuple(self.homing.values()),
                      None if self._jog_cmd is None or self.state != State.JOGGING else self._jog_cmd)

    def snapshot(self) -> dict[str, Any]:
        """The state as plain JSON-able data (the …/state payload, without the cycle figures)."""
        return state_dict(self.sample())

    def summary(self) -> dict[str, Any]:
        plan = self.prepared.plan if self.prepared else None
        return {
            "state": self.state,
            "plan": plan.name if plan else None,
            "plan_time_s": self.ts.state.s if self.ts else None,
            "rings_painted": sum(1 for d in self.books.rings_done if d["complete"]),
            # a ring the job ended in (a stop mid-ring) is as incomplete as one a pause interrupted
            "rings_incomplete": sum(1 for d in self.books.rings_done if not d["complete"])
            + (1 if self.books.in_ring and self.state not in GUN_STATES else 0),
            "rings_planned": len(plan.rings) if plan else 0,
            "gun_on_s": self.books.gun_on_s,
            "paint_l": self.books.paint_l,
            "following_error_max": self.fe_max_job,
            "following_error_max_joint": self.fe_max_joint,
            "limit_violations": self.monitor.violations,
            "peak_over_limit": {"velocity": float(self.monitor.peak_ratio[0]),
                                "acceleration": float(self.monitor.peak_ratio[1]),
                                "jerk": float(self.monitor.peak_ratio[2])},
            "faults": list(self.faults),
        }
