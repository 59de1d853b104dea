"""Sweep speeds along a ring (paper 2.3, eqs. 16–21).

With constant flux Q and standoff, the mean film under a stroke is H̄ = Q ζ η / (W V) (eq. 17): only the
transfer efficiency η and the speed V change it. Keeping H̄ equal on two surfaces A and B gives
η_A / V_A = η_B / V_B (eq. 19), so with β = η_B / η_A (eq. 20) V_B = β V_A (eq. 21). Taking A as the plane
(the base speed V0 measured on a flat panel) and B the wall at each ring sample:

    V = β(κ) · V0,   β(κ) = η(κ) / η(0),   κ the peripheral wall curvature at the spray centre

For the ``normal-speed`` ring method the speed is also divided by the local wall-pitch ratio (rings farther
apart on the outer wall of a bend: go slower there). Speeds are clamped to [V_min, V_max] (paint sag,
gun vibration) with a warning naming the ring and the angles where it happened: a clamped ring paints
thicker (below V_min) or thinner (above V_max) than designed there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ductpaint.plans.duct import Duct
from ductpaint.plans.process import Process
from ductpaint.plans.rings import RingPath


@dataclass(frozen=True)
class RingSpeeds:
    """Planned spray-centre speeds along one ring and the resulting times."""

    speed_m_s: np.ndarray  # (M+1,) spray-centre speed on the wall at each sample
    beta: np.ndarray  # (M+1,) β = η / η0 at each sample
    curvature_per_m: np.ndarray  # (M+1,) peripheral wall curvature at each sample
    t: np.ndarray  # (M+1,) time from the ring's start [s]
    clamped: int  # how many samples hit V_min or V_max
    warning: str | None

    @property
    def duration_s(self) -> float:
        return float(self.t[-1])


def ring_speeds(duct: Duct, path: RingPath, process: Process, ring: int,
                pitch_ratio: np.ndarray | None = None) -> RingSpeeds:
    """V = β(κ) · V0 (÷ the pitch ratio if given) along ``path``, clamped, integrated to sample times."""
    kappa = duct.wall_curvature(path.s, path.theta_unwrapped)
    beta = process.beta(kappa)
    v = beta * process.base_speed_m_s
    if pitch_ratio is not None:
        v = v / pitch_ratio
    lo, hi = process.speed_min_m_s, process.speed_max_m_s
    bad = (v < lo) | (v > hi)
    warning = None
    if bad.any():
        th = np.degrees(np.mod(path.theta_unwrapped[bad], 2 * math.pi))
        warning = (f"ring {ring}: sweep speed clamped to [{lo:g}, {hi:g}] m/s on {int(bad.sum())} of "
                   f"{v.size} samples (wanted {v.min():.4f}..{v.max():.4f} m/s, "
                   f"θ {th.min():.0f}°..{th.max():.0f}°): the film there will be off design; check the "
                   "efficiency table and the speed limits")
        v = np.clip(v, lo, hi)
    dt = np.diff(path.arc) / (0.5 * (v[1:] + v[:-1]))
    t = np.concatenate([[0.0], np.cumsum(dt)])
    return RingSpeeds(v, beta, kappa, t, int(bad.sum()), warning)


def axis_rate_factor(path: RingPath, speed_m_s: np.ndarray, process: Process, ring: int
                     ) -> tuple[float, str | None]:
    """The factor k ≤ 1 by which a whole ring is slowed (its flux too, so the film Q/V is unchanged) to keep
    the spray axis's turning rate V · |dN/dℓ| within ``process.axis_rate_max_rad_s`` (tight corners make the
    gun turn fast while the spray centre hardly slows). None of the limit: 1. Never below V_min."""
    limit = process.axis_rate_max_rad_s
    if limit is None:
        return 1.0, None
    turn = np.linalg.norm(np.diff(path.normal, axis=0), axis=1) / np.maximum(np.diff(path.arc), 1e-12)
    rate = float(np.max(0.5 * (speed_m_s[1:] + speed_m_s[:-1]) * turn))
    if rate <= limit:
        return 1.0, None
    k = limit / rate
    floor = process.speed_min_m_s / float(speed_m_s.min())
    if k < floor:
        return floor, (f"ring {ring}: slowed only to V_min ({process.speed_min_m_s:g} m/s): the spray axis still "
                       f"turns at {rate * floor:.3f} rad/s, above axis_rate_max_rad_s = {limit:g}")
    return k, None
