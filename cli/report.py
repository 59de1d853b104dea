"""``ductpaint report RUN_DIR [--out DIR] [--json]``: figures of one job's run record, as PNG files.

With ``--mcap OUT.mcap`` it writes the record as an MCAP file instead (:mod:`ductpaint.service.mcaprecord`).

From the record's ``state.jsonl`` (the decimated state trace), ``events.jsonl``, ``cycles.npz`` and the plan
named in its journal:

- ``joints.png``: commanded against actual position of every joint over job time;
- ``following_error.png``: commanded minus actual per joint, against its window;
- ``speed.png``: the speed override and the path rate ṡ (plan seconds per second);
- ``gun.png``: the gun's executed on-intervals against the plan's, in plan time;
- ``cycle_times.png``: histogram of the cycle's compute time and wake-up lateness;
- ``report.json``: the figures behind them (rings painted, gun on time, largest errors, cycle percentiles;
  for a run in virtual time, or a record without ``cycles.npz``, ``cycle_ms`` says in a note why there are
  none: ``{"virtual_time": true, "note": "..."}``).

- ``coating.png``: the coating predicted from the executed run with the Table-1 statistics per region, the
  whole duct and the painted band.

The coating prediction rebuilds the duct, process and arm from the plan's ``made_by`` (written by
``ductpaint plan``, see :mod:`ductpaint.plans.provenance`), runs the arm's FK on the actual joint positions of
every cycle (the full-rate joint log ``joints.bin``) through the 3-D spray model (:mod:`ductpaint.plans.spray3d`) and
takes the gun from the gun events (the valve commands) shifted by the cell's valve delays. A record without
a joint log (made before it existed) gets Planner I's stroke model on the state trace (one sample every
``TRACE_PERIOD_S``, joint positions linear in between), and says so. A plan without that record (a
synthetic plan) gets no coating figure, and the report says why in one line.
"""

from __future__ import annotations

import argparse
import json
import zipfile
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from ductpaint.cli import COMMANDS, UsageError, emit_json
from ductpaint.service.runrecord import JOINT_LOG, JOURNAL, read_joint_log, read_journal

VIRTUAL_TIME_NOTE = ("the run was in virtual time (lock-step with the simulated cell): cycle compute time and "
                     "wake-up lateness are measured only in real time")
NO_CYCLES_NOTE = ("this record holds no cycle times (no cycles.npz): the cell service (ductpaint run) writes "
                  "them at the end of each job, ductpaint demo --realtime does not")


SKIPPED_SHOWN = 20  # skipped lines printed in text mode


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help=COMMANDS["report"])
    p.add_argument("run_dir", help="a job's run folder (with state.jsonl, events.jsonl, journal.jsonl)")
    p.add_argument("--out", metavar="DIR", help="where to write the figures (default: RUN_DIR/report)")
    p.add_argument("--json", action="store_true", help="print one JSON object (files and figures)")
    p.add_argument("--mcap", metavar="OUT.mcap", help="write the record as an MCAP file instead of the figures "
                   "(for Foxglove, PlotJuggler; see docs/service.md)")
    p.set_defaults(func=run)


BOUND = 1e7  # no time (s), position (m | rad), rate or flux in a record is this large: damage, not data


def _num(v: Any) -> bool:
    """A JSON number within ±BOUND (not a bool, NaN or inf: the figures of the report stay finite)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return abs(float(v)) <= BOUND
    except OverflowError:
        return False


def _lines(path: Path, skipped: list[str]) -> list[tuple[int, dict[str, Any]]]:
    """The JSON objects of a JSON-lines file with their line numbers; each other line is named in ``skipped``."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise UsageError(f"report: {path}: cannot read: {exc.strerror or exc}") from None
    out = []
    for n, raw in enumerate(data.split(b"\n"), 1):
        if not raw.strip():
            continue
        try:
            obj = json.loads(raw.decode("utf-8"))
        except UnicodeDecodeError:
            skipped.append(f"{path.name}:{n}: not UTF-8 text")
            continue
        except (json.JSONDecodeError, RecursionError):
            skipped.append(f"{path.name}:{n}: not a JSON line (cut by a crash?)")
            continue
        if not isinstance(obj, dict):
            skipped.append(f"{path.name}:{n}: not a JSON object")
            continue
        out.append((n, obj))
    return out


def _positions(v: Any, n: int) -> bool:
    return isinstance(v, list) and len(v) == n and all(_num(x) for x in v)


def _states(lines: list[tuple[int, dict[str, Any]]], n: int | None, skipped: list[str]) -> list[dict[str, Any]]:
    """State records with a finite time after the last kept one and ``n`` finite commanded positions (and
    actual ones, when present); ``n`` is the plan's joint count, else the most common count in the file."""
    if n is None:
        counts = Counter(len(s["q_cmd"]) for _, s in lines if isinstance(s.get("q_cmd"), list) and s["q_cmd"])
        n = counts.most_common(1)[0][0] if counts else 0
    out: list[dict[str, Any]] = []
    for k, s in lines:
        where = f"state.jsonl:{k}"
        if not _num(s.get("t")):
            skipped.append(f"{where}: t is not a number of seconds within ±{BOUND:g}")
        elif out and s["t"] <= out[-1]["t"]:
            skipped.append(f"{where}: t {s['t']:g} s is not after the previous record's {out[-1]['t']:g} s")
        elif not _positions(s.get("q_cmd"), n):
            skipped.append(f"{where}: q_cmd is not {n} numbers within ±{BOUND:g}")
        elif s.get("q_act") is not None and not _positions(s["q_act"], n):
            skipped.append(f"{where}: q_act is not {n} numbers within ±{BOUND:g}")
        elif bad := [f for f in ("plan_time_s", "rate", "speed_percent") if s.get(f) is not None and not _num(s[f])]:
            skipped.append(f"{where}: {bad[0]} is not a number within ±{BOUND:g}")
        else:
            out.append(s)
    return out


_EVENT_FIELDS = {"gun": ("t", "plan_time", "flux_l_min")}


def _events(lines: list[tuple[int, dict[str, Any]]], skipped: list[str]) -> list[dict[str, Any]]:
    """Events whose fields the report reads have the right types (gun times and flux numbers, a ring number)."""
    out = []
    for k, e in lines:
        kind = e.get("kind") if isinstance(e.get("kind"), str) else None
        if bad := [f for f in _EVENT_FIELDS.get(kind, ()) if e.get(f) is not None and not _num(e[f])]:
            skipped.append(f"events.jsonl:{k}: {kind} event: {bad[0]} is not a number within ±{BOUND:g}")
        elif kind == "ring_done" and e.get("complete") and (isinstance(e.get("ring"), bool)
                                                             or not isinstance(e.get("ring"), int)):
            skipped.append(f"events.jsonl:{k}: ring_done event: ring is not a ring number")
        else:
            out.append(e)
    return out


def _header(folder: Path, skipped: list[str]) -> dict[str, Any]:
    """The journal's job header, with the fields the report reads checked (a bad one is dropped and named)."""
    path = folder / JOURNAL
    if not path.exists():
        return {}
    try:
        journal = read_journal(path)
    except OSError as exc:
        skipped.append(f"{JOURNAL}: cannot read: {exc.strerror or exc}")
        return {}
    header = dict(journal[0]) if journal and journal[0].get("kind") == "job" else {}
    for key, ok in (("plan", lambda v: isinstance(v, str)), ("plan_dir", lambda v: isinstance(v, str) and v),
                    ("mode", lambda v: isinstance(v, str)),
                    ("valve_delays_s", lambda v: isinstance(v, list) and len(v) == 2 and all(map(_num, v)))):
        if key in header and not ok(header[key]):
            skipped.append(f"{JOURNAL}:1: {key} {json.dumps(header.pop(key))[:40]} is not usable: left out")
    return header


def _cycles(path: Path) -> tuple[dict[str, Any] | None, str | None]:
    """The cycle times of ``cycles.npz`` (compute and lateness in seconds, the period), or why not."""
    try:
        z = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        return None, f"cycles.npz cannot be read ({exc})"
    if not isinstance(z, np.lib.npyio.NpzFile):
        return None, "cycles.npz is not an .npz archive"
    try:
        with z:
            cyc = {k: np.asarray(z[k]) for k in ("compute_s", "late_s", "period_s")}
    except (KeyError, OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        return None, f"cycles.npz cannot be read ({exc})"
    comp, late, period = cyc["compute_s"], cyc["late_s"], cyc["period_s"]
    if (comp.ndim != 1 or late.shape != comp.shape or period.shape != () or comp.dtype.kind not in "fi"
            or late.dtype.kind not in "fi" or period.dtype.kind not in "fi"):
        return None, "cycles.npz does not hold compute_s and late_s of one length and a period_s"
    if not (np.isfinite(comp).all() and np.isfinite(late).all() and np.isfinite(period) and period > 0):
        return None, "cycles.npz holds non-finite cycle times or a period <= 0"
    return cyc, None


def load_record(folder: Path) -> dict[str, Any]:
    """The run record as the report reads it. Lines it cannot use are left out and named in ``skipped``;
    a folder without two usable state records is refused."""
    if not folder.is_dir():
        raise UsageError(f"report: {folder}: no such run folder")
    for name in ("state.jsonl", "events.jsonl"):
        if not (folder / name).is_file():
            raise UsageError(f"report: {folder}: not a run folder (no {name})")
    skipped: list[str] = []
    header = _header(folder, skipped)
    plan, plan_error = _plan(header)
    raw_states = _lines(folder / "state.jsonl", skipped)
    states = _states(raw_states, len(plan.joint_names) if plan is not None else None, skipped)
    if len(states) < 2:
        raise UsageError(f"report: {folder}/state.jsonl: fewer than 2 state records: nothing to plot"
                         + (f" ({len(skipped)} lines skipped, the first {skipped[0]})" if skipped else ""))
    rec = {"folder": folder, "states": states, "events": _events(_lines(folder / "events.jsonl", skipped), skipped),
           "header": header, "plan": plan, "plan_error": plan_error, "skipped": skipped}
    cyc = folder / "cycles.npz"
    if cyc.exists():
        rec["cycles"], rec["cycles_error"] = _cycles(cyc)
    try:
        rec["joint_log"] = read_joint_log(folder)
    except ValueError as exc:
        rec["joint_log"] = None
        skipped.append(f"{JOINT_LOG}: {exc}")
    return rec


def run(args: argparse.Namespace) -> int:
    folder = Path(args.run_dir)
    if args.mcap:
        return _mcap(folder, Path(args.mcap), args.json)
    rec = load_record(folder)
    out = Path(args.out) if args.out else folder / "report"
    try:
        out.mkdir(parents=True, exist_ok=True)
        result = make_report(rec, out)
    except OSError as exc:
        raise UsageError(f"report: {exc.filename or out}: cannot write: {exc.strerror or exc}") from None
    if args.json:
        emit_json(result)
    else:
        from ductpaint.plans import coating

        for f in result["files"]:
            print(f)
        for k, v in result["figures"].items():
            if k == "cycle_ms" and "note" in v:
                print(f"cycle_ms: not measured: {v['note']}")
            elif k != "coating":
                print(f"{k}: {v}")
        c = result["figures"]["coating"]
        if "skipped" in c:
            print(f"coating: {c['skipped']}")
        else:
            print(f"coating predicted ({c['resolution']}); 1 = design film {c['design_film_um']:g} µm:")
            for r in c["table"] + ([{"region": "painted", **c["painted"]}] if c.get("painted") else []):
                if r["min"] is None or r["in_tolerance_pct"] is None:  # a region the run never reached
                    print(f"  {r['region']:<13} not painted in this run")
                    continue
                print(f"  {r['region']:<13} min {r['min']:.3f}  max {r['max']:.3f}  mean {r['mean']:.3f}  "
                      f"{coating.deviation_text(r)}  in tolerance {r['in_tolerance_pct']:.1f} %")
            for name, spot in c.get("spots", {}).items():
                if None in (spot.get("s_m"), spot.get("theta_deg"), spot.get("film_vs_mean")):
                    continue  # no such spot in a run that painted too little (0/0)
                print(f"  {name}: s {spot['s_m']:.3f} m, θ {spot['theta_deg']:.1f}°, "
                      f"{spot['film_vs_mean']:.4f} of the mean")
        for note in c.get("notes", []):
            print(f"  note: {note}")
        skipped = result["skipped"]
        for line in skipped[:SKIPPED_SHOWN]:
            print(f"skipped {line}")
        if len(skipped) > SKIPPED_SHOWN:
            print(f"skipped {len(skipped) - SKIPPED_SHOWN} more lines (--json lists them all)")
    return 0


def _mcap(folder: Path, out: Path, as_json: bool) -> int:
    from ductpaint.service.mcaprecord import NotARunRecord, write_mcap

    try:
        result = write_mcap(folder, out)
    except NotARunRecord as exc:
        raise UsageError(f"report: {exc}") from None
    if as_json:
        emit_json({"ok": True, **result})
        return 0
    print(result["file"])
    for topic, n in result["channels"].items():
        print(f"{topic}: {n} messages")
    for line in result["notes"]:
        print(f"note: {line}")
    for line in result["skipped"][:SKIPPED_SHOWN]:
        print(f"skipped {line}")
    if len(result["skipped"]) > SKIPPED_SHOWN:
        print(f"skipped {len(result['skipped']) - SKIPPED_SHOWN} more lines (--json lists them all)")
    return 0


def _plan(header: dict[str, Any]):
    from ductpaint.plans.errors import PlanError
    from ductpaint.plans.planfile import load_plan

    plan_dir = header.get("plan_dir")
    if not plan_dir:
        return None, "the journal names no plan folder"
    try:
        return load_plan(Path(plan_dir)), None
    except (PlanError, OSError, ValueError) as exc:
        return None, f"{plan_dir}: {exc}"


def make_report(rec: dict[str, Any], out: Path) -> dict[str, Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    states = rec["states"]
    t = np.array([s["t"] for s in states])
    qc = np.array([s["q_cmd"] for s in states], dtype=float)
    qa = np.array([s["q_act"] if s.get("q_act") else s["q_cmd"] for s in states], dtype=float)
    s_plan = np.array([s.get("plan_time_s") or 0.0 for s in states])
    rate = np.array([s.get("rate") or 0.0 for s in states])
    speed = np.array([s.get("speed_percent") or 0.0 for s in states])
    n = qc.shape[1]
    plan, plan_error = rec["plan"], rec["plan_error"]
    names = list(plan.joint_names) if plan is not None else [f"j{i + 1}" for i in range(n)]
    files: list[str] = []
    title = f"{rec['header'].get('plan', '?')} — {rec['folder'].name}"

    def save(fig, name: str) -> None:
        path = out / name
        fig.savefig(path, dpi=90)
        plt.close(fig)
        files.append(str(path))

    rows = (n + 1) // 2
    fig, axes = plt.subplots(rows, 2, figsize=(12, 2.0 * rows), sharex=True, squeeze=False)
    for i in range(n):
        ax = axes[i % rows][i // rows]
        ax.plot(t, qc[:, i], label="commanded", lw=1.2)
        ax.plot(t, qa[:, i], "--", label="actual", lw=1.0)
        ax.set_ylabel(names[i])
    axes[0][0].legend(loc="upper right", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("job time [s]")
    fig.suptitle(f"joint positions [m | rad]: {title}")
    fig.tight_layout()
    save(fig, "joints.png")

    fe = qc - qa
    fig, ax = plt.subplots(figsize=(12, 4))
    for i in range(n):
        ax.plot(t, fe[:, i] * 1000, lw=0.9, label=names[i])
    ax.set_xlabel("job time [s]")
    ax.set_ylabel("commanded − actual [mm | mrad]")
    ax.legend(ncol=5, fontsize=7)
    ax.set_title(f"following error: {title}")
    fig.tight_layout()
    save(fig, "following_error.png")

    fig, ax1 = plt.subplots(figsize=(12, 3.5))
    ax1.plot(t, speed, label="speed override [%]", color="tab:blue")
    ax1.set_ylabel("override [%]")
    ax2 = ax1.twinx()
    ax2.plot(t, rate, label="path rate ṡ", color="tab:orange")
    ax2.set_ylabel("ṡ [plan s / s]")
    ax1.set_xlabel("job time [s]")
    ax1.set_title(f"speed: {title}")
    fig.tight_layout()
    save(fig, "speed.png")

    executed = _gun_intervals(rec["events"])
    planned = ([(a.t, b.t) for a, b in zip(plan.gun_events[::2], plan.gun_events[1::2], strict=False)]
               if plan is not None else [])
    fig, ax = plt.subplots(figsize=(12, 2.6))
    for a, b in planned:
        ax.broken_barh([(a, b - a)], (1.1, 0.8), color="tab:gray")
    for a, b in executed:
        ax.broken_barh([(a, b - a)], (0.1, 0.8), color="tab:green")
    ax.set_yticks([0.5, 1.5], ["executed", "planned"])
    ax.set_xlabel("plan time [s]")
    ax.set_title(f"gun on: {title}")
    fig.tight_layout()
    save(fig, "gun.png")

    figures: dict[str, Any] = {
        "states": len(states),
        "job_s": float(t[-1] - t[0]),
        "plan_time_s": float(s_plan.max()),
        "following_error_max": {names[i]: float(np.max(np.abs(fe[:, i]))) for i in range(n)},
        "gun_intervals": {"executed": len(executed), "planned": len(planned)},
        "gun_on_s": float(sum(b - a for a, b in executed)),
        "rings_done": [e["ring"] for e in rec["events"] if e.get("kind") == "ring_done" and e.get("complete")],
    }
    cyc = rec.get("cycles")
    if rec["header"].get("mode") == "virtual":
        figures["cycle_ms"] = {"virtual_time": True, "note": VIRTUAL_TIME_NOTE}
    elif rec.get("cycles_error"):
        figures["cycle_ms"] = {"virtual_time": False, "note": rec["cycles_error"]}
    elif cyc is not None and cyc["compute_s"].size:
        comp, late = cyc["compute_s"] * 1e3, cyc["late_s"] * 1e3
        fig, ax = plt.subplots(figsize=(8, 3.5))
        top = max(float(np.percentile(late, 99.9)), float(np.percentile(comp, 99.9)), 0.1)
        bins = np.linspace(0.0, top, 60)
        ax.hist(comp, bins=bins, alpha=0.6, label="compute")
        ax.hist(late, bins=bins, alpha=0.6, label="wake-up lateness")
        ax.set_yscale("log")
        ax.set_xlabel("ms")
        ax.set_ylabel("cycles")
        ax.legend()
        ax.set_title(f"cycle times ({comp.size} cycles of {float(cyc['period_s']) * 1e3:g} ms)")
        fig.tight_layout()
        save(fig, "cycle_times.png")
        figures["cycle_ms"] = {k: {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
                                   "max": float(a.max())} for k, a in (("compute", comp), ("lateness", late))}
    else:
        figures["cycle_ms"] = {"virtual_time": False, "note": NO_CYCLES_NOTE}
    if plan is None:
        figures["coating"] = {"skipped": f"no plan: {plan_error}"}
    else:
        figures["coating"] = _coating(rec, plan, out, title, files)
    result = {"ok": True, "run_dir": str(rec["folder"]), "files": files, "figures": figures,
              "skipped": rec["skipped"]}
    # the inputs are checked finite on reading: a NaN here is a bug, refused rather than written
    (out / "report.json").write_text(json.dumps(result, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    return result


def _valve_record(rec: dict[str, Any]) -> tuple[list[tuple[float, bool, float]], list[str]]:
    """The gun as it sprayed, in job time: (t, on, flux) at every valve change, from the gun events (the
    valve commands) shifted by the cell's valve delays recorded in the journal header."""
    notes = []
    delays = rec["header"].get("valve_delays_s")
    if not (isinstance(delays, list) and len(delays) == 2):
        delays = [0.0, 0.0]
        notes.append("the journal records no valve delays: the valve is taken to follow its commands at once")
    out = []
    for e in rec["events"]:
        if e.get("kind") != "gun" or not isinstance(e.get("t"), (int, float)):
            continue
        on = bool(e.get("on"))
        out.append((float(e["t"]) + float(delays[0] if on else delays[1]), on, float(e.get("flux_l_min") or 0.0)))
    out.sort(key=lambda x: x[0])
    return out, notes


def spray_record(rec: dict[str, Any], robot):
    """The executed spray motion: FK of the actual joint positions of the state trace, the valve record, and
    the trace's resolution (seconds). Returns (SprayRecord, notes, resolution_s)."""
    from ductpaint.plans.coating import SprayRecord

    states = rec["states"]
    t = np.array([s["t"] for s in states], float)
    have_act = [bool(s.get("q_act")) for s in states]
    q = np.array([s["q_act"] if s.get("q_act") else s["q_cmd"] for s in states], float)
    notes = []
    if not all(have_act):
        notes.append(f"{have_act.count(False)} of {len(states)} state records have no actual positions: "
                     "the commanded ones are used there")
    valve, vnotes = _valve_record(rec)
    notes += vnotes
    # the trace's samples plus every valve change (joint positions linear between trace samples)
    ts = np.unique(np.concatenate([t, [v[0] for v in valve if t[0] < v[0] < t[-1]]]))
    ts = ts[np.concatenate([[True], np.diff(ts) > 1e-6])]
    qs = np.column_stack([np.interp(ts, t, q[:, i]) for i in range(q.shape[1])])
    nozzle = np.empty((ts.size, 3))
    axis = np.empty((ts.size, 3))
    pattern = np.empty((ts.size, 3))
    for k in range(ts.size):
        m = robot.nozzle(qs[k])
        nozzle[k], axis[k], pattern[k] = m.translation, m.rotation[:, 2], m.rotation[:, 0]
    on = np.zeros(ts.size, bool)
    flux = np.zeros(ts.size)
    vt = np.array([v[0] for v in valve])
    for k, tk in enumerate(ts):
        j = int(np.searchsorted(vt, tk, side="right")) - 1 if vt.size else -1
        if j >= 0:
            on[k], flux[k] = valve[j][1], valve[j][2]
    resolution = float(np.median(np.diff(t)))
    return SprayRecord(ts, nozzle, axis, on, flux, pattern), notes, resolution


def executed_poses(rec: dict[str, Any], robot, n_joints: int):
    """The nozzle at every cycle of the run from the full-rate joint log: FK of the actual positions (the
    commanded ones where a row has no feedback) with the valve record. Returns (Poses, notes) or None when
    the record has no usable joint log."""
    from ductpaint.plans import spray3d

    log = rec.get("joint_log")
    if log is None:
        return None
    rows, meta = log
    period = meta.get("period_s")
    if rows.size < 2 or rows["q_cmd"].shape[1] != n_joints or not _num(period) or period <= 0:
        return None
    keep = np.isfinite(rows["t"]) & np.all(np.isfinite(rows["q_cmd"]), axis=1)
    rows = rows[keep]
    act = rows["q_act"].astype(float)
    no_fb = ~np.all(np.isfinite(act), axis=1)
    q = np.where(no_fb[:, None], rows["q_cmd"].astype(float), act)
    notes = []
    if no_fb.any():
        notes.append(f"{int(no_fb.sum())} of {rows.size} cycles have no actual positions: the commanded ones "
                     "are used there")
    if meta.get("rows_lost"):
        notes.append(f"the joint log lost {meta['rows_lost']} cycles (the I/O thread fell a whole buffer behind)")
    valve, vnotes = _valve_record(rec)
    poses = spray3d.poses_from_joints(robot, rows["t"], q, valve, float(period))
    return _logged_flux(poses, rows), notes + vnotes


def _logged_flux(poses, rows):
    """The poses with the flux the gun was commanded at each cycle (the joint log's) instead of the valve
    record's flux at the opening: the flux follows the speed while a pause brakes or a speed change ramps, and
    with the opening's flux held the film there came out up to 1/ṡ too thick (+30 % at a pause's joint in the
    reference). The valve delays shift the opening and closing (the valve record), not the flux setpoint;
    where the command already closed and the valve has not yet, the last commanded flux."""
    from ductpaint.plans import spray3d

    flux = rows["flux"].astype(float)
    if poses.t.size == 0 or not np.all(np.isfinite(flux)):
        return poses
    t = rows["t"].astype(float)
    last = np.maximum.accumulate(np.where(flux > 0, np.arange(flux.size), 0))  # the last cycle with flux
    k = np.clip(np.searchsorted(t, poses.t + 1e-9, side="right") - 1, 0, flux.size - 1)
    f = flux[last[k]]
    return spray3d.Poses(poses.t, poses.origin, poses.rotation, np.where(f > 0, f, poses.flux_l_min), poses.dt)


def _coating(rec: dict[str, Any], plan, out: Path, title: str, files: list[str]) -> dict[str, Any]:
    """The film of the executed run and gun record: the 3-D model (ductpaint.plans.spray3d) on every cycle's positions
    from the full-rate joint log; a record without one gets Planner I's stroke model on the decimated state
    trace. coating.png + Table-1 rows."""
    from ductpaint.plans import coating, spray3d
    from ductpaint.plans.errors import PlanError
    from ductpaint.plans.provenance import rebuild

    try:
        duct, process, robot, design_m, notes = rebuild(plan.made_by or {})
    except PlanError as exc:
        return {"skipped": f"no coating prediction: {exc}"}
    try:
        full = executed_poses(rec, robot, len(plan.joint_names))
        if full is not None:
            poses, more = full
            if poses.t.size == 0:
                return {"skipped": "no coating prediction: the gun never sprayed in this run",
                        "notes": notes + more}
            coat = spray3d.simulate(spray3d.Wall.for_duct(duct, process), poses, process, design_m)
            spots = poses.origin + process.standoff_m * poses.rotation[:, :, 2]
            model = "3-D"
            resolution = float(rec["joint_log"][1]["period_s"])
            what = (f"3-D spray model on every cycle's actual joint positions (full-rate joint log, one sample "
                    f"every {resolution:g} s)")
        else:
            record, more, resolution = spray_record(rec, robot)
            if not record.gun_on.any():
                return {"skipped": "no coating prediction: the gun never sprayed in this run",
                        "notes": notes + more}
            coat = coating.simulate(duct, record, process, design_m)
            on = np.asarray(record.gun_on, bool)
            spots = record.nozzle[on] + process.standoff_m * record.axis[on]
            model = "1-D"
            what = (f"1-D stroke model on the decimated state trace (no full-rate joint log): one sample every "
                    f"{resolution:g} s of job time (plus every valve change), joint positions linear in between")
    except PlanError as exc:
        return {"skipped": f"no coating prediction: {exc}", "notes": notes}
    rows = coating.table(coat)
    painted = _painted_stats(coat, spots, duct, process)
    path = out / "coating.png"
    _coating_figure(coat, rows, painted, path, f"coating predicted from the executed run: {title}",
                    f"{model} model, a sample every {resolution:g} s")
    files.append(str(path))
    result = {"duct": duct.name, "design_film_um": round(design_m * 1e6, 3), "model": model,
              "resolution_s": round(resolution, 6), "samples": int(spots.shape[0]), "resolution": what,
              "table": rows, **({"painted": painted} if painted else {}),
              **({"planned": planned} if (planned := _planned_coating(rec)) else {}), "notes": notes + more}
    if model == "3-D":
        result["spots"] = spray3d.film_spots(coat, duct.length_m, process.edge_band_m)
    return _no_nan(result)


def _no_nan(obj: Any) -> Any:
    """A figure the film of a short or partial run cannot give (a region it never reached: 0/0) as null."""
    if isinstance(obj, dict):
        return {k: _no_nan(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_no_nan(v) for v in obj]
    if isinstance(obj, float | np.floating) and not np.isfinite(obj):
        return None
    return obj


def _planned_coating(rec: dict[str, Any]) -> list[dict[str, Any]] | None:
    """The plan's own coating prediction (Table-1 rows of its task plan), when the plan folder has it."""
    import yaml

    plan_dir = rec["header"].get("plan_dir")
    f = Path(plan_dir) / "tasks" / "tasks.yaml" if plan_dir else None
    if f is None or not f.is_file():
        return None
    try:
        rows = (yaml.safe_load(f.read_text(encoding="utf-8")).get("figures") or {}).get("coating")
    except (OSError, UnicodeDecodeError, yaml.YAMLError, AttributeError, RecursionError):
        return None
    return rows if isinstance(rows, list) and _finite_json(rows) else None


def _finite_json(obj: Any) -> bool:
    """Plain JSON data without NaN or inf (what the report may pass on from a file it did not write)."""
    if isinstance(obj, dict):
        return all(isinstance(k, str) and _finite_json(v) for k, v in obj.items())
    if isinstance(obj, list):
        return all(_finite_json(v) for v in obj)
    return obj is None or isinstance(obj, (str, bool)) or _num(obj)


def _coating_figure(coat, rows: list[dict[str, Any]], painted: dict[str, Any] | None, path: Path, title: str,
                    note: str, span: float = 0.10) -> None:
    """The unrolled film (station × angle) over 1 ± span, with the Table-1 statistics below it."""

    import matplotlib.pyplot as plt

    from ductpaint.plans.coating import draw_map

    fig, (ax, axt) = plt.subplots(2, 1, figsize=(12, 7.2), height_ratios=[3, 1.6])
    draw_map(fig, ax, coat, span)
    ax.set_title(f"{title} ({note})", fontsize=10)
    table = rows + ([{"region": f"painted {painted['s_from_m']:.2f}–{painted['s_to_m']:.2f} m", **painted}]
                    if painted else [])
    def pct(v: float | None, sign: str) -> str:
        return "–" if v is None else f"{sign}{v:.1f}"

    cells = [[r["region"], f"{r['min']:.3f}", f"{r['max']:.3f}", f"{r['mean']:.3f}", pct(r["dev_pos_pct"], "+"),
              pct(r["dev_neg_pct"], "−"), f"{r['in_tolerance_pct']:.1f}"] for r in table]
    axt.axis("off")
    t = axt.table(cells, colLabels=["region", "min", "max", "mean", "+dev %", "−dev %", "in tolerance %"],
                  loc="center", cellLoc="center")
    t.scale(1.0, 1.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _painted_stats(coat, spots: np.ndarray, duct, process) -> dict[str, Any] | None:
    """Statistics over the stations the run painted (between the first and last spray-centre station with
    the gun open, ``spots``, less half a pattern width at each end): what a partial run is judged by."""
    from ductpaint.plans import coating
    from ductpaint.plans.coating import statistics

    if spots.shape[0] == 0:
        return None
    spot_s = duct.locate(spots)
    lo = max(float(np.min(spot_s)) + process.width_m / 2, process.edge_band_m)
    hi = min(float(np.max(spot_s)) - process.width_m / 2, duct.length_m - process.edge_band_m)
    if hi <= lo:
        return None
    g = coat.grid
    mask = ((g.s >= lo) & (g.s <= hi))[:, None] & np.ones(g.theta.size, bool)[None, :]
    st = statistics(coat.film, g.area, mask, process.tolerance)
    rec = coating.row("painted", st)
    del rec["region"]
    return {"s_from_m": round(lo, 4), "s_to_m": round(hi, 4), **rec}


def _gun_intervals(events: list[dict[str, Any]]) -> list[tuple[float, float]]:
    """Executed gun-on intervals in plan time, from the gun events."""
    out, start = [], None
    for e in events:
        if e.get("kind") != "gun":
            continue
        s = e.get("plan_time")
        if s is None:
            continue
        if e.get("on") and start is None:
            start = float(s)
        elif not e.get("on") and start is not None:
            out.append((start, float(s)))
            start = None
    return out
