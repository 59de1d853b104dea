"""``ductpaint report RUN_DIR --mcap``: how fast a run record converts, and how large the MCAP file is.

    python bench/bench_mcap.py [--seconds 60] [--json]

Runs ``ductpaint demo`` (virtual time, no Zenoh) on a synthetic plan of ``--seconds`` of plan time, converts
its record with :func:`ductpaint.service.mcaprecord.write_mcap` and prints the CAN frames and messages
written, the conversion's wall and CPU time (CPU a frame: what a loaded machine does not change), and the
sizes of the record and of the MCAP file.
A job's can.log holds about 23 frames a cycle (250 cycles a second), so the CAN channel is most of the work.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from ductpaint.cell import load_cell
from ductpaint.cli import main as cli
from ductpaint.plans.planwrite import save_plan
from ductpaint.plans.synthetic import synthetic_plan
from ductpaint.service.mcaprecord import write_mcap

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="plan time of the synthetic job [s]")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cell = load_cell(ROOT / "config" / "cell.yaml")
        plan = save_plan(synthetic_plan(cell, duration_s=args.seconds, rings=max(1, round(args.seconds / 20))),
                         tmp / "plan")
        if cli(["demo", "--no-zenoh", "--json", "--plan", str(plan), "--run-dir", str(tmp / "runs")]) != 0:
            return 1
        (folder,) = (tmp / "runs").iterdir()
        t0, c0 = time.perf_counter(), time.process_time()
        result = write_mcap(folder, tmp / "run.mcap")
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        frames = result["channels"]["/ductpaint/can"]
        row = {"plan_s": args.seconds, "can_frames": frames, "messages": sum(result["channels"].values()),
               "convert_s": round(wall, 2), "convert_cpu_s": round(cpu, 2),
               "cpu_us_per_frame": round(cpu / frames * 1e6),
               "record_mb": round(sum(f.stat().st_size for f in folder.iterdir()) / 1e6, 2),
               "mcap_mb": round((tmp / "run.mcap").stat().st_size / 1e6, 2), "skipped": len(result["skipped"])}
    if args.json:
        print(json.dumps(row))
    else:
        print(f"{row['plan_s']:g} s of plan: {frames} CAN frames, {row['messages']} messages in "
              f"{row['convert_s']} s wall, {row['convert_cpu_s']} s CPU ({row['cpu_us_per_frame']} µs CPU a frame); "
              f"record {row['record_mb']} MB, "
              f"MCAP {row['mcap_mb']} MB (zstd chunks)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
