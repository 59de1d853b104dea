"""The paint deposition model: the parabolic stroke profile (paper eqs. 1–2) and the mean film (eq. 17).

A stroke of spray width W [m] moving at V [m/s] with flux Q [m³/s], solids volume fraction ζ and transfer
efficiency η leaves, across the stroke (X from the stroke's centre line):

    H(X) = H_max · (1 − 4 X² / W²)  for |X| ≤ W/2, else 0                       (eq. 1)
    h(x) = 1 − 4 x²,   x = X / W                                                 (eq. 2, dimensionless)

The area under one profile is ∫ H dX = (2/3) H_max W, and mass conservation gives ∫ H dX = Q ζ η / V, so
H_max = 1.5 · Q ζ η / (W V). Strokes at pitch P leave a mean thickness H̄ = Q ζ η / (P V) per set; the
paper's eq. 17 is the one-stroke case P = W.

The spray pattern is elliptical (W across the stroke, ``length`` along it) with the half-ellipsoid rate
g ∝ √(1 − (2x/W)² − (2y/L)²): integrated along the stroke it gives exactly the parabola above, and for a
point at fixed x the share of the footprint's along-stroke chord it has seen follows the semicircle law
:func:`semicircle_cdf`, which is what the coating model uses at the gun's on and off points.
"""

from __future__ import annotations

import numpy as np

PROFILE_AREA = 2.0 / 3.0  # ∫ h(x) dx over |x| ≤ 1/2


def h(x) -> np.ndarray:
    """Dimensionless stroke profile h(x) = 1 − 4x² on |x| ≤ 0.5, 0 outside (eq. 2)."""
    x = np.asarray(x, float)
    return np.where(np.abs(x) <= 0.5, 1.0 - 4.0 * x * x, 0.0)


def profile(X, width_m: float, h_max: float = 1.0) -> np.ndarray:
    """Thickness H(X) of one stroke at distance X [m] from its centre line (eq. 1), in h_max's units."""
    return h_max * h(np.asarray(X, float) / width_m)




def stroke_peak(flux_m3_s, solids, efficiency, width_m, speed_m_s) -> np.ndarray:
    """H_max [m] of a stroke: 1.5 · Q ζ η / (W V) (mass conservation on eq. 1)."""
    return 1.5 * np.asarray(flux_m3_s) * solids * np.asarray(efficiency) / (width_m * np.asarray(speed_m_s))


def semicircle_cdf(u) -> np.ndarray:
    """Share of a semicircle law on [−1, 1] below u: ½ + (u √(1 − u²) + arcsin u) / π (clipped)."""
    u = np.clip(np.asarray(u, float), -1.0, 1.0)
    return 0.5 + (u * np.sqrt(1.0 - u * u) + np.arcsin(u)) / np.pi
