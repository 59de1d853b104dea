"""The film a joint plan would leave: FK of the plan's knots → nozzle, spray axis and pattern axis over time
→ :func:`ductpaint.plans.coating.simulate`.

The task plan's film (``ductpaint.plans.coating.simulate_tasks``) assumes the gun follows the task exactly, pattern
across the stroke. The joint plan holds the nozzle and the spray axis to the task (FK checks ≤ 0.5 mm, 0.5°),
but the pattern's roll about the spray axis is a secondary task: where it strays the pattern's long axis is
no longer across the stroke and the stripe narrows. This module tells the truth from the joint positions
themselves, with the plan's gun events (times and flux).
"""

from __future__ import annotations

import numpy as np

from ductpaint.plans.coating import Coating, SprayRecord, WallGrid, simulate
from ductpaint.plans.errors import PlanError


def spray_record_of(plan, robot) -> SprayRecord:
    """What the gun does on ``plan`` (a :class:`ductpaint.plans.planfile.Plan`) with ``robot``'s FK, at the knots of
    every gun-on interval (the ring knots are the task samples): gun on from the on event until the off
    event, the off event's knot closing the stroke."""
    events = sorted(plan.gun_events, key=lambda e: e.t)
    spans = []
    on = None
    for e in events:
        if e.on and on is None:
            on = e
        elif not e.on and on is not None:
            spans.append((on.t, e.t, on.flux_l_min))
            on = None
    if on is not None:
        spans.append((on.t, float(plan.t[-1]), on.flux_l_min))
    if not spans:
        raise PlanError(f"plan {plan.name!r}: no gun-on interval, nothing to paint")
    t = np.asarray(plan.t)
    tol = 1e-9 * max(1.0, float(t[-1]))
    idx, gun, flux = [], [], []
    for t0, t1, fl in spans:
        k = np.flatnonzero((t >= t0 - tol) & (t <= t1 + tol))
        if k.size < 2:
            raise PlanError(f"plan {plan.name!r}: the gun-on interval {t0:.3f} … {t1:.3f} s holds fewer than "
                            "2 knots")
        idx.append(k)
        g = np.ones(k.size, bool)
        g[-1] = False
        gun.append(g)
        flux.append(np.full(k.size, fl))
    idx = np.concatenate(idx)
    noz = np.empty((idx.size, 3))
    ax = np.empty((idx.size, 3))
    pat = np.empty((idx.size, 3))
    for m, k in enumerate(idx):
        R = robot.nozzle(plan.q[k])
        noz[m] = R.translation
        ax[m] = R.rotation[:, 2]
        pat[m] = R.rotation[:, 0]
    return SprayRecord(t[idx], noz, ax, np.concatenate(gun), np.concatenate(flux), pat)


def predicted_film(plan, duct, process, robot, design_m: float, grid: WallGrid | None = None) -> Coating:
    """The film ``plan`` leaves on ``duct`` (FK of its joints; statistics as :func:`ductpaint.plans.coating.simulate`)."""
    return simulate(duct, spray_record_of(plan, robot), process, design_m, grid)


def film_figures(coating: Coating) -> dict:
    """Largest deviations from the mean over the whole wall (shares), as the task plan's figures give them."""
    st = coating.stats["whole"]
    return {"dev_pos": round(st["dev_pos"], 5), "dev_neg": round(st["dev_neg"], 5),
            "in_tolerance": round(st["in_tolerance"], 5)}


__all__ = ["film_figures", "predicted_film", "spray_record_of"]
