"""A plan made ready for the cycle: its path bounds, gun timing and trajectory, built outside the cycle."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ductpaint.cell import CellConfig
from ductpaint.plans.planfile import Plan, Segment, Trajectory
from ductpaint.streamer.gun import GunTiming
from ductpaint.streamer.timescale import PathBounds


@dataclass(frozen=True)
class PreparedPlan:
    """A plan made ready for the cycle (built outside it: this takes milliseconds)."""

    plan: Plan
    source: str
    bounds: PathBounds
    gun: GunTiming
    seg_starts: tuple[float, ...]
    traj: Trajectory
    rings: tuple[Segment, ...]
    ring_starts: tuple[float, ...]


def prepare_plan(plan: Plan, cell: CellConfig, source: str = "") -> PreparedPlan:
    lim = [np.array([getattr(j, k) for j in cell.joints]) for k in ("velocity_max", "acceleration_max",
                                                                    "jerk_max")]
    return PreparedPlan(plan, source or plan.name, PathBounds(plan, *lim), GunTiming(plan, cell.gun),
                        tuple(s.t_start for s in plan.segments), plan.trajectory(), plan.rings,
                        tuple(r.t_start for r in plan.rings))
