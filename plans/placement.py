"""Where the duct stands in the cell, and a joint planner that adapts instead of refusing.

The placement is the fixture's pose of the duct against the boom (``cell.yaml`` ``fixture``): how far the
boom base stands behind the inlet, and how far the boom axis is above and to the right of the inlet axis,
each within the fixture's adjustment range. :func:`auto` scores candidate placements cheaply (a few rings
of the task plan tracked by the IK on every 10th sample, no timing): the least clearance of the arm to the
wall plus a tenth of the least joint-limit margin (bends and rolls: 1 − |q − mid| / half-range; the boom:
the share of its total stroke left), and picks the best.

:func:`plan` is ``ductpaint plan``'s joint planner: :func:`ductpaint.plans.jointplan.plan_joints` at the chosen
placement (rings slowed where the joint limits bind, flux with them); if that refuses, once more with an
alternative posture (a stronger pull to the centreline, the joints' mid-range pull weakened) and at the
next-best placement (``auto``) or with the boom base at the near end of the fixture's range and its axis
moved toward the outlet's centre within the height and lateral ranges (``nominal``: the most reach and the
least bend, :func:`toward_outlet`; a quick look at the nominal first, :func:`_precheck`, plans the other first
where the nominal cannot reach a ring or comes short of clearance and the other scores better). The refusal
chooses the order: a joint limit tries the posture first; a
clearance short after Step 6's re-tunes (which solved that block in alternative postures already) moves the
duct first; a ring beyond reach only moves it; a film from joints outside the process tolerance tries the
posture first. A task plan whose own film leaves the tolerance is refused before any of this (no posture
paints better than its rings). A refusal that remains names the ring, the joint or link, the shortfall, and
what was tried. ``figures["placement"]`` and ``figures["attempts"]`` record what was chosen and tried.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from ductpaint.plans import coating
from ductpaint.plans.clearance import Clearance
from ductpaint.plans.duct import Duct
from ductpaint.plans.errors import PlanError
from ductpaint.plans.jointplan import plan_joints
from ductpaint.plans.jointsolve import JointPlanSettings, Planner, seed
from ductpaint.plans.ringpath import ring_blocks

MARGIN_WEIGHT = 0.1  # metres of clearance worth the whole limit margin (score = clearance + this × margin)
PRECHECK_PER_RING = 10  # the nominal placement's quick look: this many task samples per ring (25 cm of the reference's)


@dataclass(frozen=True)
class Placement:
    behind_m: float
    height_m: float = 0.0
    lateral_m: float = 0.0

    def apply(self, settings: JointPlanSettings) -> JointPlanSettings:
        return dataclasses.replace(settings, behind_m=self.behind_m, height_m=self.height_m,
                                   lateral_m=self.lateral_m)

    def text(self) -> str:
        return (f"boom base {self.behind_m:.3f} m behind the inlet, {self.height_m:+.3f} m up, "
                f"{self.lateral_m:+.3f} m right")


def nominal(cell) -> Placement:
    return Placement(cell.fixture.nominal_behind_m)


def toward_outlet(cell, duct) -> Placement:
    """The boom base at the near end of the fixture's range (the most reach), its axis moved toward the
    outlet's centre within the height and lateral ranges, by no more than the outlet's own offset from the
    inlet axis. The boom slides along its own axis only: in an S the arm bends off it by the offset, and the
    long link4 comes nearest the bends' inner walls; every centimetre of the offset the fixture takes off is
    a centimetre the arm need not bend."""
    f = cell.fixture
    p0, _, n0, b0 = duct.frame(0.0)
    off = np.asarray(duct.centre(duct.length_m), float) - np.asarray(p0, float)
    up, right = float(off @ n0), float(off @ b0)
    return Placement(f.behind_m[0], float(np.clip(up, *f.height_m)), float(np.clip(right, *f.lateral_m)))


def candidates(cell) -> list[Placement]:
    """The nominal placement and each end of each adjustment range, one axis at a time."""
    f = cell.fixture
    out = [nominal(cell)]
    for i, rng in enumerate((f.behind_m, f.height_m, f.lateral_m)):
        for v in rng:
            p = [out[0].behind_m, 0.0, 0.0]
            p[i] = v
            c = Placement(*p)
            if c not in out:
                out.append(c)
    return out


def score(tp, duct, cell, process, placement: Placement, settings: JointPlanSettings | None = None,
          every: int = 20) -> dict:
    """Least clearance [m], least limit margin and their score at ``placement``: the joint planner's own
    blocks (entry, run-ups, rings, run-outs, transitions, the settling at each ring's start) tracked on
    every ``every``-th sample (about 12 cm of ring), the settling shortened, clearance on every third ring
    and the last; ``score`` is −inf where the IK cannot reach."""
    st = placement.apply(settings or JointPlanSettings())
    st = dataclasses.replace(st, check_clearance=False, workers=0)
    hose = math.degrees(getattr(process, "hose_limit_rad", tp.process.hose_limit_rad))
    pl = Planner(tp, duct, cell, hose, st, None)
    robot = pl.robot
    clearance = Clearance(robot, duct, pl.centreline)
    blocks = ring_blocks(tp, st.runup_deg)
    q = seed(robot, float(tp.roll[0]))
    first = blocks[0].path.target(0)
    q = pl.ik.relax(pl.ik.reach(q, first), first, iters=st.relax_steps)
    least, margin, err = math.inf, 1.0, 0.0
    revolute = np.arange(3, robot.nq)
    mid, half = 0.5 * (robot.lower + robot.upper), 0.5 * (robot.upper - robot.lower)
    stroke = float(np.sum(robot.upper[:3]))
    for b in blocks:
        ik = pl.ik if b.kind == "off" and b.label != "transition" else pl.ik_ring
        idx = np.unique(np.append(np.arange(0, len(b.path), every), len(b.path) - 1))
        res = ik.track(q, b.path.P[idx], b.path.A[idx], b.path.X[idx], hold_first=True)
        err = max(err, float(res.pos_err_m[1:].max()) if len(idx) > 1 else 0.0)
        Q = res.q
        q = Q[-1]
        if b.kind == "off" and b.label != "exit":
            q = pl.ik_ring.relax(q, b.path.target(len(b.path) - 1), iters=st.relax_steps // 4)
        if b.kind == "ring":
            margin = min(margin, float(np.min(1.0 - np.abs(Q[:, revolute] - mid[revolute]) / half[revolute])),
                         float(np.min(1.0 - Q[:, :3].sum(axis=1) / stroke)))
            if b.ring % 3 == 0 or b.ring == len(tp.rings) - 1:
                c = clearance.check(Q)
                least = min(least, float(c.min_m.min()) if not (c.outside >= 0).any() else -1.0)
    reach = err <= 5e-4
    return {"placement": placement, "min_clearance_m": least, "limit_margin": margin, "reached": reach,
            "pos_err_m": err, "score": least + MARGIN_WEIGHT * margin if reach else -math.inf}


def auto(tp, duct, cell, process, settings: JointPlanSettings | None = None) -> list[dict]:
    """Scored candidate placements, best first (the one-axis ends, then the best end of each axis
    together)."""
    scored = [score(tp, duct, cell, process, p, settings) for p in candidates(cell)]
    base = scored[0]["placement"]
    combo = [base.behind_m, base.height_m, base.lateral_m]
    for i in range(3):
        best = max((s for s in scored if _axis_moved(s["placement"], base) == i), key=lambda s: s["score"],
                   default=None)
        if best is not None and best["score"] > scored[0]["score"]:
            combo[i] = (best["placement"].behind_m, best["placement"].height_m, best["placement"].lateral_m)[i]
    c = Placement(*combo)
    if all(s["placement"] != c for s in scored):
        scored.append(score(tp, duct, cell, process, c, settings))
    return sorted(scored, key=lambda s: -s["score"])


def _axis_moved(p: Placement, base: Placement) -> int | None:
    moved = [i for i, (a, b) in enumerate(zip((p.behind_m, p.height_m, p.lateral_m),
                                              (base.behind_m, base.height_m, base.lateral_m), strict=True))
             if abs(a - b) > 1e-12]
    return moved[0] if len(moved) == 1 else None


def _posture_variant(st: JointPlanSettings) -> JointPlanSettings:
    """The alternative posture: λ 1 (the strongest pull to the centreline), mid-range pulls weakened."""
    ik = dataclasses.replace(st.ik, lam=1.0, centring=st.ik.centring * 0.3)
    return dataclasses.replace(st, ik=ik, ring_roll_centring=(st.ring_roll_centring or 1.0) * 0.3)


def _judge_task_film(tp, duct, process, c=None) -> None:
    """No posture paints better than the rings it follows: a task plan whose own film (``c``, else simulated)
    leaves the process tolerance where the film is judged is refused before any joint planning time is spent."""
    if not (isinstance(duct, Duct) and hasattr(tp, "design_thickness_m")):
        return
    try:
        c = c if c is not None else coating.simulate_tasks(duct, tp)
    except PlanError:  # no region to judge (a duct shorter than its edge bands): the figures say so
        return
    bad = coating.out_of_tolerance(c, duct.length_m, process)
    if bad is not None:
        raise PlanError(f"the task plan's own film: {coating.tolerance_text(bad, process)}; no posture paints "
                        f"better than the rings: the duct's rings ({tp.figures.get('rings')} at d = {tp.d:.3f}, "
                        f"c = {tp.c:.3f}) do not cover this wall evenly (try a process file's "
                        f"interlacing.overlap_d, or a narrower pattern)")


def _precheck(tp, duct, cell, process, settings: JointPlanSettings, order: list[Placement]
              ) -> tuple[list[Placement], list[dict]]:
    """A quick look (:func:`score` on :data:`PRECHECK_PER_RING` samples a ring, a few seconds) before a whole
    joint plan is spent at the nominal placement: where the nominal cannot reach a ring or comes short of the
    clearance and the next placement scores better, that one is planned first (the nominal stays the next)."""
    per_ring = min(r.i_end - r.i_start for r in tp.rings)
    every = max(1, per_ring // PRECHECK_PER_RING)
    first = score(tp, duct, cell, process, order[0], settings, every=every)
    seen = [first]
    if not first["reached"] or first["min_clearance_m"] < settings.min_clearance_m:
        second = score(tp, duct, cell, process, order[1], settings, every=every)
        seen.append(second)
        if second["score"] > first["score"]:
            order = [order[1], order[0], *order[2:]]
    return order, [{**dataclasses.asdict(s["placement"]), "min_clearance_m": round(s["min_clearance_m"], 4),
                    "reached": s["reached"], "pos_err_m": round(s["pos_err_m"], 4)} for s in seen]


def plan(tp, duct, cell, process=None, place: str = "nominal", settings: JointPlanSettings | None = None,
         progress=None, name: str | None = None, max_attempts: int = 3, task_coating=None):
    """The joint plan of ``tp`` at the nominal placement or the best one (``place="auto"``), adapting as
    the module docstring says; raises :class:`PlanError` when no attempt plans. ``task_coating``: the task
    plan's film where the caller has simulated it already (on the process's grid)."""
    if place not in ("nominal", "auto"):
        raise PlanError(f"placement must be 'nominal' or 'auto', got {place!r}")
    settings = settings or JointPlanSettings()
    t0 = time.perf_counter()
    if settings.film:
        _judge_task_film(tp, duct, process or tp.process, task_coating)
    scored = auto(tp, duct, cell, process or tp.process, settings) if place == "auto" else None
    order = [s["placement"] for s in scored if s["reached"]] if scored else [nominal(cell)]
    if not order:
        order = [nominal(cell)]
    alt = toward_outlet(cell, duct)
    precheck = None
    if len(order) == 1 and alt != order[0]:  # nominal: the most reach, the least bend next
        order.append(alt)
        order, precheck = _precheck(tp, duct, cell, process or tp.process, settings, order)
    posture = [(order[0], _posture_variant(settings), "alternative posture")]
    moved = [(p, settings, "next placement") for p in order[1:2]]
    tries = [(order[0], settings, "as planned")]
    attempts, first_error = [], None
    while tries and len(attempts) < max_attempts:
        placement, st, what = tries.pop(0)
        t_try = time.perf_counter()
        try:
            out = plan_joints(tp, duct, cell, process=process, progress=progress,
                              settings=placement.apply(st), name=name)
        except PlanError as exc:
            attempts.append({"what": what, "placement": dataclasses.asdict(placement), "refused": str(exc),
                             "time_s": round(time.perf_counter() - t_try, 1)})
            if first_error is None:
                first_error = exc
                if getattr(exc, "beyond_reach", False):  # out of reach: another posture won't help
                    tries = moved
                elif getattr(exc, "clearance", False):  # Step 6 has tried other postures there: move the duct
                    tries = moved + posture
                else:
                    tries = posture + moved
            continue
        attempts.append({"what": what, "placement": dataclasses.asdict(placement), "planned": True,
                         "time_s": round(time.perf_counter() - t_try, 1)})
        out.figures["attempts"] = attempts
        out.figures["place"] = place
        if precheck is not None:
            out.figures["precheck"] = precheck
        if scored:
            out.figures["placement_scores"] = [
                {**dataclasses.asdict(s["placement"]), "min_clearance_m": round(s["min_clearance_m"], 4),
                 "limit_margin": round(s["limit_margin"], 3), "reached": s["reached"]} for s in scored]
        out.figures["time_total_s"] = round(time.perf_counter() - t0, 3)
        return out
    tried = "; ".join(f"{a['what']} ({Placement(**a['placement']).text()}): refused too, {_short(a['refused'])}"
                      for a in attempts[1:])
    raise PlanError(f"{first_error}" + (f" [also tried: {tried}]" if tried else ""))


def _short(reason: str) -> str:
    """What a refusal was about, in a few words: its text up to the first colon (the ring, the move, the film)."""
    return reason.split(":", 1)[0][:80]


__all__ = ["Placement", "auto", "candidates", "nominal", "plan", "score", "toward_outlet"]
