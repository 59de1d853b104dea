"""Curvature compensation along the ring ("flux following"), judged by the 3-D deposition model.

Where a ring's spray-centre path curves within the wall (geodesic curvature), the inner edge of its stroke is
swept more slowly than the centre and the outer edge faster; the 1-D stroke model the speeds come from does
not see it (docs/planner1.md). This module measures the task plan's film with the 3-D model
(:mod:`ductpaint.plans.spray3d`, the nozzle every 4 ms as planned), and at every ring sample takes the film across the
stroke there (the parabola's weights over the pattern width, along the across direction); where that is thin
the ring slows down and where it is thick it speeds up:

    V_new = V · (f / f̄)^γ      f: the film under the stroke at that sample, f̄ the whole duct's mean

(γ the damping, the film ∝ 1/V). The speeds are re-planned with :func:`ductpaint.plans.tasks.plan_tasks`'s
``speed_factor`` and measured again; the best of the rounds is kept (the round-0 plan if none improves it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ductpaint.plans import spray3d
from ductpaint.plans.coating import region_masks
from ductpaint.plans.deposition import h
from ductpaint.plans.duct import TWO_PI, Duct
from ductpaint.plans.process import Process
from ductpaint.plans.tasks import TaskPlan, plan_tasks

ACROSS_POINTS = 15  # film samples across the stroke for its weighted film


@dataclass
class Round:
    """One measurement: the whole duct's largest deviations above and below its mean (shares)."""

    dev_pos: float
    dev_neg: float

    @property
    def worst(self) -> float:
        return max(self.dev_pos, self.dev_neg)


def stroke_film(tp: TaskPlan, duct: Duct, film: np.ndarray, grid, valid: np.ndarray | None = None
                ) -> list[np.ndarray]:
    """Per ring (painting order), the film under the stroke at each sample: the parabola-weighted mean of the
    film over the pattern width along the across direction (nearest grid cell), over the ``valid`` cells only
    (the statistics' region: the film tapers in the edge bands by design); 1 where none is valid."""
    x = np.linspace(-0.5, 0.5, ACROSS_POINTS + 2)[1:-1]
    w = h(x)
    w = w / w.sum()
    out = []
    for seg in tp.rings:
        sl = slice(seg.i_start, seg.i_end + 1)
        spot, across = tp.spot[sl], tp.pattern[sl]
        pts = spot[:, None, :] + (x * tp.process.width_m)[None, :, None] * across[:, None, :]
        s, th, _ = duct.wall_coords(pts.reshape(-1, 3))
        i = np.clip(np.rint((s - grid.s[0]) / grid.ds).astype(int), 0, grid.s.size - 1)
        j = np.mod(np.rint(th / (TWO_PI / grid.theta.size)).astype(int), grid.theta.size)
        ok = (np.ones(i.shape, bool) if valid is None else valid[i, j]).reshape(-1, ACROSS_POINTS)
        ww = w * ok
        num = (film[i, j].reshape(-1, ACROSS_POINTS) * ww).sum(axis=1)
        den = ww.sum(axis=1)
        out.append(np.where(den > 0, num / np.where(den > 0, den, 1.0), 1.0))
    return out


def compensate(duct: Duct, process: Process, rounds: int = 2, damping: float = 0.8,
               wall: spray3d.Wall | None = None) -> tuple[TaskPlan, list[Round]]:
    """The task plan with flux following: ``rounds`` of measure → re-speed; returns the best plan and every
    round's figures (round 0: the plan without compensation)."""
    wall = wall or spray3d.Wall.for_duct(duct, process)
    tp = plan_tasks(duct, process)
    design = tp.design_thickness_m()
    factors = [np.ones(seg.i_end - seg.i_start + 1) for seg in tp.rings]
    best, history = tp, []
    valid = region_masks(wall.grid, duct.length_m, process.edge_band_m)["whole"]
    for r in range(rounds + 1):
        c = spray3d.simulate(wall, spray3d.poses_from_tasks(tp), process, design)
        st = c.stats["whole"]
        history.append(Round(st["dev_pos"], st["dev_neg"]))
        if history[-1].worst <= min(x.worst for x in history):
            best = tp
        if r == rounds:
            break
        under = stroke_film(tp, duct, c.film / st["mean"], wall.grid, valid)
        factors = [f * u ** damping for f, u in zip(factors, under, strict=True)]
        tp = plan_tasks(duct, process, speed_factor=factors, pair=(tp.c, tp.d))  # the same rings
    return best, history


def plan_tasks_followed(duct: Duct, process: Process, progress=None) -> TaskPlan:
    """The task plan as ``ductpaint plan`` makes it: with ``process.flux_following_rounds`` rounds of
    compensation (the figures ``flux_following``: every round's +/−), or :func:`.tasks.plan_tasks` at 0."""
    if process.flux_following_rounds <= 0:
        return plan_tasks(duct, process, progress)
    if progress:
        progress(0, 1, f"flux following ({process.flux_following_rounds} rounds, 3-D film)")
    tp, history = compensate(duct, process, process.flux_following_rounds)
    tp.figures["flux_following"] = [{"dev_pos": round(r.dev_pos, 5), "dev_neg": round(r.dev_neg, 5)}
                                    for r in history]
    return tp


__all__ = ["Round", "compensate", "plan_tasks_followed", "stroke_film"]
