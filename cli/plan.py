"""``ductpaint plan --duct DUCT --cell CELL -o OUT [--tasks-only] [--process FILE] [--json]``.

Plans the painting task for a duct (paper section 2): ring paths, sweep speeds, gun events, the simulated
coating and its figures, written into OUT:

    OUT/tasks/tasks.yaml + tasks-<sha>.npz   the task plan (what the gun does; checksummed)
    OUT/coating.png                    the simulated film, unrolled (station × angle)
    OUT/interlacing.png                the (c, d) variance map with the chosen pair (Figure 16)
    OUT/manifest.yaml + arrays.npz     the joint plan, unless --tasks-only (Planner II: ductpaint.plans.jointplan)

A progress bar shows on a terminal (stderr); ``--json`` prints one JSON object instead.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ductpaint.cell import load_cell
from ductpaint.cli import COMMANDS, UsageError, emit_json
from ductpaint.plans import coating, coatingplot, interlacing, provenance
from ductpaint.plans.duct import load_duct
from ductpaint.plans.flux_follow import plan_tasks_followed
from ductpaint.plans.process import check_against_cell, load_process
from ductpaint.plans.tasks import check_flux, save_tasks


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan", help=COMMANDS["plan"])
    p.add_argument("--duct", required=True, help="duct file (YAML), e.g. config/duct-s.yaml")
    p.add_argument("--cell", required=True, help="cell configuration (YAML)")
    p.add_argument("-o", "--out", required=True, help="output folder (created)")
    p.add_argument("--process", help="process parameters (YAML); default: the paper's figures")
    p.add_argument("--tasks-only", action="store_true", help="stop after the task plan (no joint plan)")
    p.add_argument("--place", choices=("nominal", "auto"), default="nominal",
                   help="the duct's placement in the fixture: cell.yaml's nominal, or auto (the most clearance "
                        "and limit margin within the fixture's range; recorded in the manifest)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"plan: {out} exists and is not a folder")
    cell = load_cell(args.cell)
    process = load_process(args.process)
    check_against_cell(process, cell)
    duct = load_duct(args.duct, standoff_m=process.standoff_m)
    show = not args.json and sys.stderr.isatty()
    t0 = time.perf_counter()
    with _Bar(show) as bar:
        tasks = plan_tasks_followed(duct, process, progress=bar.task("task plan"))
        check_flux(tasks, cell)
        t_tasks = time.perf_counter() - t0
        bar.step("coating simulation")
        coat = coating.simulate_tasks(duct, tasks)
        t_coat = time.perf_counter() - t0 - t_tasks
        tasks.figures["coating"] = coating.table(coat)
        made_by = {"tool": "ductpaint plan", "duct": str(duct.source), "cell": str(Path(args.cell).resolve()),
                   "process": str(process.source) if process.source else "defaults"}
        plan_made_by = provenance.made_by(duct, process, tasks, cell_path=args.cell)
        out.mkdir(parents=True, exist_ok=True)
        save_tasks(tasks, out / "tasks", made_by)
        coatingplot.figure(coat, out / "coating.png", f"{duct.name}, {process.ring_method}")
        interlacing.figure(out / "interlacing.png", chosen=(tasks.c, tasks.d))
        plan = None
        if not args.tasks_only:
            from ductpaint.plans.placement import plan as plan_joints
            from ductpaint.plans.planwrite import save_plan

            bar.step("joint plan")
            plan = plan_joints(tasks, duct, cell, process=process, place=args.place, progress=bar.task("joint plan"),
                               task_coating=coat)
            plan = provenance.stamp(plan, plan_made_by)
            save_plan(plan, out)
    result = {
        "ok": True,
        "out": str(out),
        "duct": {"name": duct.name, "length_m": duct.length_m},
        "tasks": tasks.figures,
        "coating": coating.table(coat),
        "warnings": list(tasks.warnings),
        "times_s": {"tasks": round(t_tasks, 3), "coating": round(t_coat, 3)},
        "files": sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()),
    }
    if plan is not None:
        result["plan"] = {"duration_s": plan.duration_s, "samples": int(plan.t.shape[0]),
                          "figures": plan.figures}
    if args.json:
        emit_json(result)
    else:
        _print(result)
    return 0


class _Bar:
    """A rich progress bar on stderr when it is a terminal; silent otherwise."""

    def __init__(self, show: bool) -> None:
        self.show = show
        self.progress = None
        self.current = None

    def __enter__(self) -> _Bar:
        if self.show:
            from rich.console import Console
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            self.progress = Progress(TextColumn("{task.description}"), BarColumn(),
                                     TextColumn("{task.completed}/{task.total}"), TimeElapsedColumn(),
                                     console=Console(stderr=True), transient=True)
            self.progress.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        if self.progress is not None:
            self.progress.__exit__(*exc)

    def task(self, label: str):
        if self.progress is None:
            return None
        tid = self.progress.add_task(label, total=None)

        def update(done: int, total: int, what: str) -> None:
            self.progress.update(tid, completed=done, total=total, description=f"{label}: {what}")

        return update

    def step(self, label: str) -> None:
        """A stage without its own count: shown until the next stage starts."""
        if self.progress is None:
            return
        if self.current is not None:
            self.progress.update(self.current, completed=1)
        self.current = self.progress.add_task(label, total=1, completed=0)


def _print(r: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    con = Console()
    t = r["tasks"]
    con.print(f"[bold]{r['duct']['name']}[/] ({r['duct']['length_m']:.3f} m): {t['rings']} rings "
              f"({t['rings_pass_a']} pass A, {t['rings_pass_b']} pass B), method {t['ring_method']}, "
              f"d = {t['d']:.4f}, c = {t['c']:.4f} (pitch {1000 * t['pitch_m']:.1f} mm, offset "
              f"{1000 * t['offset_m']:.1f} mm), v = {t['v']:.6f}")
    con.print(f"gun on {t['gun_on_s']:.1f} s of {t['duration_s']:.1f} s, paint {t['paint_l']:.3f} L, design film "
              f"{t['design_film_um']:.1f} µm, sweep speeds {t['speed_min_m_s']:.4f}..{t['speed_max_m_s']:.4f} m/s")
    table = Table("region", "min", "max", "mean", "+dev %", "−dev %", "in tolerance %",
                  title="simulated coating (1 = design)")
    for row in r["coating"]:
        table.add_row(row["region"], f"{row['min']:.3f}", f"{row['max']:.3f}", f"{row['mean']:.3f}",
                      *("–" if row[k] is None else f"{row[k]:.1f}" for k in ("dev_pos_pct", "dev_neg_pct")),
                      f"{row['in_tolerance_pct']:.1f}")
    con.print(table)
    for w in r["warnings"]:
        con.print(f"[yellow]warning:[/] {w}")
    if "plan" in r:
        con.print(f"joint plan: {r['plan']['duration_s']:.1f} s, {r['plan']['samples']} knots")
    con.print(f"written to {r['out']}: {', '.join(r['files'])}")
