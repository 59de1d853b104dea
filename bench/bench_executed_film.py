"""The film predicted from the executed demo job: the reference job run end to end, then the report's coating.

    python bench/bench_executed_film.py [--run-dir DIR] [--json]

Runs ``ductpaint demo`` (the reference S-duct, all rings, virtual time; the plan is cached in
``DIR/reference-plan``, default ``runs/`` as for ``ductpaint demo``), then computes what ``ductpaint report``
computes for that run (Planner I's coating simulation of the actual joint positions and the gun record)
and prints the whole-duct row of its Table 1 (the README's "film predicted from the executed demo job"), the
painted band, and the plan's own prediction beside it.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ductpaint.cli import main as ductpaint  # noqa: E402
from ductpaint.cli.report import make_report  # noqa: E402
from ductpaint.plans.coating import deviation_text  # noqa: E402
from ductpaint.service.recordread import load_record  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run-dir", default=str(ROOT / "runs"), help="run folder (and plan cache) of the demo")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    out = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(out):
        rc = ductpaint(["demo", "--json", "--no-zenoh", "--run-dir", args.run_dir])
    wall = time.perf_counter() - t0
    if rc != 0:
        print(f"bench: the demo failed (exit {rc}): {out.getvalue()[:300]}", file=sys.stderr)
        return 1
    demo = json.loads(out.getvalue())
    rec = load_record(Path(demo["run_dir"]))
    with tempfile.TemporaryDirectory() as tmp:
        coat = make_report(rec, Path(tmp))["figures"]["coating"]
    if "skipped" in coat:
        print(f"bench: no coating: {coat['skipped']}", file=sys.stderr)
        return 1
    whole = next(r for r in coat["table"] if r["region"] == "whole")
    planned = next((r for r in coat.get("planned", []) if r["region"] == "whole"), None)
    result = {"run_dir": demo["run_dir"], "rings": f"{demo['rings_painted']}/{demo['rings_planned']}",
              "demo_wall_s": round(wall, 1), "whole": whole, "painted": coat.get("painted"),
              "planned_whole": planned, "resolution_s": coat["resolution_s"]}
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"demo: {result['rings']} rings, {wall:.1f} s wall (planning included when not cached), "
          f"record {demo['run_dir']}")
    print(f"film from the executed job, whole duct: {deviation_text(whole)}, mean {whole['mean']:.3f}, "
          f"{whole['in_tolerance_pct']:.1f} % within tolerance (trace every {coat['resolution_s']:g} s)")
    if coat.get("painted"):
        p = coat["painted"]
        print(f"painted band {p['s_from_m']:.2f}–{p['s_to_m']:.2f} m: {deviation_text(p)}, mean {p['mean']:.3f}")
    if planned:
        print(f"the plan's own prediction, whole duct: {deviation_text(planned)}, mean {planned['mean']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
