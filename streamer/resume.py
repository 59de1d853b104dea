"""Paint resumes where it stopped: where a pause closed the valve mid-ring, and how far to back up to reopen it
there at the ring's speed.

A pause brakes along the path and the flux follows the speed (film ∝ Q / V), so the film per length holds
until the flux falls below the gun's range; the gun then closes and the valve shuts ``valve_off_delay_s``
later, at a point of the path the job knows (:class:`PaintStop`). Resuming from rest, the gun could only
reopen once the speed brings the flux back into range, plus the valve's opening delay: millimetres further
on, at speed (issue 15: 2.4 mm of nozzle path at 69 mm/s). Instead the job backs up along the path, gun
closed, far enough that the run-up from rest is over before the nozzle is back at the close point
(:func:`backup_point`), and holds the gun closed until the valve, commanded one opening delay ahead, opens
there (:func:`hold_closed`).
"""

from __future__ import annotations

import math

from ductpaint.streamer.timescale import TimeScale

STEADY_S = 0.2  # [s of plan time] at the steady rate before the reopening point, to spare


class PaintStop:
    """Where the valve shut after the gun closed: the plan time of the path at the command time plus the
    valve's closing delay (the path is interpolated between cycles; the rest point if it stops first)."""

    def __init__(self) -> None:
        self.s: float | None = None  # plan time where the paint stopped, once known
        self._t_shut: float | None = None
        self._last: tuple[float, float] | None = None

    def clear(self) -> None:
        self.s, self._t_shut, self._last = None, None, None

    def closed(self, t: float, s: float, delay_s: float) -> None:
        """The gun was commanded closed at job time ``t`` with the path at ``s``."""
        self.s, self._t_shut, self._last = s, t + delay_s, (t, s)

    def follow(self, t: float, s: float) -> None:
        """One cycle later: the path is at ``s`` at job time ``t``."""
        if self._t_shut is None or self._last is None:
            return
        t0, s0 = self._last
        if t >= self._t_shut:
            self.s = s0 + (s - s0) * (self._t_shut - t0) / (t - t0) if t > t0 else s
            self._t_shut = None
        else:
            self.s, self._last = s, (t, s)


def run_up_s(rate: float, sdd_max: float, sddd_max: float) -> float:
    """Plan time covered by a jerk-limited run-up of ṡ from rest to ``rate`` (the 1-DOF Ruckig profile: jerk,
    constant s̈ if there is room, jerk down; symmetric, so its mean rate is half the final one)."""
    if rate <= 0.0:
        return 0.0
    if rate >= sdd_max * sdd_max / sddd_max:
        duration = rate / sdd_max + sdd_max / sddd_max
    else:
        duration = 2.0 * math.sqrt(rate / sddd_max)
    return 0.5 * rate * duration


def backup_point(ts: TimeScale, reopen_s: float, speed: float, lead_s: float, floor_s: float) -> float:
    """The plan time to back up to, at rest, so that the path runs at its steady rate by the time the gun must
    be commanded open for the valve to open at ``reopen_s``: the run-up (at the bounds there), ``lead_s`` of
    the valve's opening delay at that rate and STEADY_S to spare; never before ``floor_s`` (the end of the
    paint before, or the plan's start)."""
    rate = min(speed, ts.bounds.allowed(reopen_s)[0])
    back = reopen_s
    for _ in range(2):  # the bounds where the run-up starts: once more from the first estimate
        b = ts.bounds.bounds(back, rate)
        back = reopen_s - run_up_s(rate, b.sdd_max, b.sddd_max) - rate * (lead_s + STEADY_S)
    return max(back, floor_s, 0.0)


def hold_closed(reopen_s: float, s: float, sd: float, d_on: float, period_s: float) -> bool:
    """Keep the gun closed this cycle: the valve, commanded now, would open before the path is back at
    ``reopen_s`` (to the nearest cycle: the opening lands within half a cycle's travel of it)."""
    return s + sd * (d_on + 0.5 * period_s) < reopen_s


__all__ = ["STEADY_S", "PaintStop", "backup_point", "hold_closed", "run_up_s"]
