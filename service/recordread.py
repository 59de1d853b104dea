"""A run record read back, as the report, the MCAP writer and the benches read it: tolerant of damage (a line
it cannot use is left out and named in ``skipped``), with the executed motion (the nozzle at every cycle from
the full-rate joint log, or from the state trace in older records) and the valve as it sprayed."""

from __future__ import annotations

import json
import zipfile
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from ductpaint.service.runrecord import JOINT_LOG, JOURNAL, read_joint_log, read_journal


class NotARunRecord(ValueError):
    """The folder is not a run record (no such folder, or no state.jsonl and events.jsonl in it), or too little
    of it is usable."""


BOUND = 1e7  # no time (s), position (m | rad), rate or flux in a record is this large: damage, not data


def is_number(v: Any) -> bool:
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
        raise NotARunRecord(f"{path}: cannot read: {exc.strerror or exc}") from None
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
    return isinstance(v, list) and len(v) == n and all(is_number(x) for x in v)


def _states(lines: list[tuple[int, dict[str, Any]]], n: int | None, skipped: list[str]) -> list[dict[str, Any]]:
    """State records with a finite time after the last kept one and ``n`` finite commanded positions (and
    actual ones, when present); ``n`` is the plan's joint count, else the most common count in the file."""
    if n is None:
        counts = Counter(len(s["q_cmd"]) for _, s in lines if isinstance(s.get("q_cmd"), list) and s["q_cmd"])
        n = counts.most_common(1)[0][0] if counts else 0
    out: list[dict[str, Any]] = []
    for k, s in lines:
        where = f"state.jsonl:{k}"
        if not is_number(s.get("t")):
            skipped.append(f"{where}: t is not a number of seconds within ±{BOUND:g}")
        elif out and s["t"] <= out[-1]["t"]:
            skipped.append(f"{where}: t {s['t']:g} s is not after the previous record's {out[-1]['t']:g} s")
        elif not _positions(s.get("q_cmd"), n):
            skipped.append(f"{where}: q_cmd is not {n} numbers within ±{BOUND:g}")
        elif s.get("q_act") is not None and not _positions(s["q_act"], n):
            skipped.append(f"{where}: q_act is not {n} numbers within ±{BOUND:g}")
        elif bad := [f for f in ("plan_time_s", "rate", "speed_percent")
                     if s.get(f) is not None and not is_number(s[f])]:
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
        if bad := [f for f in _EVENT_FIELDS.get(kind, ()) if e.get(f) is not None and not is_number(e[f])]:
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
                    ("valve_delays_s", lambda v: isinstance(v, list) and len(v) == 2 and all(map(is_number, v)))):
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


def check_run_folder(folder: Path) -> None:
    """Refuse (NotARunRecord) a folder that is missing or lacks a run record's state trace and events."""
    if not folder.is_dir():
        raise NotARunRecord(f"{folder}: no such run folder")
    for name in ("state.jsonl", "events.jsonl"):
        if not (folder / name).is_file():
            raise NotARunRecord(f"{folder}: not a run folder (no {name})")


def load_record(folder: Path) -> dict[str, Any]:
    """The run record as the report reads it. Lines it cannot use are left out and named in ``skipped``;
    a folder without two usable state records is refused."""
    check_run_folder(folder)
    skipped: list[str] = []
    header = _header(folder, skipped)
    plan, plan_error = _plan(header)
    raw_states = _lines(folder / "state.jsonl", skipped)
    states = _states(raw_states, len(plan.joint_names) if plan is not None else None, skipped)
    if len(states) < 2:
        raise NotARunRecord(f"{folder}/state.jsonl: fewer than 2 state records: nothing to plot"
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


def valve_record(rec: dict[str, Any]) -> tuple[list[tuple[float, bool, float]], list[str]]:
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
    if rows.size < 2 or rows["q_cmd"].shape[1] != n_joints or not is_number(period) or period <= 0:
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
    valve, vnotes = valve_record(rec)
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
