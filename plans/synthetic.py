"""Small generated plans (smooth joint sines with rings and gun events) for testing drivers and streamer.

Each joint moves as q_i(t) = c_i + A_i w(t) sin(ω_i t), with w a C2 window (quintic smoothstep ramps of length
r at both ends) so that the plan starts and ends at rest. With |w'| ≤ 15/(8r), |w''| ≤ 10√3/(3r²) and
|w'''| ≤ 60/r³, the Leibniz rule bounds velocity, acceleration and jerk by A times a sum of those terms; A is
chosen so each stays below ``fraction`` of its limit, whatever the duration. Rings are evenly spaced windows
with the gun on.
"""

from __future__ import annotations

import numpy as np

from ductpaint.cell import CellConfig
from ductpaint.plans.planfile import GunEvent, JointSpec, Plan, Segment


def _window(t: np.ndarray, duration: float, ramp: float) -> tuple[np.ndarray, np.ndarray]:
    """A C2 window (0 → 1 → 0) and its time derivative: smoothstep ramps of length ``ramp`` at both ends."""

    def smooth(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.clip(x, 0.0, 1.0)
        return x**3 * (10 - 15 * x + 6 * x * x), 30 * x * x * (1 - x) ** 2

    up, dup = smooth(t / ramp)
    down, ddown = smooth((duration - t) / ramp)
    return up * down, dup / ramp * down - up * ddown / ramp


def synthetic_plan(
    cell: CellConfig,
    duration_s: float = 60.0,
    rate_hz: float = 100.0,
    rings: int = 4,
    fraction: float = 0.3,
    flux_l_min: float | None = None,
    name: str = "synthetic",
) -> Plan:
    """A plan for ``cell``'s joints: every joint oscillates around the middle of its range."""
    n = len(cell.joints)
    samples = round(duration_s * rate_hz) + 1
    t = np.linspace(0.0, duration_s, samples)
    ramp = min(5.0, duration_s / 4)
    win, dwin = _window(t, duration_s, ramp)
    q = np.empty((samples, n))
    qd = np.empty((samples, n))
    for i, j in enumerate(cell.joints):
        period = 6.0 + 1.7 * i
        w = 2 * np.pi / period
        w1, w2, w3 = 15 / (8 * ramp), 10 * np.sqrt(3) / (3 * ramp**2), 60 / ramp**3
        v_per_amp = w + w1
        a_per_amp = w**2 + 2 * w * w1 + w2
        j_per_amp = w**3 + 3 * w**2 * w1 + 3 * w * w2 + w3
        amp = fraction * min(j.velocity_max / v_per_amp, j.acceleration_max / a_per_amp, j.jerk_max / j_per_amp)
        amp = min(amp, 0.25 * (j.position_max - j.position_min))
        centre = 0.5 * (j.position_min + j.position_max)
        s, ds = np.sin(w * t), w * np.cos(w * t)
        q[:, i] = centre + amp * win * s
        qd[:, i] = amp * (dwin * s + win * ds)
    flux = flux_l_min if flux_l_min is not None else 0.5 * (cell.gun.flux_min_l_min + cell.gun.flux_max_l_min)
    segments: list[Segment] = []
    events: list[GunEvent] = []
    body0, body1 = ramp, duration_s - ramp
    slot = (body1 - body0) / max(rings, 1)
    segments.append(Segment("entry", 0.0, body0))
    for r in range(rings):
        a = body0 + r * slot
        ring0, ring1 = a + 0.1 * slot, a + 0.9 * slot
        if ring0 > a:
            segments.append(Segment("transition", a, ring0))
        segments.append(Segment("ring", ring0, ring1, "A" if r % 2 == 0 else "B", r, 0.125))
        segments.append(Segment("transition", ring1, a + slot))
        events += [GunEvent(ring0, True, flux, r), GunEvent(ring1, False, 0.0, r)]
    segments.append(Segment("exit", body1, duration_s))
    return Plan(
        name=name,
        joints=JointSpec.from_cell(cell),
        t=t,
        q=q,
        qd=qd,
        segments=tuple(segments),
        gun_events=tuple(events),
        made_by={"planner": "ductpaint.plans.synthetic", "parameters": {"duration_s": duration_s, "rate_hz": rate_hz,
                                                              "rings": rings, "fraction": fraction}},
        figures={},
    )
