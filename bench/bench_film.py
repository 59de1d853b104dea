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

A demo whose job does not end done (a fault) is reported as failed, with its summary, and the bench goes on to
the next duct.

With the demo, a pause mid-ring (``--pause-ring``, default the ring whose spray-centre path curves most within
the wall; paused 60 % along it, resumed 3 s later; the demo runs to the end of that ring): where the valve
closed and where it reopened (the spray centre on the wall from the commanded positions of the joint log at
the valve's changes: command time plus the valve delays), their distance on the wall and along the nozzle
path, the nozzle's speed at both, and the whole duct's 3-D film with that ring painted as the paused run
painted it instead of as the full run did (the joint within the same +/−).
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


def bench_duct(name: str, cache: Path, demo: bool, pause: str | None = None) -> dict:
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
    done = cache / name / "demo.json"  # the demo of this very plan, kept (a whole job takes minutes)
    fp = (cache / name / "fingerprint").read_text()
    kept = json.loads(done.read_text()) if done.is_file() else {}
    if kept.get("fingerprint") == fp and Path(kept["demo"]["run_dir"]).is_dir():
        d, t_demo = kept["demo"], kept["time"]
    else:
        try:
            d, t_demo = timed(lambda: cli(["demo", "--plan", str(folder), "--run-dir", str(runs), "--no-zenoh"]))
        except SystemExit as exc:  # a job that did not end done (a fault): reported, the other ducts still run
            out["demo"] = {"failed": str(exc)[:600]}
            return out
        done.write_text(json.dumps({"fingerprint": fp, "demo": d, "time": t_demo}))
    out["demo"] = {"rings": f"{d['rings_painted']}/{d['rings_planned']}", "run_dir": d["run_dir"],
                   "time": t_demo}
    rec = load_record(Path(d["run_dir"]))
    pause_ring = None if pause in (None, "none") else (most_curved_ring(plan, robot, duct) if pause == "auto"
                                                       else int(pause))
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
    if pause_ring is not None:
        out["pause"] = bench_pause(plan, folder, cache / name, rec, robot, wall, duct, process, design_m, ce,
                                   pause_ring)
    return out


def most_curved_ring(plan, robot, duct) -> int:
    """The ring whose spray-centre path curves most within the wall (the largest geodesic curvature at its
    knots, from the plan's FK)."""
    best, ring = -1.0, plan.rings[0].ring
    for seg in plan.rings:
        k = np.flatnonzero((plan.t >= seg.t_start) & (plan.t <= seg.t_end))
        origin, rot = spray3d.nozzle_frames(robot, plan.q[k])
        spot = origin + rot[:, :, 2] * coating._ray_to_wall(duct, origin, rot[:, :, 2], 0.16)[:, None]
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(spot, axis=0), axis=1))])
        tan = np.gradient(spot, arc, axis=0)
        tan /= np.linalg.norm(tan, axis=1, keepdims=True)
        kg = float(np.abs(np.sum(np.gradient(tan, arc, axis=0) * rot[:, :, 0], axis=1)).max())
        if kg > best:
            best, ring = kg, seg.ring
    return ring


def ring_window(rec, ring: int) -> tuple[float, float]:
    """Job times of a ring's start and done events in a run record."""
    ev = rec["events"]
    t0 = next(e["t"] for e in ev if e.get("kind") == "ring_start" and e.get("ring") == ring)
    t1 = next(e["t"] for e in ev if e.get("kind") == "ring_done" and e.get("ring") == ring)
    return float(t0), float(t1)


def bench_pause(plan, folder: Path, cache: Path, rec, robot, wall, duct, process, design_m, full, ring) -> dict:
    seg = next(r for r in plan.rings if r.ring == ring)
    t_start, _ = ring_window(rec, ring)
    start_plan = next(e["plan_time"] for e in rec["events"] if e.get("kind") == "ring_start" and e.get("ring") == ring)
    t_pause = t_start + 0.6 * (seg.t_end - seg.t_start) + (seg.t_start - float(start_plan))
    script = cache / "pause.txt"
    script.write_text(f"{t_pause:.3f} pause\n{t_pause + 3:.3f} resume\n")
    d, t_demo = timed(lambda: cli(["demo", "--plan", str(folder), "--run-dir", str(cache / "runs-pause"), "--no-zenoh",
                                   "--script", str(script), "--until", f"{seg.t_end + 1.0:.3f}"]))
    prec = load_record(Path(d["run_dir"]))
    rows, _ = prec["joint_log"]
    valve, _ = valve_record(prec)
    paused_at = next(e["t"] for e in prec["events"] if e.get("kind") == "state" and e.get("state") == "paused")
    close = max(v[0] for v in valve if not v[1] and v[0] < paused_at)
    reopen = min(v[0] for v in valve if v[1] and v[0] > paused_at)
    t = rows["t"].astype(float)
    q = rows["q_cmd"].astype(float)

    def at(x: float):
        qx = np.array([np.interp(x, t, q[:, i]) for i in range(q.shape[1])])
        m = robot.nozzle(qx)
        ax = m.rotation[:, 2]
        lam = coating._ray_to_wall(duct, m.translation[None], ax[None], process.standoff_m)[0]
        return m.translation + lam * ax, m.translation.copy()

    def speed(x: float) -> float:
        return float(np.linalg.norm(at(x + 0.002)[1] - at(x - 0.002)[1]) / 0.004)

    (w_close, n_close), (w_open, n_open) = at(close), at(reopen)
    # the ring as the paused run painted it against the full run's, in the whole duct's film
    a0, a1 = ring_window(rec, ring)
    b0, b1 = ring_window(prec, ring)
    full_poses, _ = executed_poses(rec, robot, len(plan.joint_names))
    paused_poses, _ = executed_poses(prec, robot, len(plan.joint_names))

    def part(p, lo, hi):
        k = (p.t >= lo - 1.0) & (p.t <= hi + 1.0)
        return spray3d.Poses(p.t[k], p.origin[k], p.rotation[k], p.flux_l_min[k], p.dt[k])

    h_full = spray3d.deposit(wall, part(full_poses, a0, a1), process)
    h_paused = spray3d.deposit(wall, part(paused_poses, b0, b1), process)
    joined = coating.Coating(wall.grid, full.thickness_m + h_paused - h_full, design_m)
    for region, mask in region_masks(wall.grid, duct.length_m, process.edge_band_m).items():
        joined.stats[region] = coating.statistics(joined.film, wall.grid.area, mask, process.tolerance)
    return {"ring": ring, "script": script.read_text().strip().replace("\n", "; "), "time": t_demo,
            "close_t": round(close, 4), "reopen_t": round(reopen, 4),
            "gap_wall_mm": round(1e3 * float(np.linalg.norm(w_open - w_close)), 3),
            "gap_nozzle_mm": round(1e3 * float(np.linalg.norm(n_open - n_close)), 3),
            "nozzle_speed_close_mm_s": round(1e3 * speed(close), 1),
            "nozzle_speed_reopen_mm_s": round(1e3 * speed(reopen), 1),
            "film_with_joint": figures(joined, duct, process)}


ROWS = (("plan_1d", "plan, 1-D (joint FK at the knots)"), ("plan_3d", "plan, 3-D (spline every 4 ms)"),
        ("executed_1d_trace", "executed, 1-D on the 0.2 s trace"),
        ("executed_1d_full_rate", "executed, 1-D every cycle"), ("executed_3d", "executed, 3-D every cycle"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ducts", default="duct-s,straight,narrow", help="reference (duct-s) and family members")
    ap.add_argument("--cache", default=os.path.join(tempfile.gettempdir(), "ductpaint-bench-film"),
                    help="plan cache and run records")
    ap.add_argument("--no-demo", action="store_true", help="the plan's films only")
    ap.add_argument("--pause-ring", default="auto",
                    help="with the demo: the ring paused mid-way for the resume figures (auto: the most curved "
                         "one, of the first duct only; none: no pause run)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    cache = Path(args.cache)
    results = []
    for i, name in enumerate(args.ducts.split(",")):
        (cache / name).mkdir(parents=True, exist_ok=True)
        r = bench_duct(name, cache, not args.no_demo, args.pause_ring if i == 0 else None)
        results.append(r)
        if not args.json:
            print(f"{name}: gun on {r['gun_on_s']} s" + (f", planned in {r['planning_s']} s" if r["planning_s"] else
                                                         ", plan from the cache")
                  + (f", demo {r['demo']['rings']} rings in {r['demo']['time']['wall_s']} s"
                     if "rings" in r.get("demo", {}) else ""))
            if "failed" in r.get("demo", {}):
                print(f"  the demo FAILED: {r['demo']['failed']}")
            for key, label in ROWS:
                if key not in r:
                    continue
                f = r[key]
                spots = "".join(f", {n} s {f[n]['s_m']:.3f} m θ {f[n]['theta_deg']:.1f}°"
                                for n in ("thinnest", "thickest") if n in f)
                print(f"  {label:<36} +{f['dev_pos_pct']:.2f} % / −{f['dev_neg_pct']:.2f} %, within ±5 % "
                      f"{f['within_5_pct']:.1f} %, ±10 % {f['within_10_pct']:.1f} %{spots}; "
                      f"{f['time']['wall_s']} s wall, {f['time']['cpu_s']} s CPU")
            if "pause" in r:
                p, f = r["pause"], r["pause"]["film_with_joint"]
                print(f"  pause mid-ring {p['ring']} ({p['script']}): the valve reopens {p['gap_wall_mm']} mm on the "
                      f"wall ({p['gap_nozzle_mm']} mm of nozzle path) from where it closed; nozzle "
                      f"{p['nozzle_speed_close_mm_s']} mm/s at the close, {p['nozzle_speed_reopen_mm_s']} mm/s at the "
                      f"reopening; whole duct with the joint +{f['dev_pos_pct']:.2f} % / −{f['dev_neg_pct']:.2f} %")
    if args.json:
        print(json.dumps({"ducts": results, "load_average": os.getloadavg()}))
    else:
        print(f"load average {', '.join(f'{x:.1f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
