"""The 3-D film of task plans with the spray axis on the wall normal and tilted for the rings' curvature within
the wall (plans/tasks.py spray_pose), for the reference, named family members and drawn ducts.

    python bench/bench_tilt.py [--ducts duct-s,narrow,down] [--sample N] [--seed S] [--json]

Per duct: ``plan_tasks`` with ``tilt_max_rad`` 0 and the process file's, each film by the 3-D model
(``spray3d.simulate`` on the task plan, the nozzle every 4 ms as planned): +/− over the whole duct and the
largest tilt. No joint plan (a minute or more a duct): the film the rings and the tilt make, before
Planner II's pattern roll and slowed rings.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ductpaint.plans import family, spray3d  # noqa: E402
from ductpaint.plans.duct import load_duct  # noqa: E402
from ductpaint.plans.process import load_process  # noqa: E402
from ductpaint.plans.tasks import plan_tasks  # noqa: E402


def duct_file(name: str) -> Path:
    return ROOT / "config" / f"{name}.yaml" if name == "duct-s" else ROOT / "config" / "family" / f"{name}.yaml"


def films(path: Path, process) -> dict:
    duct = load_duct(path)
    wall = spray3d.Wall.for_duct(duct, process)
    out = {"duct": path.stem}
    for key, tilt in (("normal", 0.0), ("tilted", process.tilt_max_rad)):
        p = dataclasses.replace(process, tilt_max_rad=tilt)
        tp = plan_tasks(duct, p)
        st = spray3d.simulate(wall, spray3d.poses_from_tasks(tp), p, tp.design_thickness_m()).stats["whole"]
        normal = duct.wall_normal(*duct.wall_coords(tp.spot[tp.gun_on])[:2])
        most = math.degrees(float(np.arccos(np.clip(-np.sum(tp.axis[tp.gun_on] * normal, axis=1), -1, 1)).max()))
        out[key] = {"dev_pos_pct": round(100 * st["dev_pos"], 2), "dev_neg_pct": round(100 * st["dev_neg"], 2),
                    "tilt_max_deg": round(most, 2)}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ducts", default="duct-s,narrow,down,asymmetric,steep,straight")
    ap.add_argument("--sample", type=int, default=3, help="drawn ducts (plans.family.sample)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    process = load_process(ROOT / "config" / "process.yaml")
    paths = [duct_file(n) for n in args.ducts.split(",") if n]
    with tempfile.TemporaryDirectory() as tmp:
        if args.sample:
            family.sample(args.sample, args.seed, out_dir=tmp)
            paths += sorted(Path(tmp).glob("*.yaml"))
        results = []
        for path in paths:
            r = films(path, process)
            results.append(r)
            if not args.json:
                n, t = r["normal"], r["tilted"]
                print(f"{r['duct']:<16} normal +{n['dev_pos_pct']:.2f} / −{n['dev_neg_pct']:.2f} %   tilted "
                      f"+{t['dev_pos_pct']:.2f} / −{t['dev_neg_pct']:.2f} % (at most {t['tilt_max_deg']:.2f}°)",
                      flush=True)
    if args.json:
        print(json.dumps({"ducts": results}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
