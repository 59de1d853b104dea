"""The last guard on the setpoints: position limits, and velocity, acceleration and jerk by finite differences.

Every setpoint the job returns passes :meth:`LimitMonitor.check`: a position outside the cell's limits is
clipped (and said); the backward differences of the last four setpoints, over the period's powers, are compared
with the joint limits. The ring of the last four setpoints restarts where motion restarts from rest.
"""

from __future__ import annotations

import numpy as np

from ductpaint.cell import CellConfig

LIMIT_TOLERANCE = 0.01
# backward differences of the last four setpoints (oldest first): velocity, acceleration and jerk (times dt,
# dt², dt³). The setpoints live in a ring of four rows; _DIFF_AT[p] is _DIFF for the ring whose oldest row is p.
_DIFF = np.array([[0.0, 0.0, -1.0, 1.0], [0.0, 1.0, -2.0, 1.0], [-1.0, 3.0, -3.0, 1.0]])
_DIFF_AT = tuple(np.ascontiguousarray(_DIFF[:, [(r - p) % 4 for r in range(4)]]) for p in range(4))


class LimitMonitor:
    def __init__(self, cell: CellConfig) -> None:
        n = len(cell.joints)
        self.q_min = np.array([j.position_min for j in cell.joints])
        self.q_max = np.array([j.position_max for j in cell.joints])
        self._limits_of = (self.q_min.tolist(), self.q_max.tolist())  # plain floats for the per-cycle check
        lim = np.array([[j.velocity_max, j.acceleration_max, j.jerk_max] for j in cell.joints]).T
        dt = cell.period_s
        self._inv_lim = 1.0 / (lim * np.array([[dt], [dt * dt], [dt**3]]))
        self._hist = np.zeros((4, n))  # the last setpoints, a ring
        self._hist_n = 0  # rows filled
        self._hist_next = 0  # the row the next setpoint goes to (the oldest once all four are filled)
        self.violations = 0
        self.peak_ratio = np.zeros(3)  # largest |v|, |a|, |j| of the setpoints over the limits

    def clear(self) -> None:
        """A new job: no violations, no peaks yet."""
        self.violations = 0
        self.peak_ratio[:] = 0.0

    def restart(self) -> None:
        """Nothing to difference against (the setpoint follows the actual position: no motion commanded)."""
        self._hist_n = self._hist_next = 0

    def at_rest(self, q: np.ndarray, rows: int) -> None:
        """The motion (re)starts from rest at ``q``: ``rows`` setpoints of it (3: a move about to start, so that
        its first step is differenced against rest; 4: held there)."""
        self._hist[:rows] = q
        self._hist_n = rows
        self._hist_next = rows & 3

    def check(self, q: np.ndarray) -> tuple[int, np.ndarray | None]:
        """Clip ``q`` in place to the position limits; the first joint that was outside (or −1), and the
        v/a/j ratios over the limits this cycle (None until four setpoints are in)."""
        lo, hi = self._limits_of
        outside = next((i for i, (x, a, b) in enumerate(zip(q.tolist(), lo, hi, strict=True)) if x < a or x > b),
                       -1)
        if outside >= 0:
            q[:] = np.clip(q, self.q_min, self.q_max)
        i = self._hist_next
        self._hist[i] = q
        self._hist_next = i = (i + 1) & 3
        if self._hist_n < 4:
            self._hist_n += 1
            if self._hist_n < 4:
                return outside, None
        ratio = (np.abs(_DIFF_AT[i] @ self._hist) * self._inv_lim).max(axis=1)  # v, a, j over their limits
        np.maximum(self.peak_ratio, ratio, out=self.peak_ratio)
        return outside, ratio

    def over(self, ratio: np.ndarray) -> bool:
        """A violation (counted)."""
        if max(ratio.tolist()) > 1 + LIMIT_TOLERANCE:
            self.violations += 1
            return True
        return False
