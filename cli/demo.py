"""``ductpaint demo``: the whole system on a simulated cell, in virtual time unless ``--realtime``.

Boots the simulated drives and gun node on a python-can virtual bus (the cell config with the bus swapped),
starts the streamer with an embedded Zenoh session on loopback, runs the reference plan and prints a summary.
A run folder (events, state trace, candump log, journal) is written under ``--run-dir``.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import hashlib
import json
import sys
import time
from pathlib import Path
from typing import Any

from ductpaint.cell import CellConfig, load_cell
from ductpaint.cli import UsageError, emit_json
from ductpaint.plans import provenance
from ductpaint.plans.errors import PlanError
from ductpaint.plans.planfile import MANIFEST, Plan, load_plan
from ductpaint.plans.planwrite import save_plan
from ductpaint.streamer.errors import StreamerError

_CHECKOUT_CELL = Path(__file__).resolve().parents[2] / "config" / "cell.yaml"


def default_cell() -> str:
    """``config/cell.yaml`` of the working directory, else of the checkout this package runs from."""
    for p in (Path.cwd() / "config" / "cell.yaml", _CHECKOUT_CELL):
        if p.is_file():
            return str(p)
    raise UsageError("demo: no config/cell.yaml here or next to the package: pass --cell CELL")


def reference_plan(cell: CellConfig, root: Path, console=None) -> Plan:
    """The plan the demo runs: the reference duct planned for this cell, from a cache when it is current.

    The duct (``duct-s.yaml``) and process (``process.yaml``) files sit next to the cell file. The plan is
    cached in ``<root>/reference-plan`` (root: the run folder) with a fingerprint of the duct, process and
    cell files and the planner version; any change plans again (about 20–30 s on a 2-core machine).
    """
    import ductpaint.plans as plans_pkg
    from ductpaint.plans import __version__ as planner_version
    from ductpaint.plans.duct import load_duct
    from ductpaint.plans.jointplan import plan_joints
    from ductpaint.plans.process import check_against_cell, load_process
    from ductpaint.plans.tasks import check_flux, plan_tasks

    folder = cell.source.parent if cell.source else _CHECKOUT_CELL.parent
    duct_file, process_file = folder / "duct-s.yaml", folder / "process.yaml"
    if not duct_file.is_file():
        raise UsageError(f"demo: no reference duct {duct_file} next to the cell file: pass --plan PLAN")
    inputs = [duct_file, *([process_file] if process_file.is_file() else []), *([cell.source] if cell.source else [])]
    # the planner's own files count too: a changed planner plans again even before its version moves
    planner_files = sorted(p for p in Path(plans_pkg.__file__).parent.rglob("*") if p.suffix in (".py", ".urdf"))
    digest = hashlib.sha256(f"{planner_version} {provenance.MADE_BY_VERSION}".encode())
    for f in [*inputs, *planner_files]:
        digest.update(f.read_bytes())
    fingerprint = digest.hexdigest()
    cache = root / "reference-plan"
    try:
        cached = load_plan(cache, cell)
        if cached.made_by.get("fingerprint") == fingerprint:
            return cached
    except PlanError:
        pass  # none yet, or stale or damaged: plan again
    process = load_process(process_file if process_file.is_file() else None)
    check_against_cell(process, cell)
    duct = load_duct(duct_file, standoff_m=process.standoff_m)
    if console is not None:
        console.print(f"planning the reference duct {duct_file.name} for cell {cell.name} (once; cached in {cache})")
    from rich.progress import Progress

    with Progress(console=console, transient=True, disable=console is None) as bar:
        tid = bar.add_task("task plan", total=None)

        def progress(done: int, total: int, what: str) -> None:
            bar.update(tid, completed=done, total=total, description=f"joint plan: {what}")

        tasks = plan_tasks(duct, process)
        check_flux(tasks, cell)
        plan = plan_joints(tasks, duct, cell, process=process, progress=progress, name="reference")
    plan = provenance.stamp(plan, provenance.made_by(duct, process, tasks, cell_path=cell.source))
    plan = dataclasses.replace(plan, made_by={**plan.made_by, "fingerprint": fingerprint})
    try:
        save_plan(plan, cache)
    except OSError as exc:
        raise StreamerError(f"demo: {exc.filename or cache}: cannot write the plan cache: {exc.strerror or exc}"
                            ) from None
    return load_plan(cache, cell)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="run the reference plan on a simulated cell (virtual time by default)")
    p.add_argument("--cell", help="cell configuration (default: config/cell.yaml)")
    p.add_argument("--plan", help="plan folder to run instead of the reference plan")
    p.add_argument("--realtime", action="store_true", help="run on the wall clock with the real-time settings")
    p.add_argument("--until", type=float, metavar="SECONDS", help="stop along the path at this plan time")
    p.add_argument("--script", metavar="SCRIPT", help="commands at job times (e.g. '30 pause', '35 resume')")
    p.add_argument("--can-log", metavar="FILE", help="also copy the candump log of every frame here")
    p.add_argument("--run-dir", metavar="DIR", help="folder for run records (default: the cell's run_dir)")
    p.add_argument("--listen", metavar="ENDPOINT", action="append",
                   help="Zenoh listen endpoint (default: the cell's, tcp/127.0.0.1:7447)")
    p.add_argument("--no-zenoh", action="store_true", help="run without the Zenoh session")
    p.add_argument("--json", action="store_true", help="print one JSON object (the summary)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ductpaint.service.runner import Streamer, virtual_cell
    from ductpaint.service.runrecord import RunRecord
    from ductpaint.service.script import ScriptFeed, load_script
    from ductpaint.service.sim_rig import boot_sim
    from ductpaint.streamer.prepared import prepare_plan

    if args.until is not None and not args.until > 0:
        raise UsageError(f"demo: --until {args.until:g}: must be a positive number of seconds of plan time")
    for ep in args.listen or []:
        if not ep.startswith(("tcp/127.", "tcp/localhost:", "udp/127.", "tcp/[::1]")):
            raise UsageError(f"demo: --listen {ep}: the demo listens on loopback only (tcp/127.0.0.1:PORT)")
    cell = load_cell(args.cell or default_cell())
    steps = load_script(args.script) if args.script else []
    root = (Path(args.run_dir) if args.run_dir else cell.run_dir).resolve()
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StreamerError(f"{root}: cannot create the run folder: {exc.strerror or exc}") from None
    vcell = virtual_cell(cell)
    if args.plan:
        plan_dir = Path(args.plan)
        plan = load_plan(plan_dir, vcell)
    else:
        plan = reference_plan(vcell, root, None if args.json else _console(args))
    header = {"plan": plan.name, "cell": cell.name, "period_s": cell.period_s,
              "started": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
              "mode": "realtime" if args.realtime else "virtual",
              "valve_delays_s": [cell.gun.valve_on_delay_s, cell.gun.valve_off_delay_s]}
    try:
        record = RunRecord(root, plan.name, header)
        if not args.plan:
            plan_dir = save_plan(plan, record.folder / "plan")  # saved first, then loaded like any plan
            plan = load_plan(plan_dir, vcell)
        header["plan_dir"] = str(plan_dir)
        header["plan_sha256"] = hashlib.sha256((Path(plan_dir) / MANIFEST).read_bytes()).hexdigest()
        record.journal.records[0].update({k: header[k] for k in ("plan_dir", "plan_sha256")})
        record.journal.append({"kind": "plan", "rings": [r.ring for r in plan.rings],
                               "duration_s": plan.duration_s})
    except OSError as exc:
        raise StreamerError(f"demo: {exc.filename or root}: cannot write the run record: {exc.strerror or exc}"
                            ) from None
    console = _console(args)
    rig = boot_sim(cell, can_log=record.can_log, realtime=args.realtime)
    try:
        feed = ScriptFeed(steps, prepare_plan(plan, rig.cell, str(plan_dir)), until_s=args.until)
        streamer = Streamer(rig.cell, rig.drivers, sim=rig.sim, realtime=args.realtime,
                            zenoh=not args.no_zenoh, listen=args.listen, record=record, script=feed)
        if not args.no_zenoh:  # said once the session is open (an endpoint in use is the one error then)
            from ductpaint.service.zenoh_io import open_control

            why = open_control(cell)
            if why is not None:
                print(f"ductpaint: demo: control is OPEN ({why}): any local process may send commands",
                      file=sys.stderr)
        wall0 = time.perf_counter()
        try:
            _run_with_progress(streamer, plan, lambda job: demo_ends(job.state, feed), horizon_s(plan), console)
        finally:
            wall = time.perf_counter() - wall0
            summary = streamer.close()
    finally:
        rig.close()
    if disk := (record.error or rig.drivers.log_error):  # the job has faulted (a CAN log) or ended without it
        raise StreamerError(f"demo: {disk}; the job ended in state {summary['state']} (the record holds what was "
                            "written before)")
    summary["wall_s"] = wall
    summary["_prismatic"] = [j.name for j in cell.joints if j.kind == "prismatic"]
    summary["job_s"] = streamer.cycle.k * cell.period_s
    summary["virtual_speed"] = (summary["job_s"] / wall) if (wall > 0 and not args.realtime) else None
    summary["gun_record"] = _gun_figures(rig.sim)
    summary["script_steps_not_run"] = [f"{st.t:g} {st.verb}" for st in feed.pending]
    if args.can_log:
        Path(args.can_log).write_bytes(record.can_log.read_bytes())
        summary["can_log"] = str(args.can_log)
    ok = summary["state"] in ("done", "stopped") and not summary["faults"]
    summary["ok"] = ok
    prismatic = summary.pop("_prismatic")
    if args.json:
        emit_json(_plain(summary))
    else:
        _print({**summary, "_prismatic": prismatic}, console)
    return 0 if ok else 1


HELD_STATES = ("stopped", "idle", "ready", "paused")  # only a command moves the job on from these


def horizon_s(plan: Plan) -> float:
    """The demo's longest job: the whole plan at the lowest speed override (10 %) plus a minute, whatever the
    script says (a step later than this is not run and is listed in the summary)."""
    return plan.duration_s * 12 + 60


def demo_ends(state: str, feed) -> bool:
    """Done or fault end the demo; so does the stop that ``--until`` sent, once the job has come to rest; and
    so does a job held in a state only a command could change (paused, stopped, ...) when the script has
    no step left. Stopped with steps left (a retract) waits for them, up to :func:`horizon_s`."""
    if state in ("done", "fault"):
        return True
    if feed.t_start is None:
        return False  # still loading and enabling
    return state in HELD_STATES and (feed.until_sent or not feed.pending)


def _console(args: argparse.Namespace):
    from rich.console import Console

    return Console(file=sys.stderr if args.json else sys.stdout)


def _run_with_progress(streamer, plan: Plan, until, max_job_s: float, console) -> None:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(TextColumn("[bold]{task.fields[state]:<10}"), BarColumn(), TextColumn("{task.percentage:>5.1f}%"),
                  TextColumn("plan {task.completed:6.1f}/{task.total:.0f} s"), TextColumn("{task.fields[extra]}"),
                  TimeElapsedColumn(), console=console, transient=False) as bar:
        task = bar.add_task("job", total=plan.duration_s, state="idle", extra="")

        def on_cycle(cycle) -> None:
            job = cycle.job
            s = job.ts.state.s if job.ts else 0.0
            seg = job.segment()
            if seg and seg["ring"] is not None:
                ring = f"ring {seg['ring']} {seg['pass']}"
            else:
                ring = (seg or {}).get("kind", "")
            gun = "gun on" if job._gun_on else ""
            bar.update(task, completed=s, state=job.state, extra=f"{ring:<10} {gun}")

        streamer.run(until, max_job_s, on_cycle, every=50)
        on_cycle(streamer.cycle)


def _gun_figures(sim) -> dict[str, Any]:
    recs = sim.gun.records
    return {"switches": len(recs), "on": sum(1 for r in recs if r.on)}


def _fe_text(s: dict[str, Any]) -> str:
    joint = s.get("following_error_max_joint")
    if not joint:
        return "0"
    unit = "mm" if joint in s.get("_prismatic", ()) else "mrad"
    return f"{s['following_error_max'] * 1000:.3f} {unit} ({joint})"


def _plain(obj: Any) -> Any:
    return json.loads(json.dumps(obj, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


def _print(s: dict[str, Any], console) -> None:
    from rich.table import Table

    t = Table(title=f"ductpaint demo: {s['plan']}", show_header=False)
    c = s["cycle"]
    rows = [
        ("result", f"{s['state']}" + (" (faults: " + "; ".join(f["text"] for f in s["faults"]) + ")"
                                      if s["faults"] else "")),
        ("duration", f"{s['job_s']:.1f} s job time (plan time {s['plan_time_s']:.1f} s), {s['wall_s']:.1f} s wall"
         + (f", {s['virtual_speed']:.1f}× real time" if s.get("virtual_speed") else "")),
        ("rings painted", f"{s['rings_painted']} of {s['rings_planned']}"
         + (f" ({s['rings_incomplete']} incomplete)" if s["rings_incomplete"] else "")),
        ("gun on", f"{s['gun_on_s']:.2f} s"),
        ("paint used", f"{s['paint_l'] * 1000:.1f} mL"),
        ("largest following error", _fe_text(s)),
        ("limit violations", f"{s['limit_violations']} (peak v {s['peak_over_limit']['velocity']:.0%}, "
         f"a {s['peak_over_limit']['acceleration']:.0%}, j {s['peak_over_limit']['jerk']:.0%} of the limits)"),
        ("cycle", f"{c['cycles']} cycles of {c['period_ms']:g} ms, {c['overruns']} overruns"
         + (f", compute p50 {c['compute_ms']['p50']:.3f} / p99 {c['compute_ms']['p99']:.3f} / max "
            f"{c['compute_ms']['max']:.3f} ms" if c["compute_ms"]["max"] else "")),
        ("run record", s.get("run_dir", "")),
    ]
    if s.get("script_steps_not_run"):
        rows.append(("script", "not run (the demo had ended): " + ", ".join(s["script_steps_not_run"])))
    if s.get("realtime"):
        rows.append(("real time", s["realtime"]))
    for k, v in rows:
        t.add_row(k, v)
    console.print(t)
