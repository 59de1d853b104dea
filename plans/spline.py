"""The plan's spline: piecewise cubic Hermite through (t, q, qd), its coefficients and its peaks per interval.

On [t_k, t_k+1] with h = t_k+1 − t_k the polynomial is q(t) = c0 + c1 x + c2 x² + c3 x³ (x = t − t_k) with
c0 = q_k, c1 = qd_k, c2 = (3Δq/h − 2qd_k − qd_k+1)/h, c3 = (qd_k + qd_k+1 − 2Δq/h)/h². One home for it: the plan
file samples it (:class:`ductpaint.plans.planfile.Trajectory`), the planner checks its limits on it and the
streamer's path bounds (``streamer/timescale.py``) are built from its peaks.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Coefficients(NamedTuple):
    """c0..c3, each (N−1, n): one row per knot interval."""

    c0: np.ndarray
    c1: np.ndarray
    c2: np.ndarray
    c3: np.ndarray


class IntervalPeaks(NamedTuple):
    """Per knot interval and joint, the largest |velocity|, |acceleration| and |jerk| (each (N−1, n)), and
    where in the interval the velocity peaks (x from t_k, [s])."""

    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    x_velocity: np.ndarray


def coefficients(t: np.ndarray, q: np.ndarray, qd: np.ndarray) -> Coefficients:
    h = np.diff(t)[:, None]
    slope = np.diff(q, axis=0) / h
    return Coefficients(
        np.ascontiguousarray(q[:-1], dtype=float),
        np.ascontiguousarray(qd[:-1], dtype=float),
        (3.0 * slope - 2.0 * qd[:-1] - qd[1:]) / h,
        (qd[:-1] + qd[1:] - 2.0 * slope) / (h * h),
    )


def interval_peaks(t: np.ndarray, qd: np.ndarray, c: Coefficients) -> IntervalPeaks:
    """Velocity is quadratic per interval (extreme at an end or where the acceleration is zero), acceleration
    linear (extreme at an end), jerk constant."""
    h = np.diff(t)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        xs = np.where(c.c3 != 0.0, -c.c2 / (3.0 * c.c3), 0.0)
    xs = np.where((xs > 0.0) & (xs < h), xs, 0.0)
    v_start, v_end = np.abs(c.c1), np.abs(qd[1:])
    v_mid = np.abs(c.c1 + xs * (2.0 * c.c2 + 3.0 * xs * c.c3))
    v = np.maximum.reduce([v_start, v_end, v_mid])
    x_v = np.where(v_mid >= np.maximum(v_start, v_end), xs, np.where(v_end > v_start, h, 0.0))
    a0 = 2.0 * c.c2
    a = np.maximum(np.abs(a0), np.abs(a0 + 6.0 * h * c.c3))
    return IntervalPeaks(v, a, np.abs(6.0 * c.c3), x_v)


def position_range(t: np.ndarray, c: Coefficients) -> tuple[np.ndarray, np.ndarray]:
    """Per knot interval and joint, the least and greatest position (each (N−1, n)): at an end of the
    interval or where the velocity c1 + 2 c2 x + 3 c3 x² is zero inside it."""
    h = np.diff(t)[:, None]
    a, b, cc = 3.0 * c.c3, 2.0 * c.c2, c.c1
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = np.sqrt(np.maximum(b * b - 4.0 * a * cc, 0.0))
        quad = np.abs(a) > 1e-300
        r1 = np.where(quad, (-b + disc) / (2.0 * a), np.where(np.abs(b) > 1e-300, -cc / b, 0.0))
        r2 = np.where(quad, (-b - disc) / (2.0 * a), r1)
    real = (b * b - 4.0 * a * cc >= 0.0) | ~quad

    def at(x):
        return c.c0 + x * (c.c1 + x * (c.c2 + x * c.c3))

    cands = [c.c0, at(np.broadcast_to(h, c.c0.shape))]
    for r in (r1, r2):
        inside = real & (r > 0.0) & (r < h)
        cands.append(np.where(inside, at(np.where(inside, r, 0.0)), c.c0))
    return np.minimum.reduce(cands), np.maximum.reduce(cands)

