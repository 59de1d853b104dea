"""SI units <-> drive counts per axis: ``counts = sign * counts_per_unit * position + offset_counts``.

Positions are in metres (prismatic) or radians (revolute). Counts exist only inside ``drivers/``; everything
that leaves this package is SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ductpaint.cell import JointConfig
from ductpaint.drivers.errors import DriveFault

INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1


@dataclass(frozen=True)
class Scaling:
    name: str
    counts_per_unit: float
    sign: int
    offset_counts: int

    @classmethod
    def of(cls, joint: JointConfig) -> Scaling:
        return cls(joint.name, joint.counts_per_unit, joint.sign, joint.offset_counts)

    @property
    def gain(self) -> float:
        """Counts per SI unit including the sign."""
        return self.sign * self.counts_per_unit

    def to_counts(self, position: float) -> int:
        """Position (m or rad) to INTEGER32 counts; raises DriveFault outside INTEGER32 or when not finite."""
        if not math.isfinite(position):
            raise DriveFault(f"joint {self.name}: position {position} is not a number")
        c = round(self.gain * position) + self.offset_counts
        if not INT32_MIN <= c <= INT32_MAX:
            raise DriveFault(
                f"joint {self.name}: position {position:g} maps to {c} counts, outside INTEGER32"
            )
        return c

    def to_si(self, counts: int) -> float:
        return (counts - self.offset_counts) / self.gain

    def distance_to_counts(self, distance: float) -> int:
        """An unsigned distance (a window, a tolerance) in counts, rounded up so it never shrinks."""
        return min(math.ceil(abs(distance) * self.counts_per_unit), 2**32 - 1)

    def limits_to_counts(self, lo: float, hi: float) -> tuple[int, int]:
        """Software position limits (min, max) in counts; a negative sign swaps them."""
        a, b = self.to_counts(lo), self.to_counts(hi)
        return (a, b) if a <= b else (b, a)
