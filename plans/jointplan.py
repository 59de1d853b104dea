"""Planner II: the task plan → joint knots → the plan file (paper section 3, Steps 1–7).

:func:`plan_joints` runs the IK along every task sample (rings at their samples, gun-off moves along their
paths), checks clearance per ring block and re-tunes when a block collides (Step 6), times everything
(:mod:`ductpaint.plans.timing`: rings at their planned speeds, the rest time-scaled to the joint limits), fits one C2
cubic spline through the knots (Step 7), checks joint and hose limits and the cell's velocity, acceleration
and jerk limits on that spline, and returns a :class:`ductpaint.plans.planfile.Plan` with segments, gun events and
figures (clearance, IK and FK errors).

Around each ring the gun runs up to the ring's speed along the ring's own curve before the gun-on event and
runs out after the gun-off event (``runup_deg`` of the ring each, gun off), so the spray centre paints the
whole ring at its planned speed; the hose then sweeps 360° + 2 · ``runup_deg``.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ductpaint.cell import CellConfig
from ductpaint.plans import coating
from ductpaint.plans.duct import Duct
from ductpaint.plans.errors import PlanError
from ductpaint.plans.jointsolve import JointPlanSettings, Planner, Progress
from ductpaint.plans.planfile import GunEvent, JointSpec, Plan, Segment, spline_limit_problems
from ductpaint.plans.planfilm import film_figures, predicted_film
from ductpaint.plans.ringpath import unit
from ductpaint.plans.robot import HOSE_LIMIT_DEG, JOINTS, Robot
from ductpaint.plans.timing import c2_spline


def _peaks_in(traj, spans, vmax, amax, jmax):
    """Per span: the worst ratio of |velocity|, |acceleration|, |jerk| to its limit, its joint and kind."""
    out = []
    t = traj.t
    k = np.arange(len(t) - 1)
    pk = traj.interval_peaks()
    v, a, j = pk.velocity / vmax, pk.acceleration / amax, pk.jerk / jmax
    mid = 0.5 * (t[:-1] + t[1:])
    for kind, a0, a1, b in spans:
        sel = k[(mid >= a0) & (mid <= a1)]
        if not sel.size:
            out.append((kind, a0, a1, b, 0.0, 0, "velocity", a0))
            continue
        best = (0.0, 0, "velocity", a0)
        for name, arr in (("velocity", v), ("acceleration", a), ("jerk", j)):
            sub = arr[sel]
            idx = np.unravel_index(int(np.argmax(sub)), sub.shape)
            if sub[idx] > best[0]:
                best = (float(sub[idx]), int(idx[1]), name, float(mid[sel[idx[0]]]))
        out.append((kind, a0, a1, b, *best))
    return out


# the postures a ring block is solved again in, in turn, while its slowing would take its flux out of the gun's
# range: the strongest pull to the centreline with the mid-range pulls weakened (the posture G alone wants),
# then the pattern roll given up where the null space turns it weakly (its row damped, μ 0.3, with a 1.5° band:
# near a straight wrist), then held at a quarter of its weight, then let go (its task row is what turns a roll
# joint fast where the wrist is nearly straight; loosening it costs film, so it comes last, and the film check
# judges what it cost)
_RING_POSTURES = (
    ("lambda 1 and the mid-range pulls at 30 %",
     lambda ik: ik.with_settings(lam=1.0, centring=ik.s.centring * 0.3,
                                 roll_centring=(ik.s.roll_centring or ik.s.centring) * 0.3)),
    ("the pattern roll's row damped", lambda ik: ik.with_settings(roll_damping=max(ik.s.roll_damping, 0.3),
                                                                  roll_deadband_rad=max(ik.s.roll_deadband_rad,
                                                                                        math.radians(1.5)))),
    ("the pattern roll at a quarter weight", lambda ik: ik.with_settings(roll_weight=0.25 * ik.s.roll_weight)),
    ("the pattern roll let go", lambda ik: ik.with_settings(roll_weight=0.0)),
)


def _timed(pl: Planner, cell: CellConfig, settings: JointPlanSettings):
    """Knot times, positions and velocities, spans and the spline: gun-off moves slowed until every limit holds on it,
    and (``slow_rings``) rings, their run-ups and run-outs slowed by one factor each."""
    for _ in range(12):
        t, Q, spans = pl.time()
        _, qd = c2_spline(t, Q)
        plan_traj = Plan("tmp", JointSpec.from_cell(cell), t, Q, qd).trajectory()
        peaks = _peaks_in(plan_traj, spans, pl.vmax, pl.amax, pl.jmax)
        again = False
        over: list[str] = []
        need: dict[int, float] = {}
        for kind, _a0, _a1, b, ratio, joint, limit, at in peaks:
            if ratio <= 1.0 + 1e-6:
                continue
            if kind == "off":
                p = {"velocity": 1.0, "acceleration": 0.5, "jerk": 1.0 / 3.0}[limit]
                b.stats["slow"] = b.stats.get("slow", 1.0) * ratio**p * 1.01
                again = True
            elif settings.slow_rings:  # the ring and its run-up and run-out share one factor
                p = {"velocity": 1.0, "acceleration": 0.5, "jerk": 1.0 / 3.0}[limit]
                need[b.ring] = max(need.get(b.ring, 1.0), ratio**p * 1.01)
                again = True
            else:
                what = "ring" if kind == "ring" else f"the {kind} of ring"
                over.append(f"{what} {b.ring} (pass {b.pass_}): joint {JOINTS[joint]} would need {ratio:.2f} "
                            f"times its {limit} limit at t = {at:.2f} s")
        for r, f in need.items():
            pl.ring_slow[r] = pl.ring_slow.get(r, 1.0) * f
        if over:
            raise PlanError(f"{len(over)} ring(s) cannot be painted at their planned speed within the joint "
                            f"limits: {'; '.join(over[:4])}{' …' if len(over) > 4 else ''}. Lower the sweep "
                            "speed, smooth the wall where its curvature jumps (the spray axis must turn "
                            "suddenly there), raise the joints' limits in the cell, or plan with slowed rings "
                            "(flux scaled with the speed)")
        if not again:
            break
    else:
        raise PlanError("timing did not settle within the joint limits (gun-off moves)")
    return t, Q, qd, spans, plan_traj


def plan_joints(task_plan, duct, cell: CellConfig, process=None, progress: Progress | None = None,
                settings: JointPlanSettings | None = None, name: str | None = None) -> Plan:
    """Joint knots for ``task_plan`` (a :class:`ductpaint.plans.tasks.TaskPlan`) in ``duct`` on ``cell``'s arm.

    ``process`` (a :class:`ductpaint.plans.process.Process`, default the task plan's) gives the hose limit.
    ``progress(done, total, what)`` is called per ring. Raises :class:`PlanError` naming the ring, time or
    sample and the joint or link when a ring is unreachable, collides, or cannot keep its planned speed.
    """
    settings = settings or JointPlanSettings()
    process = process if process is not None else task_plan.process
    hose_deg = math.degrees(getattr(process, "hose_limit_rad", math.radians(HOSE_LIMIT_DEG)))
    t_start = time.perf_counter()
    pl = Planner(task_plan, duct, cell, hose_deg, settings, progress)
    pl.blocks = pl.solve()
    robot = pl.robot
    # accuracy at the task samples (rings: the knots themselves)
    worst = {"pos_err_m": 0.0, "axis_err_rad": 0.0, "roll_dev_rad": 0.0}
    for b in pl.blocks:
        if b.kind == "ring":
            for k in worst:
                worst[k] = max(worst[k], b.stats[k])
    tol_p, tol_a = 5e-4, math.radians(0.5)
    for b in pl.blocks:
        if b.stats.get("pos_err_m", 0.0) > tol_p or b.stats.get("axis_err_rad", 0.0) > tol_a:
            where = (f"ring {b.ring} ({b.kind})" if b.kind != "off" else
                     "the exit" if b.ring is None else f"the {b.label} to ring {b.ring}")
            exc = PlanError(f"{where}: the arm cannot reach the nozzle pose (position error "
                            f"{b.stats['pos_err_m'] * 1000:.2f} mm, spray axis "
                            f"{math.degrees(b.stats['axis_err_rad']):.2f}°): out of reach or at a joint limit; "
                            "place the duct nearer the boom base (the fixture's behind_range_m)")
            exc.beyond_reach = True
            raise exc
    # timing: gun-off moves slowed until every limit holds on the final spline, rings slowed with their flux
    t0 = time.perf_counter()
    flux = {e.ring: e.flux_l_min for e in task_plan.gun_events if e.on}
    t, Q, qd, spans, plan_traj = _timed(pl, cell, settings)
    tried: dict[int, int] = {}  # ring → postures of _RING_POSTURES tried
    while settings.slow_rings:
        # a ring slowed so much that its flux would leave the gun's range: solve it again in another posture
        # before refusing; what was solved after it is solved again too
        out = {}
        for kind, _a0, _a1, b in spans:
            f = pl.ring_slow.get(b.ring, 1.0)
            fl = flux.get(b.ring, process.flux_l_min) / f
            k = tried.get(b.ring, 0)
            if kind == "ring" and f > 1.0 and k < len(_RING_POSTURES) and not (
                    cell.gun.flux_min_l_min <= fl <= cell.gun.flux_max_l_min):
                what, out[b.ring] = _RING_POSTURES[k]
                tried[b.ring] = k + 1
                pl.retunes.append(f"ring {b.ring}: slowed {f:.2f} times for the joint limits (flux {fl:.3f} "
                                  f"L/min, outside the gun's range), solved again with {what}")
        if not out:
            break
        t_solve = time.perf_counter()
        pl.blocks = pl.resolve(out)
        t0 += time.perf_counter() - t_solve  # counted in time_solve_s
        start = min(k for k, b in enumerate(pl.blocks) if b.kind == "off" and b.ring in out)
        again = {b.ring for b in pl.blocks[start:]}
        pl.ring_slow = {r: f for r, f in pl.ring_slow.items() if r not in again}
        t, Q, qd, spans, plan_traj = _timed(pl, cell, settings)
    pl.timers["timing_s"] = time.perf_counter() - t0
    problems = robot.limit_problems(Q, t) or [text for _, text in spline_limit_problems(plan_traj, cell)]
    if problems:
        raise PlanError("the joint plan leaves the arm's limits: " + "; ".join(problems[:3]))
    # segments and gun events
    segments: list[Segment] = []
    events: list[GunEvent] = []
    cur_kind, cur_t0 = "entry", 0.0
    clear_by_seg: list[float] = []
    seg_clear = math.inf
    for kind, a0, a1, b in spans:
        res = b.stats.get("clearance")
        cmin = float(res.min_m.min()) if res is not None else math.nan
        if kind == "ring":
            segments.append(Segment(cur_kind, cur_t0, a0))
            clear_by_seg.append(seg_clear)
            length = float(np.sum(np.linalg.norm(np.diff(b.spot, axis=0), axis=1)))
            segments.append(Segment("ring", a0, a1, b.pass_, b.ring, length / (a1 - a0)))
            clear_by_seg.append(cmin)
            f = pl.ring_slow.get(b.ring, 1.0)
            fl = flux.get(b.ring, process.flux_l_min) / f
            if f > 1.0 and not cell.gun.flux_min_l_min <= fl <= cell.gun.flux_max_l_min:
                also = (" (also solved again with " + " and with ".join(w for w, _ in _RING_POSTURES) + ")"
                        if b.ring in pl.ring_tunes else "")
                raise PlanError(f"ring {b.ring}: slowed {f:.2f} times for the joint limits, its flux "
                                f"{fl:.3f} L/min would leave the gun's range [{cell.gun.flux_min_l_min:g}, "
                                f"{cell.gun.flux_max_l_min:g}]{also}: lower the sweep speed or raise the joints' "
                                "jerk and acceleration limits in the cell")
                # the process's minimum sweep speed guards against sagging; with the flux following the
                # speed the wet film per stroke is unchanged, so it does not apply to a slowed ring
            events += [GunEvent(a0, True, fl, b.ring), GunEvent(a1, False, 0.0, b.ring)]
            cur_kind, cur_t0, seg_clear = "transition", a1, math.inf
        else:
            seg_clear = min(seg_clear, cmin) if math.isfinite(cmin) else seg_clear
            if kind == "off" and b.label == "exit":
                cur_kind = "exit"
    segments.append(Segment(cur_kind, cur_t0, float(t[-1])))
    clear_by_seg.append(seg_clear)
    # FK check of the final plan at every ring sample, and between knots
    fk = _fk_figures(robot, spans, plan_traj, pl.ring_slow)
    clear_all = [c for c in clear_by_seg if math.isfinite(c)]
    twist = robot.hose_twist(Q)
    figures = {
        "joint_planner": "ductpaint.plans.jointplan (gradient projection with the intertwining objective, eqs. 25-27)",
        "ik_mode": settings.ik.mode,
        "lambda": settings.ik.lam,
        "k_x_y_z": [settings.ik.weights.k_x, settings.ik.weights.k_y, settings.ik.weights.k_z],
        "knots": len(t),
        "duration_s": round(float(t[-1]), 3),
        "min_clearance_m": round(min(clear_all), 5) if clear_all else None,
        "min_clearance_required_m": settings.min_clearance_m,
        "segment_min_clearance_m": [round(c, 5) if math.isfinite(c) else None for c in clear_by_seg],
        "ik_pos_err_max_m": worst["pos_err_m"],
        "ik_axis_err_max_deg": math.degrees(worst["axis_err_rad"]),
        "pattern_roll_dev_max_deg": round(math.degrees(worst["roll_dev_rad"]), 3),
        **fk,
        "hose_twist_deg": [round(math.degrees(float(twist.min())), 2), round(math.degrees(float(twist.max())), 2)],
        "hose_limit_deg": hose_deg,
        "ik_steps": pl.ik_steps,
        "clearance_queries": sum(int(b.stats["clearance"].queries) for b in pl.blocks
                                 if b.stats.get("clearance") is not None),
        "clearance_configurations": sum(len(b.stats["clearance"].min_m) for b in pl.blocks
                                        if b.stats.get("clearance") is not None),
        "retunes": pl.retunes,
        "slowed_rings": {int(k): round(v, 3) for k, v in sorted(pl.ring_slow.items())},
        # what slowing cost: the slowed rings' (and their run-ups' and run-outs') time beyond their speed
        "slowed_extra_s": round(sum((a1 - a0) * (1.0 - 1.0 / pl.ring_slow[b.ring]) for kind, a0, a1, b in spans
                                    if kind != "off" and b.ring in pl.ring_slow), 3),
        "ring_flux_l_min": [round(min(e.flux_l_min for e in events if e.on), 4),
                            round(max(e.flux_l_min for e in events if e.on), 4)],
        "placement": {"behind_m": settings.behind_m, "height_m": settings.height_m,
                      "lateral_m": settings.lateral_m},
        "time_ik_s": round(pl.timers["ik_s"], 3),
        "time_clearance_s": round(sum(float(b.stats["clearance"].elapsed_s) for b in pl.blocks
                                      if b.stats.get("clearance") is not None), 3),
        "time_solve_s": round(pl.timers["solve_s"], 3),
        "clearance_workers": settings.workers if pl._pool_used else 0,
        "time_timing_s": round(pl.timers["timing_s"], 3),
        "time_total_s": round(time.perf_counter() - t_start, 3),
    }
    plan = Plan(
        name=name or f"{getattr(task_plan, 'duct_name', 'duct')}-joint-plan",
        joints=JointSpec.from_cell(cell),
        t=t, q=Q, qd=qd,
        segments=tuple(segments),
        gun_events=tuple(events),
        made_by={"planner": "ductpaint.plans.jointplan", "robot": robot.urdf.name,
                 "settings": {"lambda": settings.ik.lam, "mode": settings.ik.mode,
                              "min_clearance_m": settings.min_clearance_m, "runup_deg": settings.runup_deg,
                              "boom_behind_inlet_m": settings.behind_m, "boom_height_m": settings.height_m,
                              "boom_lateral_m": settings.lateral_m, "slow_rings": settings.slow_rings}},
        figures=figures,
    )
    if settings.film and isinstance(duct, Duct) and hasattr(task_plan, "design_thickness_m"):
        # the honest film: the pattern as the joints turn it, not as the task plan asked for it
        t0 = time.perf_counter()
        try:
            c = predicted_film(plan, duct, process, robot, task_plan.design_thickness_m())
            figures["film_from_joints"] = {**film_figures(c), "time_s": round(time.perf_counter() - t0, 3)}
        except PlanError as exc:  # a figure, not a reason to refuse the plan (e.g. a duct shorter than its edge bands)
            figures["film_from_joints"] = {"error": str(exc)}
        else:
            _judge_film(c, duct, process, task_plan)
        figures["time_total_s"] = round(time.perf_counter() - t_start, 3)
    return plan


def _judge_film(c, duct: Duct, process, task_plan) -> None:
    """A joint plan whose own film leaves the process tolerance where the film is judged is not a plan: the
    refusal gives the spot and the task plan's film there (is it the rings or the arm?)."""
    bad = coating.out_of_tolerance(c, duct.length_m, process)
    if bad is None:
        return
    asked = coating.simulate_tasks(duct, task_plan, c.grid).film[bad["row"], bad["col"]]
    cause = ("the arm does not turn the pattern as the task plan asks" if abs(asked - 1.0) <= process.tolerance
             else "the rings themselves leave it thin or thick there")
    exc = PlanError(f"film from the joint plan: {coating.tolerance_text(bad, process)}; the task plan's own film "
                    f"there is {asked:.3f}: {cause}")
    exc.film = True
    raise exc


def _fk_figures(robot: Robot, spans, traj, slow: dict[int, float]) -> dict:
    """Nozzle position and spray-axis error of the final spline against the task, at ring samples and midway."""
    ep_k = ea_k = ep_m = ea_m = 0.0
    for (kind, a0, _a1, b) in spans:
        if kind != "ring":
            continue
        tk = a0 + b.t_rel * slow.get(b.ring, 1.0)
        for i in range(len(tk)):
            q = traj.position(float(tk[i]))
            T = robot.nozzle(q)
            ep_k = max(ep_k, float(np.linalg.norm(T.translation - b.path.P[i])))
            ea_k = max(ea_k, math.acos(min(1.0, float(np.dot(T.rotation[:, 2], b.path.A[i])))))
        # midway between knots against the task path's midpoints (chord middle, renormalised axis)
        for i in range(0, len(tk) - 1, 4):
            q = traj.position(0.5 * float(tk[i] + tk[i + 1]))
            T = robot.nozzle(q)
            pm = 0.5 * (b.path.P[i] + b.path.P[i + 1])
            am = unit(b.path.A[i] + b.path.A[i + 1])
            ep_m = max(ep_m, float(np.linalg.norm(T.translation - pm)))
            ea_m = max(ea_m, math.acos(min(1.0, float(np.dot(T.rotation[:, 2], am)))))
    return {"fk_pos_err_max_m": ep_k, "fk_axis_err_max_deg": math.degrees(ea_k),
            "fk_mid_pos_err_max_m": ep_m, "fk_mid_axis_err_max_deg": math.degrees(ea_m)}


__all__ = ["JointPlanSettings", "plan_joints"]
