"""Planner II figures on the reference duct: planning time, IK and clearance rates, FK of the final plan
against the task plan, minimum clearance, and the paper's claim (with vs without the intertwining term).

    python bench/bench_planner2.py [--json] [--quick]

The whole-plan time is wall-clock on this machine (shared cores: compare with the baseline printed in the
same run, the task planner's time). ``--quick`` runs the comparison on fewer rings.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ductpaint.cell import load_cell  # noqa: E402
from ductpaint.plans.duct import load_duct  # noqa: E402
from ductpaint.plans.errors import PlanError  # noqa: E402
from ductpaint.plans.ik import IKSettings  # noqa: E402
from ductpaint.plans.jointplan import plan_joints  # noqa: E402
from ductpaint.plans.jointsolve import JointPlanSettings, Planner  # noqa: E402
from ductpaint.plans.planfile import load_plan  # noqa: E402
from ductpaint.plans.planwrite import save_plan  # noqa: E402
from ductpaint.plans.process import load_process  # noqa: E402
from ductpaint.plans.tasks import plan_tasks  # noqa: E402


def _compare(tp, duct, cell, rings: int) -> dict:
    """The first ``rings`` ring blocks chained, per null-space mode: clearance and key-point distances."""
    out = {}
    for mode in ("intertwining", "posture", "none"):
        st = JointPlanSettings(ik=IKSettings(mode=mode), check_clearance=False)
        pl = Planner(tp, duct, cell, math.degrees(tp.process.hose_limit_rad), st, None)
        from ductpaint.plans.clearance import Clearance
        from ductpaint.plans.jointsolve import seed
        from ductpaint.plans.ringpath import ring_blocks

        blocks = ring_blocks(tp, st.runup_deg)
        keep = []
        n_ring = 0
        for b in blocks:
            keep.append(b)
            if b.kind == "runout":
                n_ring += 1
                if n_ring >= rings:
                    break
        q = seed(pl.robot, float(tp.roll[0]))
        first = keep[0].path.target(0)
        q = pl.ik.reach(q, first)
        q = pl.ik.relax(q, first, iters=st.relax_steps)
        t0 = time.perf_counter()
        failed = None
        for i, b in enumerate(keep):
            q = pl._track(pl.ik, q, b, hold_first=i > 0)
            if b.stats["pos_err_m"] > 5e-4 or b.stats["axis_err_rad"] > math.radians(0.5):
                failed = f"ring {b.ring} ({b.kind}): IK error {b.stats['pos_err_m'] * 1000:.1f} mm"
                break
        dt = time.perf_counter() - t0
        cl = Clearance(pl.robot, duct, pl.centreline)
        per_ring, dist_sum, collided = [], [], 0
        for b in keep:
            if b.kind != "ring" or b.Q is None:
                continue
            res = cl.check(b.Q)
            per_ring.append(float(res.min_m.min()))
            collided += int(res.min_m.min() < 0.025)
            dist_sum.append(np.mean([pl.G.distances(qq).sum() for qq in b.Q[::10]]))
        out[mode] = {
            "rings": len(per_ring),
            "min_clearance_m": round(min(per_ring), 4) if per_ring else None,
            "rings_below_25mm": collided,
            "keypoint_distance_sum_m": round(float(np.mean(dist_sum)), 3) if dist_sum else None,
            "ik_s": round(dt, 2),
            "failed": failed,
        }
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--quick", action="store_true", help="compare on 6 rings instead of pass A (19)")
    ap.add_argument("--compare-rings", type=int, default=19, help="rings chained in the comparison (38: both passes)")
    args = ap.parse_args(argv)
    duct = load_duct(ROOT / "config" / "duct-s.yaml")
    process = load_process(ROOT / "config" / "process.yaml")
    cell = load_cell(ROOT / "config" / "cell.yaml")
    t0 = time.perf_counter()
    tp = plan_tasks(duct, process)
    t_tasks = time.perf_counter() - t0
    fig: dict = {"task_plan_s": round(t_tasks, 2), "task_samples": int(tp.t.size), "rings": len(tp.rings)}
    t0 = time.perf_counter()
    try:
        plan_joints(tp, duct, cell, process, settings=JointPlanSettings(slow_rings=False))
        fig["strict_plan"] = "ok"
    except PlanError as exc:
        fig["strict_plan"] = f"refused: {exc}"[:400]
    fig["strict_plan_s"] = round(time.perf_counter() - t0, 2)
    t0 = time.perf_counter()
    plan = plan_joints(tp, duct, cell, process, settings=JointPlanSettings(slow_rings=True))
    fig["joint_plan_s"] = round(time.perf_counter() - t0, 2)
    fig["whole_plan_s"] = round(fig["joint_plan_s"] + t_tasks, 2)
    f = plan.figures
    fig["ik_steps_per_s"] = round(f["ik_steps"] / max(f["time_ik_s"], 1e-9))
    fig["clearance_queries_per_s"] = round(f["clearance_queries"] / max(f["time_clearance_s"], 1e-9))
    for k in ("knots", "duration_s", "min_clearance_m", "fk_pos_err_max_m", "fk_axis_err_max_deg",
              "fk_mid_pos_err_max_m", "fk_mid_axis_err_max_deg", "pattern_roll_dev_max_deg", "hose_twist_deg",
              "slowed_rings", "time_ik_s", "time_clearance_s", "time_timing_s"):
        fig[k] = f[k]
    # the film: as the task plan asks for it, and as the joint plan's FK paints it (pattern roll included)
    from ductpaint.plans.coating import simulate_tasks
    from ductpaint.plans.planfilm import film_figures

    fig["film_task_plan"] = film_figures(simulate_tasks(duct, tp))
    fig["film_from_joints"] = f.get("film_from_joints")
    out = Path("/tmp/ductpaint-bench-planner2-plan")
    save_plan(plan, out)
    load_plan(out, cell)
    fig["plan_loads_against_cell"] = True
    fig["targets"] = {
        "whole_plan_under_30_s": fig["whole_plan_s"] < 30.0,
        "fk_nozzle_le_0.5_mm": f["fk_pos_err_max_m"] <= 5e-4,
        "fk_axis_le_0.5_deg": f["fk_axis_err_max_deg"] <= 0.5,
        "min_clearance_ge_25_mm": f["min_clearance_m"] >= 0.025,
        "film_from_joints_within_6_pct": f["film_from_joints"] is not None
        and max(f["film_from_joints"]["dev_pos"], f["film_from_joints"]["dev_neg"]) <= 0.06,
    }
    fig["with_vs_without_intertwining"] = _compare(tp, duct, cell, 6 if args.quick else args.compare_rings)
    if args.json:
        print(json.dumps(fig))
    else:
        for k, v in fig.items():
            print(f"{k:32s} {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
