"""Planner I figures: task-planning time, coating-simulation time, and the film of the ring methods.

    python bench/bench_planner1.py [--repeat N] [--out DIR] [--json]

Targets (issue 5): task planning of the reference duct under 10 s; coating simulation of the whole duct
on a 2 mm grid under 5 s; the simulated film of both passes within 6 % (largest deviation from the mean).
Timings are medians over N runs with the spread, and their ratio to a fixed numpy workload timed in the
same run (the machine's speed at the moment). The film is reported side by side for the ring methods:
normal planes without compensation, normal planes with speed compensation, wall-pitch planes, the chosen
method (wall-pitch planes + residual speed compensation), the chosen method without interlacing, and
wall-offset rings with and without speed compensation; plus a straight cylinder (the ideal flat case of the
interlacing model).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ductpaint.plans import coating  # noqa: E402
from ductpaint.plans.duct import load_duct, parse_duct  # noqa: E402
from ductpaint.plans.process import Process  # noqa: E402
from ductpaint.plans.tasks import plan_tasks  # noqa: E402

CASES = {
    "normal rings, no compensation": {"ring_method": "normal"},
    "normal rings, speed-compensated": {"ring_method": "normal-speed"},
    "wall-pitch planes": {"ring_method": "parallel"},
    "chosen: wall-pitch planes + speed": {"ring_method": "parallel-speed"},
    "chosen, without interlacing": {"ring_method": "parallel-speed", "interlacing": False},
    "wall-offset rings": {"ring_method": "offset"},
    "wall-offset rings + speed": {"ring_method": "offset-speed"},
}


def _baseline() -> float:
    a = np.random.default_rng(0).random(4_000_000)
    t = time.perf_counter()
    for _ in range(5):
        np.sqrt(a * a + 1.0).sum()
    return time.perf_counter() - t


def _timed(fn, repeat: int) -> tuple[list[float], object]:
    out, res = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        res = fn()
        out.append(time.perf_counter() - t)
    return out, res


def _stats(xs: list[float], base: float) -> dict:
    return {"median_s": round(statistics.median(xs), 3), "min_s": round(min(xs), 3), "max_s": round(max(xs), 3),
            "ratio_to_baseline": round(statistics.median(xs) / base, 1)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", help="folder for the coating maps (default: a temporary folder)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    duct = load_duct(ROOT / "config" / "duct-s.yaml")
    proc = Process()
    base = statistics.median(_baseline() for _ in range(3))
    plan_times, plan = _timed(lambda: plan_tasks(duct, proc), args.repeat)
    grid_times, grid = _timed(lambda: coating.WallGrid.for_duct(duct, 0.002), args.repeat)
    sim_times, _ = _timed(lambda: coating.simulate_tasks(duct, plan), args.repeat)
    out_dir = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_planner1_"))
    out_dir.mkdir(parents=True, exist_ok=True)
    films = {}
    for name, kw in CASES.items():
        p = plan_tasks(duct, Process(**kw))
        c = coating.simulate_tasks(duct, p, grid)
        slug = name.split(":")[0].replace(" ", "_").replace(",", "")
        coating.figure(c, out_dir / f"coating_{slug}.png", name)
        films[name] = {"max_dev_pct": round(100 * c.max_deviation(), 2), "regions": coating.table(c)}
    doc = ROOT / "config" / "duct-s.yaml"
    import yaml

    cyl = yaml.safe_load(doc.read_text())
    cyl["centreline"] = {"inlet_straight_m": 0.0, "bend_length_m": 2.0, "outlet_straight_m": 0.0, "offset_m": 0.0}
    cyl["outlet"] = {"corners_m": [[0.4, -0.4], [0.4, 0.4], [-0.4, 0.4], [-0.4, -0.4]], "corner_radii_m": [0.4] * 4}
    cyl["morph"] = {"start_m": 0.0, "end_m": 2.0}
    cd = parse_duct(cyl, "cylinder")
    cc = coating.simulate_tasks(cd, plan_tasks(cd, proc))
    films["ideal: straight cylinder, chosen"] = {"max_dev_pct": round(100 * cc.max_deviation(), 2),
                                                 "regions": coating.table(cc)}
    result = {
        "baseline_s": round(base, 4),
        "task_planning": {**_stats(plan_times, base), "target_s": 10.0, "rings": plan.figures["rings"],
                          "samples": plan.figures["samples"]},
        "coating_grid": {**_stats(grid_times, base), "cells": int(grid.s.size * grid.theta.size),
                         "spacing_m": grid.spacing_m},
        "coating_simulation": {**_stats(sim_times, base), "target_s": 5.0,
                               "grid": f"{grid.s.size} x {grid.theta.size}"},
        "film": films,
        "target_max_dev_pct": 6.0,
        "maps": str(out_dir),
    }
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"baseline numpy workload: {base * 1000:.1f} ms")
    tp = result["task_planning"]
    print(f"task planning: median {tp['median_s']:.2f} s (min {tp['min_s']:.2f}, max {tp['max_s']:.2f}; "
          f"{tp['ratio_to_baseline']}x baseline), {tp['rings']} rings, {tp['samples']} samples; target < 10 s")
    cs, cg = result["coating_simulation"], result["coating_grid"]
    print(f"coating simulation ({cs['grid']} cells of <= 2 mm): median {cs['median_s']:.2f} s (min "
          f"{cs['min_s']:.2f}, max {cs['max_s']:.2f}; {cs['ratio_to_baseline']}x baseline), grid set-up "
          f"{cg['median_s']:.2f} s; target < 5 s")
    print("simulated film, both passes (deviation from the region's mean; whole duct between the edge bands):")
    for name, f in films.items():
        w = f["regions"][-1]
        print(f"  {name:38s} +{w['dev_pos_pct']:5.2f}% / -{w['dev_neg_pct']:5.2f}%   in ±10 %: "
              f"{w['in_tolerance_pct']:6.2f}%")
    print(f"maps in {out_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
