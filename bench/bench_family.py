"""The duct family: how much of the envelope plans, how well and how fast.

    python bench/bench_family.py [--n N] [--seed S] [--named] [--place nominal|auto] [--jobs J] [--json]
    python bench/bench_family.py --ducts config/duct-s.yaml --repeat 3 --jobs 1   # one duct's planning time

Plans N ducts drawn by ``ductpaint.plans.family.sample(N, S)`` (``--named``: the named members of config/family/
and the reference instead) as ``ductpaint plan`` does (task plan, then ``ductpaint.plans.placement.plan``), J at a
time in separate processes (default 2: this machine's cores; each plan then checks its clearance in its
own process; ``--jobs 1`` plans one duct at a time with the clearance in a second process, as ``ductpaint
plan`` does: the planning time a user sees). Per duct: planned or refused (the reason), planning time,
least clearance, the film from the joint plan's own FK (+/−, whole wall), the worst
velocity/acceleration/jerk ratio to the cell's limits, the slowed rings and the extra time they cost, and
where the planner needed more than one attempt, each with its time and why it was refused. The summary:
the planned fraction, how many meet the targets (clearance ≥ 25 mm, film within ±6 %), median and worst
planning time. With ``--json`` each duct's row also goes to stderr (one JSON line) as it is done.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ductpaint.cell import load_cell  # noqa: E402
from ductpaint.plans import family  # noqa: E402
from ductpaint.plans.errors import PlanError  # noqa: E402

CELL = ROOT / "config" / "cell.yaml"
FILM_TARGET, CLEARANCE_TARGET = 0.06, 0.025


def worst_ratio(plan, cell) -> dict:
    """The largest |v|, |a|, |j| over the cell's limit on the plan's spline, with its joint and kind."""
    from ductpaint.plans.jointplan import _peaks_in

    traj = plan.trajectory()
    lim = [np.array([getattr(j, k) for j in cell.joints]) for k in ("velocity_max", "acceleration_max", "jerk_max")]
    _, _, _, _, ratio, joint, limit, _ = _peaks_in(traj, [("all", float(plan.t[0]), float(plan.t[-1]), None)],
                                                   *lim)[0]
    return {"ratio": round(ratio, 4), "joint": cell.joints[joint].name, "limit": limit}


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)  # the clearance workers, once they have ended
    return ru.ru_utime + ru.ru_stime


def plan_one(path: str, place: str, workers: int) -> dict:
    from ductpaint.plans.duct import load_duct
    from ductpaint.plans.jointplan import JointPlanSettings
    from ductpaint.plans.placement import plan
    from ductpaint.plans.process import load_process
    from ductpaint.plans.tasks import check_flux, plan_tasks

    cell = load_cell(CELL)
    process = load_process(None)
    t0, c0, k0 = time.perf_counter(), time.process_time(), _children_cpu()
    row: dict = {"duct": Path(path).stem}
    try:
        duct = load_duct(path, standoff_m=process.standoff_m)
        tasks = plan_tasks(duct, process)
        check_flux(tasks, cell)
        p = plan(tasks, duct, cell, process, place=place, settings=JointPlanSettings(workers=workers))
    except PlanError as exc:
        row.update(planned=False, reason=str(exc), time_s=round(time.perf_counter() - t0, 1),
                   cpu_s=round(time.process_time() - c0 + _children_cpu() - k0, 1))
        return row
    f = p.figures
    film = f.get("film_from_joints", {})
    row.update(
        planned=True, time_s=round(time.perf_counter() - t0, 1),
        # CPU seconds of the plan and its clearance process: what the load of a shared machine does not change
        cpu_s=round(time.process_time() - c0 + _children_cpu() - k0, 1),
        min_clearance_mm=round(1000 * f["min_clearance_m"], 1),
        film_pos_pct=round(100 * film["dev_pos"], 2) if "dev_pos" in film else None,
        film_neg_pct=round(100 * film["dev_neg"], 2) if "dev_neg" in film else None,
        worst=worst_ratio(p, cell), slowed_rings=len(f["slowed_rings"]),
        slowest=max(f["slowed_rings"].values(), default=1.0), extra_s=f["slowed_extra_s"],
        duration_s=f["duration_s"], attempts=len(f["attempts"]), placement=f["placement"],
        tried=[f"{a['what']} ({a['time_s']} s): " + ("planned" if a.get("planned") else a["refused"][:80])
               for a in f["attempts"]],
    )
    row["meets_targets"] = bool(row["min_clearance_mm"] >= 1000 * CLEARANCE_TARGET and row["film_pos_pct"] is not None
                                and max(row["film_pos_pct"], row["film_neg_pct"]) <= 100 * FILM_TARGET)
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--named", action="store_true", help="the named members and the reference instead")
    ap.add_argument("--ducts", nargs="+", help="these duct files instead")
    ap.add_argument("--repeat", type=int, default=1, help="plan every duct this many times (times: median)")
    ap.add_argument("--place", choices=("nominal", "auto"), default="nominal")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if args.ducts:
            paths = [str(Path(p).resolve()) for p in args.ducts]
        elif args.named:
            paths = [str(ROOT / "config" / "duct-s.yaml")]
            paths += [str(ROOT / "config" / "family" / f"{n}.yaml") for n in family.NAMED]
        else:
            docs = family.sample(args.n, args.seed, tmp)
            paths = [str(Path(tmp) / f"{d['name']}.yaml") for d in docs]
        paths = [p for p in paths for _ in range(args.repeat)]
        load0 = os.getloadavg()
        t0 = time.perf_counter()
        rows = []
        with concurrent.futures.ProcessPoolExecutor(args.jobs) as pool:
            # one job at a time: each plan checks clearance in a second process, as `ductpaint plan` does
            futs = {pool.submit(plan_one, p, args.place, 1 if args.jobs == 1 else 0): p for p in paths}
            for fut in concurrent.futures.as_completed(futs):
                row = fut.result()
                rows.append(row)
                if not args.json:
                    print(_line(row), flush=True)
                else:  # progress: each duct's row as it is done (a long run stopped early keeps its rows)
                    print(json.dumps(row), file=sys.stderr, flush=True)
        wall = time.perf_counter() - t0
        load1 = os.getloadavg()
    rows.sort(key=lambda r: r["duct"])
    planned = [r for r in rows if r["planned"]]
    times = [r["time_s"] for r in rows]
    summary = {
        "ducts": len(rows), "planned": len(planned), "planned_fraction": round(len(planned) / len(rows), 3),
        "meets_targets": sum(bool(r.get("meets_targets")) for r in rows),
        "median_time_s": round(statistics.median(times), 1), "worst_time_s": max(times),
        "wall_s": round(wall, 1), "jobs": args.jobs, "place": args.place,
        "seed": None if args.named or args.ducts else args.seed,
        "load_average_1min": [round(load0[0], 2), round(load1[0], 2)],
    }
    if args.repeat > 1:
        summary["time_s_by_duct"] = {d: sorted(r["time_s"] for r in rows if r["duct"] == d)
                                     for d in sorted({r["duct"] for r in rows})}
        summary["cpu_s_by_duct"] = {d: sorted(r["cpu_s"] for r in rows if r["duct"] == d)
                                    for d in sorted({r["duct"] for r in rows})}
    if args.json:
        print(json.dumps({"rows": rows, "summary": summary}, indent=1))
    else:
        print(f"planned {summary['planned']}/{summary['ducts']} ({100 * summary['planned_fraction']:.0f} %), "
              f"{summary['meets_targets']} meet clearance >= 25 mm and film within ±6 %; planning time median "
              f"{summary['median_time_s']} s, worst {summary['worst_time_s']} s ({args.jobs} at a time, "
              f"{summary['wall_s']} s in all; load average {summary['load_average_1min'][0]} at the start, "
              f"{summary['load_average_1min'][1]} at the end)")
        for d, ts in summary.get("time_s_by_duct", {}).items():
            cpu = summary["cpu_s_by_duct"][d]
            print(f"{d}: planning time median {statistics.median(ts)} s of {ts}; CPU median "
                  f"{statistics.median(cpu)} s of {cpu}")
    return 0


def _line(r: dict) -> str:
    if not r["planned"]:
        return f"{r['duct']:>16}  refused  {r['time_s']:6.1f} s  {r['reason']}"
    w = r["worst"]
    return (f"{r['duct']:>16}  planned  {r['time_s']:6.1f} s (CPU {r['cpu_s']:.1f} s)  "
            f"clearance {r['min_clearance_mm']:6.1f} mm  film "
            f"+{r['film_pos_pct']}/-{r['film_neg_pct']} %  worst {w['ratio']:.3f} ({w['joint']} {w['limit']})  "
            f"slowed {r['slowed_rings']} (up to {r['slowest']:.2f}x, +{r['extra_s']:.1f} s)  "
            f"attempts {r['attempts']}{'' if r['meets_targets'] else '  MISSES TARGET'}"
            + "".join(f"\n{'':>18}{t}" for t in r["tried"] if r["attempts"] > 1))


if __name__ == "__main__":
    raise SystemExit(main())
