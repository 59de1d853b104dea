"""Gun timing: valve commands issued ahead by the valve delays, flux following the nozzle speed.

A plan's gun events say when paint must start and stop, in plan time. The valve opens ``valve_on_delay_s``
after the command and closes ``valve_off_delay_s`` after it, so the command goes out when the path will
reach the event one delay later: at rate ṡ the nozzle covers ṡ·d of plan time in d seconds, so the gun is
commanded on while ``a ≤ s + ṡ·d_on`` and ``s + ṡ·d_off < b`` for a planned interval [a, b].

Film thickness ∝ Q / V (DESIGN.md §3): when the executed nozzle speed is ṡ times the planned one, the flux
follows, Q = ṡ·Q_plan. Above the gun's range it is held at the top (the film gets thinner there, and the
ring is marked); below the range the gun closes and the ring is marked incomplete.
"""

from __future__ import annotations

import bisect
from typing import NamedTuple

from ductpaint.cell import GunConfig
from ductpaint.plans.planfile import Plan


class GunCommand(NamedTuple):  # built every cycle: a tuple costs a fifth of a frozen dataclass
    on: bool
    flux_l_min: float
    ring: int | None  # the planned interval's ring, when one is active
    planned_on: bool  # the plan wants paint coming out now (for marking rings incomplete)
    low_flux: bool  # planned on but the follow-the-speed flux is below the gun's range: closed
    clipped: bool  # flux held at the top of the range


class GunTiming:
    def __init__(self, plan: Plan, gun: GunConfig) -> None:
        ev = plan.gun_events
        self.starts = [a.t for a in ev[::2]]
        self.ends = [b.t for b in ev[1::2]]
        self.flux = [a.flux_l_min for a in ev[::2]]
        self.rings = [a.ring for a in ev[::2]]
        self.d_on = gun.valve_on_delay_s
        self.d_off = gun.valve_off_delay_s
        self.flux_min = gun.flux_min_l_min
        self.flux_max = gun.flux_max_l_min

    def _interval(self, s: float) -> int:
        i = bisect.bisect_right(self.starts, s) - 1
        return i if i >= 0 and s < self.ends[i] else -1

    def command(self, s: float, sd: float, allowed: bool) -> GunCommand:
        """The gun output for path state (s, ṡ); ``allowed`` False (retract, fault, free moves) closes it."""
        now = self._interval(s)
        planned_on = now >= 0
        ring = self.rings[now] if planned_on else None
        if not allowed or sd <= 0.0:
            return GunCommand(False, 0.0, ring, planned_on, planned_on and allowed, False)
        i = bisect.bisect_right(self.starts, s + sd * self.d_on) - 1
        on = i >= 0 and s + sd * self.d_off < self.ends[i]
        if not on:
            return GunCommand(False, 0.0, ring, planned_on, False, False)
        flux = self.flux[i] * sd
        if flux < self.flux_min:
            return GunCommand(False, 0.0, self.rings[i], planned_on, True, False)
        clipped = flux > self.flux_max
        return GunCommand(True, min(flux, self.flux_max), self.rings[i], planned_on, False, clipped)
