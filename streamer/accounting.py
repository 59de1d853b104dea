"""What the job painted: rings started, completed and incomplete as the path moves forward, gun-on time and
paint used. The job's state machine decides; this keeps the books and says what it saw as events."""

from __future__ import annotations

import bisect
from collections.abc import Callable
from typing import Any

from ductpaint.streamer.gun import GunCommand
from ductpaint.streamer.interface import EventKind, State
from ductpaint.streamer.prepared import PreparedPlan

GUN_STATES = (State.RUNNING, State.PAUSING, State.RESUMING, State.STOPPING)


class Accounting:
    def __init__(self, period_s: float, event: Callable[..., None]) -> None:
        self.period_s = period_s
        self._event = event
        self.rings_done: list[dict[str, Any]] = []
        self.gun_on_s = 0.0
        self.paint_l = 0.0
        self._ring_idx = -1  # index into plan.rings of the ring being painted
        self._ring_ok = True
        self._ring_reason: str | None = None

    def clear(self) -> None:
        """A new job."""
        self.rings_done = []
        self.gun_on_s = self.paint_l = 0.0
        self._ring_idx = -1

    @property
    def in_ring(self) -> bool:
        """A ring under way (started, not yet done)."""
        return self._ring_idx >= 0

    def forget_current(self) -> None:
        """No ring under way (a job restored or rewound: the next ring start is counted afresh)."""
        self._ring_idx = -1

    def gun(self, on: bool, flux_l_min: float) -> None:
        """One cycle of gun output."""
        if on:
            self.gun_on_s += self.period_s
            self.paint_l += flux_l_min * self.period_s / 60.0

    def progress(self, prepared: PreparedPlan, s: float, state: State, speed: float,
                 cmd: GunCommand | None = None) -> None:
        """Mark rings started, completed and incomplete at plan time ``s``."""
        rings = prepared.rings
        if self._ring_idx >= 0:
            ring = rings[self._ring_idx]
            interrupted = cmd is not None and (cmd.low_flux or (cmd.planned_on and state not in GUN_STATES))
            if interrupted and self._ring_ok and state != State.RETRACTING:
                self._ring_ok = False
                self._ring_reason = ("gun closed: flux below the gun's range at this speed" if cmd.low_flux
                                     else f"gun closed in state {state}")
                self._event(EventKind.RING_INCOMPLETE, ring=ring.ring, reason=self._ring_reason)
            if s >= ring.t_end and state != State.RETRACTING:
                entry = {"ring": ring.ring, "pass": ring.pass_, "t_start": ring.t_start, "t_end": ring.t_end,
                         "complete": self._ring_ok, "reason": self._ring_reason, "speed": speed}
                self.rings_done.append(entry)
                self._event(EventKind.RING_DONE, **entry)
                self._ring_idx = -1
        if self._ring_idx < 0 and state in GUN_STATES:
            k = bisect.bisect_right(prepared.ring_starts, s) - 1
            if k >= 0 and s < rings[k].t_end and all(d["ring"] != rings[k].ring for d in self.rings_done):
                self._ring_idx = k
                self._ring_ok, self._ring_reason = True, None
                self._event(EventKind.RING_START, ring=rings[k].ring, pass_=rings[k].pass_)
