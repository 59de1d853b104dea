"""The jog's cost in the control cycle: ``Job.update`` while jogging a joint (Ruckig's velocity interface plus the
brake computed whole before each step) and the nozzle (plus the Jacobian's solve every 10 cycles) against
``Job.update`` of the same job at rest in ``ready``, in the same run.

    python bench/bench_jog.py [--cycles N] [--json]

Plain job updates with fed-back positions (no bus), timed in the thread's CPU time (a loaded machine's
preemptions left out): the compute the jog adds to a cycle of the 4 ms budget.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ductpaint.cell import load_cell  # noqa: E402
from ductpaint.streamer.interface import Command, Inputs  # noqa: E402
from ductpaint.streamer.job import Job  # noqa: E402


def _update_times(job: Job, cycles: int, jog: dict | None) -> np.ndarray:
    out = np.zeros(cycles)
    q = job.q_cmd.copy()
    fe = np.zeros_like(q)
    for k in range(cycles):
        t = job.t + job.period_s
        cmds = [Command("jog", {**jog, "direction": 1 if (k // 2000) % 2 == 0 else -1,
                                "speed_percent": 100})] if jog and k % 25 == 0 else []
        t0 = time.thread_time()  # CPU time of this thread: a shared machine's preemptions left out
        o = job.update(Inputs(t, q, fe, True, False, (), cmds))
        out[k] = time.thread_time() - t0
        q = o.positions
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=20_000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    cell = load_cell(ROOT / "config" / "cell.yaml")
    job = Job(cell)
    q0 = np.array([0.5 * (j.position_min + j.position_max) for j in cell.joints])
    job.update(Inputs(0.0, q0, np.zeros(len(q0)), False, False, (), [Command("enable")]))
    job.update(Inputs(0.004, q0, np.zeros(len(q0)), True, False))
    assert job.state == "ready", job.state
    rest = _update_times(job, args.cycles, None)
    jog = _update_times(job, args.cycles, {"joint": "j4"})
    nozzle = _update_times(job, args.cycles, {"axis": "spray"})
    assert not job.faults and job.limit_violations == 0, job.faults

    def fig(a: np.ndarray) -> dict[str, float]:
        return {"p50_us": float(np.percentile(a, 50) * 1e6), "p99_us": float(np.percentile(a, 99) * 1e6),
                "max_us": float(a.max() * 1e6)}

    res = {"cycles": args.cycles, "ready": fig(rest), "jogging": fig(jog), "nozzle_jog": fig(nozzle),
           "ratio_p50": float(np.percentile(jog, 50) / np.percentile(rest, 50)),
           "jogging_p99_share_of_4ms": float(np.percentile(jog, 99) / cell.period_s)}
    if args.json:
        print(json.dumps(res))
    else:
        print(f"Job.update CPU time, {args.cycles} cycles each: ready p50 {res['ready']['p50_us']:.1f} µs, p99 "
              f"{res['ready']['p99_us']:.1f} µs; jogging p50 {res['jogging']['p50_us']:.1f} µs, p99 "
              f"{res['jogging']['p99_us']:.1f} µs, max {res['jogging']['max_us']:.0f} µs "
              f"(×{res['ratio_p50']:.1f} at p50; p99 = {res['jogging_p99_share_of_4ms'] * 100:.2f} % of the "
              f"{cell.period_s * 1e3:g} ms cycle); nozzle jog along the spray axis p50 "
              f"{res['nozzle_jog']['p50_us']:.1f} µs, p99 {res['nozzle_jog']['p99_us']:.1f} µs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
