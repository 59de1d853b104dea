"""The film by both models, from the plan and from an executed demo at full rate, for the reference and a
few family ducts.

    python bench/bench_film.py [--ducts duct-s,straight,narrow] [--cache DIR] [--no-demo] [--json]

Per duct: ``ductpaint plan`` (cached in ``DIR/<duct>/plan`` with a fingerprint of the duct, process and cell
files and the planner's source: planning takes about a minute a duct), then

- from the plan: the 1-D stroke model on the joint plan's FK at the knots (``ductpaint.plans.planfilm``, what the plan's
  ``film_from_joints`` says) and the 3-D model (``ductpaint.plans.spray3d``) on the spline every 4 ms cycle;
- from ``ductpaint demo --plan`` (virtual time, the whole job): the 1-D model on the 0.2 s state trace (what
  ``ductpaint report`` computed before the joint log), the 1-D model on every cycle's actual positions, and
  the 3-D model on every cycle's actual positions (what ``ductpaint report`` computes now);

each as +/− (largest deviations above and below the whole duct's mean), % of the wall within ±5 % and ±10 %
of the mean, the thinnest and thickest spot (s, θ) and the time the model took (wall and CPU seconds; the
3-D times include FK and the wall's set-up).
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ductpaint.cli import main as ductpaint  # noqa: E402
from ductpaint.cli.report import spray_record  # noqa: E402
from ductpaint.plans import coating, planfilm, spray3d  # noqa: E402
from ductpaint.plans.coating import SprayRecord, region_masks  # noqa: E402
from ductpaint.plans.planfile import load_plan  # noqa: E402
from ductpaint.plans.provenance import rebuild  # noqa: E402
from ductpaint.service.recordread import executed_poses, load_record, valve_record  # noqa: E402

CELL = ROOT / "config" / "cell.yaml"
PROCESS = ROOT / "config" / "process.yaml"


def duct_file(name: str) -> Path:
    return ROOT / "config" / f"{name}.yaml" if name == "duct-s" else ROOT / "config" / "family" / f"{name}.yaml"


def fingerprint(duct: Path) -> str:
    h = hashlib.sha256()
    for f in [duct, PROCESS, CELL, *sorted((ROOT / "plans").rglob("*.py")), *sorted((ROOT / "plans").rglob("*.urdf"))]:
        h.update(f.read_bytes())
    return h.hexdigest()


def cli(args: list[str]) -> dict:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = ductpaint([*args, "--json"])
    if rc != 0:
        raise SystemExit(f"bench: ductpaint {' '.join(args)} failed (exit {rc}): {out.getvalue()[:300]}")
    return json.loads(out.getvalue())


def planned(name: str, cache: Path) -> tuple[Path, float | None]:
    """The plan folder for duct ``name`` (planned now unless cached and current) and the planning time."""
    folder = cache / name / "plan"
    stamp = cache / name / "fingerprint"
    fp = fingerprint(duct_file(name))
    if stamp.is_file() and stamp.read_text() == fp and (folder / "manifest.yaml").is_file():
        return folder, None
    t0 = time.perf_counter()
    cli(["plan", "--duct", str(duct_file(name)), "--process", str(PROCESS), "--cell", str(CELL), "-o", str(folder)])
    stamp.write_text(fp)
    return folder, time.perf_counter() - t0


def figures(c, duct, process) -> dict:
    """+/− and shares within ±5 %, ±10 % of the whole duct's mean; the thinnest and thickest spots."""
    st = c.stats["whole"]
    mask = region_masks(c.grid, duct.length_m, process.edge_band_m)["whole"]
    f, a = c.film[mask] / st["mean"], c.grid.area[mask]
    out = {"dev_pos_pct": round(100 * st["dev_pos"], 2), "dev_neg_pct": round(100 * st["dev_neg"], 2),
           "within_5_pct": round(100 * float(np.sum(a[np.abs(f - 1) <= 0.05]) / a.sum()), 2),
           "within_10_pct": round(100 * float(np.sum(a[np.abs(f - 1) <= 0.10]) / a.sum()), 2)}
    if c.grid.periodic:
        out.update(spray3d.film_spots(c, duct.length_m, process.edge_band_m))
    return out


def timed(fn):
    w, c = time.perf_counter(), time.process_time()
    result = fn()
    return result, {"wall_s": round(time.perf_counter() - w, 2), "cpu_s": round(time.process_time() - c, 2)}


def full_rate_record(rec, robot) -> SprayRecord:
    """The 1-D model's input from the joint log: FK of every cycle's actual positions, the valve per cycle."""
    rows, meta = rec["joint_log"]
    q = np.where(np.isfinite(rows["q_act"]), rows["q_act"], rows["q_cmd"]).astype(float)
    valve, _ = valve_record(rec)
    dt = float(meta["period_s"])
    flux, on_s = spray3d.gun_share(rows["t"], dt, valve)
    origin, rot = spray3d.nozzle_frames(robot, q)
    return SprayRecord(rows["t"], origin, rot[:, :, 2], on_s > dt / 2, flux, rot[:, :, 0])


def bench_duct(name: str, cache: Path, demo: bool) -> dict:
    folder, plan_s = planned(name, cache)
    plan = load_plan(folder)
    duct, process, robot, design_m, _ = rebuild(plan.made_by)
    out: dict = {"duct": name, "planning_s": None if plan_s is None else round(plan_s, 1),
                 "gun_on_s": round(plan.gun_on_s(), 1)}
    wall, t_wall = timed(lambda: spray3d.Wall.for_duct(duct, process))
    c1, t1 = timed(lambda: planfilm.predicted_film(plan, duct, process, robot, design_m))
    out["plan_1d"] = {**figures(c1, duct, process), "time": t1}

    def plan3d():
        return spray3d.simulate(wall, spray3d.poses_from_plan(plan, robot), process, design_m)

    c3, t3 = timed(plan3d)
    t3 = {k: round(v + t_wall[k], 2) for k, v in t3.items()}
    out["plan_3d"] = {**figures(c3, duct, process), "time": t3}
    if not demo:
        return out
    runs = cache / name / "runs"
    d, t_demo = timed(lambda: cli(["demo", "--plan", str(folder), "--run-dir", str(runs), "--no-zenoh"]))
    out["demo"] = {"rings": f"{d['rings_painted']}/{d['rings_planned']}", "run_dir": d["run_dir"],
                   "time": t_demo}
    rec = load_record(Path(d["run_dir"]))
    ct, tt = timed(lambda: coating.simulate(duct, spray_record(rec, robot)[0], process, design_m))
    out["executed_1d_trace"] = {**figures(ct, duct, process), "time": tt}
    cf, tf = timed(lambda: coating.simulate(duct, full_rate_record(rec, robot), process, design_m))
    out["executed_1d_full_rate"] = {**figures(cf, duct, process), "time": tf}

    def exec3d():
        poses, _ = executed_poses(rec, robot, len(plan.joint_names))
        return spray3d.simulate(wall, poses, process, design_m)

    ce, te = timed(exec3d)
    te = {k: round(v + t_wall[k], 2) for k, v in te.items()}
    out["executed_3d"] = {**figures(ce, duct, process), "time": te}
    return out


ROWS = (("plan_1d", "plan, 1-D (joint FK at the knots)"), ("plan_3d", "plan, 3-D (spline every 4 ms)"),
        ("executed_1d_trace", "executed, 1-D on the 0.2 s trace"),
        ("executed_1d_full_rate", "executed, 1-D every cycle"), ("executed_3d", "executed, 3-D every cycle"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ducts", default="duct-s,straight,narrow", help="reference (duct-s) and family members")
    ap.add_argument("--cache", default=os.path.join(tempfile.gettempdir(), "ductpaint-bench-film"),
                    help="plan cache and run records")
    ap.add_argument("--no-demo", action="store_true", help="the plan's films only")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    cache = Path(args.cache)
    results = []
    for name in args.ducts.split(","):
        (cache / name).mkdir(parents=True, exist_ok=True)
        r = bench_duct(name, cache, not args.no_demo)
        results.append(r)
        if not args.json:
            print(f"{name}: gun on {r['gun_on_s']} s" + (f", planned in {r['planning_s']} s" if r["planning_s"] else
                                                         ", plan from the cache")
                  + (f", demo {r['demo']['rings']} rings in {r['demo']['time']['wall_s']} s" if "demo" in r else ""))
            for key, label in ROWS:
                if key not in r:
                    continue
                f = r[key]
                spots = "".join(f", {n} s {f[n]['s_m']:.3f} m θ {f[n]['theta_deg']:.1f}°"
                                for n in ("thinnest", "thickest") if n in f)
                print(f"  {label:<36} +{f['dev_pos_pct']:.2f} % / −{f['dev_neg_pct']:.2f} %, within ±5 % "
                      f"{f['within_5_pct']:.1f} %, ±10 % {f['within_10_pct']:.1f} %{spots}; "
                      f"{f['time']['wall_s']} s wall, {f['time']['cpu_s']} s CPU")
    if args.json:
        print(json.dumps({"ducts": results, "load_average": os.getloadavg()}))
    else:
        print(f"load average {', '.join(f'{x:.1f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
