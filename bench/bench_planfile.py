"""Plan load + validation time for a 30-minute plan at 100 waypoints per second (target: under 0.5 s).

    python bench/bench_planfile.py [--repeat N] [--json]

Prints the median and the spread over N loads of the same plan folder, with the time of a bare
``numpy.load`` of the same arrays as the baseline measured in the same run.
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

from ductpaint.cell import load_cell  # noqa: E402
from ductpaint.plans.planfile import load_plan  # noqa: E402
from ductpaint.plans.planwrite import arrays_path, save_plan  # noqa: E402
from ductpaint.plans.synthetic import synthetic_plan  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    cell = load_cell(ROOT / "config" / "cell.yaml")
    plan = synthetic_plan(cell, duration_s=1800.0, rate_hz=100.0, rings=140)
    with tempfile.TemporaryDirectory() as tmp:
        folder = save_plan(plan, Path(tmp) / "long")
        load_plan(folder, cell)  # warm the page cache and imports
        loads, bare = [], []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            with np.load(arrays_path(folder)) as z:
                _ = [z[k] for k in z.files]
            bare.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            load_plan(folder, cell)
            loads.append(time.perf_counter() - t0)
        size = arrays_path(folder).stat().st_size
    q = statistics.quantiles(loads, n=10)
    result = {
        "samples": int(plan.t.shape[0]),
        "joints": len(plan.joints),
        "arrays_mb": size / 1e6,
        "load_median_s": statistics.median(loads),
        "load_p10_s": q[0],
        "load_p90_s": q[-1],
        "load_max_s": max(loads),
        "bare_numpy_load_median_s": statistics.median(bare),
        "ratio_to_bare": statistics.median(loads) / statistics.median(bare),
        "target_s": 0.5,
    }
    if args.json:
        print(json.dumps(result))
    else:
        print(f"30-min plan, {result['samples']} samples x {result['joints']} joints ({result['arrays_mb']:.1f} MB)")
        print(f"load + validate: median {result['load_median_s'] * 1e3:.0f} ms (p10 {q[0] * 1e3:.0f}, "
              f"p90 {q[-1] * 1e3:.0f}, max {result['load_max_s'] * 1e3:.0f}) over {args.repeat} loads; "
              f"target < 500 ms")
        print(f"bare numpy.load of the same arrays: median {result['bare_numpy_load_median_s'] * 1e3:.0f} ms "
              f"(validation costs {result['ratio_to_bare']:.1f}x the bare load)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
