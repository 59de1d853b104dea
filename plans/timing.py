"""Time laws and the C2 joint spline (paper Step 7, with the cell's velocity, acceleration and jerk limits).

Rings keep the task plan's times (the planned spray-centre speeds). Everything the gun does not paint is
time-scaled to the joint limits:

- gun-off moves (entry, transitions, exit) run rest to rest along their joint path q(u), u ∈ [0, 1], with
  the septic law u = P(τ), τ = t/T, P(τ) = 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷ (velocity, acceleration and jerk zero
  at both ends). Because q̇ = q_u u̇, q̈ = q_uu u̇² + q_u ü, q⃛ = q_uuu u̇³ + 3 q_uu u̇ ü + q_u u⃛, the peaks
  scale exactly as 1/T, 1/T², 1/T³: one evaluation at T = 1 gives the shortest T within every limit.
- run-ups and run-outs (the gun off, along the ring's own curve before and after it) bring the spray
  centre from rest to the ring's speed V and back: distance d(τ) = V T (2.5τ⁴ − 3τ⁵ + τ⁶), whose speed
  V(10τ³ − 15τ⁴ + 6τ⁵) has zero acceleration and jerk at both ends, so the ring starts at speed V and
  steady.

:func:`c2_spline` fits one C2 cubic spline through all knots (scipy's ``CubicSpline``, zero velocity at both
ends of the plan) and returns the knots with its exact first derivatives: the plan file's cubic Hermite spline
through (t, q, qd) is then that same C2 spline.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline


def septic(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """P(τ) and its first three derivatives, τ clipped to [0, 1]."""
    x = np.clip(tau, 0.0, 1.0)
    p = x**4 * (35 - 84 * x + 70 * x * x - 20 * x**3)
    d1 = 140 * x**3 * (1 - x) ** 3
    d2 = 420 * x**2 * (1 - x) ** 2 * (1 - 2 * x)
    d3 = 840 * x * (1 - x) * (1 - 5 * x + 5 * x * x)
    return p, d1, d2, d3



def path_spline(u: np.ndarray, Q: np.ndarray) -> CubicSpline:
    """C2 spline q(u) through joint samples Q (N, n) at increasing parameters u (not-a-knot ends)."""
    if len(u) < 4:  # too few for not-a-knot: a natural spline through them
        return CubicSpline(u, Q, axis=0, bc_type="natural")
    return CubicSpline(u, Q, axis=0)


def rest_to_rest_duration(qu: CubicSpline, vmax: np.ndarray, amax: np.ndarray, jmax: np.ndarray,
                          samples: int = 2000) -> tuple[float, int, str]:
    """Shortest T of the septic law along q(u) within the limits, the joint and the limit that set it."""
    tau = np.linspace(0.0, 1.0, samples)
    u, d1, d2, d3 = septic(tau)
    q1, q2, q3 = qu(u, 1), qu(u, 2), qu(u, 3)
    v = np.abs(q1 * d1[:, None]).max(axis=0)
    a = np.abs(q2 * (d1 * d1)[:, None] + q1 * d2[:, None]).max(axis=0)
    j = np.abs(q3 * (d1**3)[:, None] + 3 * q2 * (d1 * d2)[:, None] + q1 * d3[:, None]).max(axis=0)
    cand = np.stack([v / vmax, np.sqrt(a / amax), np.cbrt(j / jmax)])  # (3, n): T needed per limit
    k = np.unravel_index(int(np.argmax(cand)), cand.shape)
    return float(cand[k]), int(k[1]), ("velocity", "acceleration", "jerk")[int(k[0])]


def runup_distance(tau: np.ndarray) -> np.ndarray:
    """Share of a run-up's distance covered at τ = t/T: 2(2.5τ⁴ − 3τ⁵ + τ⁶) (0 → 1, speed 0 → V)."""
    x = np.clip(tau, 0.0, 1.0)
    return 2.0 * x**4 * (2.5 - 3.0 * x + x * x)



def c2_spline(t: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Knot velocities of the C2 cubic spline through (t, Q) that starts and ends at rest."""
    cs = CubicSpline(t, Q, axis=0, bc_type=((1, np.zeros(Q.shape[1])), (1, np.zeros(Q.shape[1]))))
    return Q.copy(), cs(t, 1)
