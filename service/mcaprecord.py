"""A run record as an MCAP file: the format robotics tools open (Foxglove, PlotJuggler, the ``mcap`` CLI).

:func:`write_mcap` reads one run folder (see :mod:`ductpaint.service.runrecord`) and writes one MCAP file with
JSON messages on channels described by JSON schemas (message encoding ``json``, schema encoding
``jsonschema``):

======================  ===========================================================================  ============
topic                   one message per                                                              log time
======================  ===========================================================================  ============
``/ductpaint/state``    line of ``state.jsonl`` (the state snapshot every ``TRACE_PERIOD_S``, as is)  job time
``/ductpaint/events``   line of ``events.jsonl`` (every event, as is)                                job time
``/ductpaint/joints``   state line: commanded, actual and following error per joint, by joint name   job time
``/ductpaint/gun``      gun event (a valve command): on, flux, plan time, when the valve follows     job time
``/ductpaint/can``      frame of ``can.log`` (read with python-can's candump reader)                 the frame's
``/ductpaint/plan``     record: the whole plan (its joints at every knot, rings, gun events)         start
======================  ===========================================================================  ============

Log times are nanoseconds since the Unix epoch. Job time ``t`` (seconds since the job's start, what the
state and event lines carry) is placed at the record's start, the journal header's ``started`` (UTC, to the
second): ``log_time = started + t``. A CAN frame keeps its own candump stamp (the wall clock when it was
sent or received): in a real-time run (``ductpaint run``) the two line up to the second ``started`` is
rounded to; in virtual time (``ductpaint demo``) the job runs faster than the wall clock and the frames
cover a shorter span. A record without a usable ``started`` is placed at the epoch (``log_time = t``).

A damaged record gives the MCAP of what can be read: a line that is not a JSON object (or not UTF-8, or
holds NaN), a state whose time is not a number or not after the previous state's, positions that are not one
number per joint, a candump line python-can cannot read: each is left out and named in ``skipped``.

An event or a CAN frame stamped before the one before it is logged at that one's time (its own ``t`` or
``timestamp`` stays in the message), so log times never go back on a channel: can.log has such frames, a
received frame carries the bus's stamp and a sent one ours, some microseconds apart.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
from collections import Counter
from collections.abc import Iterator
from contextlib import ExitStack, suppress
from pathlib import Path
from typing import Any, BinaryIO

import can
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import Writer

from ductpaint.service.recordread import check_run_folder
from ductpaint.service.runrecord import JOURNAL, read_journal
from ductpaint.streamer.cycle import TRACE_PERIOD_S

TOPICS = ("/ductpaint/state", "/ductpaint/events", "/ductpaint/joints", "/ductpaint/gun", "/ductpaint/can",
          "/ductpaint/plan")
BOUND = 1e7  # no time (s) or position (m | rad) in a record is this large: damage, not data (as the report)
EPOCH_MAX_S = 1e10  # seconds since the epoch (year 2286; MCAP's unsigned 64-bit ns end in 2554): later is damage
_NS = 1_000_000_000


def _num(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) and abs(v) <= BOUND


def _time(v: Any) -> bool:
    """A job time: seconds since the job's start (never before it: MCAP log times are unsigned)."""
    return _num(v) and v >= 0


def _reject(name: str) -> Any:
    raise ValueError(f"{name} is not JSON")


def _json_lines(path: Path, skipped: list[str]) -> Iterator[tuple[int, bytes, dict[str, Any]]]:
    """(line number, the line, its object) of each JSON-object line; any other line is named in ``skipped``."""
    for n, raw in enumerate(path.read_bytes().split(b"\n"), 1):
        raw = raw.strip()
        if not raw:
            continue
        try:  # NaN and Infinity are refused: the JSON of a message must parse in a browser (Foxglove) too
            obj = json.loads(raw.decode("utf-8"), parse_constant=_reject)
        except UnicodeDecodeError:
            skipped.append(f"{path.name}:{n}: not UTF-8 text")
            continue
        except (ValueError, RecursionError):
            skipped.append(f"{path.name}:{n}: not a JSON line (cut by a crash?)")
            continue
        if not isinstance(obj, dict):
            skipped.append(f"{path.name}:{n}: not a JSON object")
            continue
        yield n, raw, obj


class _Lines:
    """The lines of can.log for python-can's reader, counted; a line that is not UTF-8 is named and passed by.
    The reader stops at a line it cannot parse; a new reader on the same lines goes on after it."""

    def __init__(self, file: BinaryIO, skipped: list[str]) -> None:
        self._raw = iter(file)
        self._skipped = skipped
        self.n = 0

    def __iter__(self) -> _Lines:
        return self

    def __next__(self) -> str:
        while True:
            raw = next(self._raw)
            self.n += 1
            try:
                return raw.decode("utf-8").rstrip("\r\n")
            except UnicodeDecodeError:
                self._skipped.append(f"can.log:{self.n}: not UTF-8 text")

    def close(self) -> None:  # the reader closes its file when it is done: the lines go on for the next one
        pass


def can_frames(file: BinaryIO, skipped: list[str]) -> Iterator[can.Message]:
    """The frames of a candump log (python-can's CanutilsLogReader), each unreadable line named in ``skipped``."""
    lines = _Lines(file, skipped)
    while True:
        try:
            for msg in can.CanutilsLogReader(lines):
                if not (math.isfinite(msg.timestamp) and 0 <= msg.timestamp <= EPOCH_MAX_S):
                    skipped.append(f"can.log:{lines.n}: time stamp {msg.timestamp!r} is not a time")
                    continue
                yield msg
            return
        except (ValueError, IndexError) as exc:
            skipped.append(f"can.log:{lines.n}: not a candump line ({exc})")


def _schema(title: str, description: str, properties: dict[str, Any]) -> bytes:
    return json.dumps({"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title,
                       "description": description, "type": "object", "properties": properties}).encode()


_NUM = {"type": "number"}
_NUMS = {"type": "array", "items": _NUM}
_STR = {"type": "string"}
_OPT_NUM = {"type": ["number", "null"]}
_OPT_STR = {"type": ["string", "null"]}
_T = {"type": "number", "description": "job time [s] since the job's start"}
_PLAN_T = {"type": ["number", "null"], "description": "plan time [s]: where along the plan the job is"}

STATE_SCHEMA = _schema("ductpaint.State", f"the state snapshot, one every {TRACE_PERIOD_S} s of job time", {
    "t": _T, "state": _STR, "plan": _OPT_STR, "plan_time_s": _PLAN_T,
    "rate": {"type": ["number", "null"], "description": "path rate: plan seconds per second"},
    "progress": {"type": ["number", "null"], "description": "plan time / plan duration"},
    "segment": _OPT_STR, "ring": {"type": ["integer", "null"]}, "pass": _OPT_STR,
    "speed_percent": {"type": "number", "description": "speed override [%]"},
    "q_cmd": {**_NUMS, "description": "commanded joint positions [m | rad], the cell's joint order"},
    "q_act": {"type": ["array", "null"], "items": _NUM, "description": "actual joint positions [m | rad]"},
    "following_error_max": {"type": "object", "properties": {"value": _NUM, "joint": _STR, "job_max": _NUM}},
    "gun": {"type": "object", "properties": {"on": {"type": "boolean"}, "flux_l_min": _NUM}},
    "rings_done": {"type": "integer"}, "faults": {"type": "array", "items": {"type": "object"}},
    "interrupted": {"type": ["object", "null"]}, "speed_limited": {"type": ["object", "null"]},
    "cycle": {"type": "object"},
})
EVENT_SCHEMA = _schema("ductpaint.Event", "an event of the job (the objects of …/event); fields by kind", {
    "t": _T, "kind": {"type": "string", "description": "state, command, gun, ring_start, ring_done, fault, ..."},
    "plan_time": _PLAN_T,
})
GUN_SCHEMA = _schema("ductpaint.Gun", "a valve command: the gun timeline", {
    "t": {**_T, "description": "job time [s] of the command"}, "plan_time": _PLAN_T,
    "on": {"type": "boolean"}, "flux_l_min": {"type": ["number", "null"], "description": "flux while on [l/min]"},
    "valve_t": {"type": ["number", "null"],
                "description": "job time [s] the valve follows: t plus the cell's valve delay (journal header)"},
})
CAN_SCHEMA = _schema("ductpaint.CanFrame", "a CAN frame of the candump log", {
    "timestamp": {"type": "number", "description": "the candump stamp [s since the Unix epoch]"},
    "id": {"type": "integer", "description": "arbitration id (CANopen COB-ID)"}, "id_hex": _STR,
    "extended": {"type": "boolean"}, "rx": {"type": "boolean", "description": "received (false: sent by us)"},
    "remote": {"type": "boolean"}, "error_frame": {"type": "boolean"}, "dlc": {"type": "integer"},
    "data": {"type": "array", "items": {"type": "integer"}, "description": "data bytes"}, "channel": _STR,
})


def _joints_schema(names: list[str]) -> bytes:
    per_joint = {"type": "object", "properties": {n: _NUM for n in names}}
    opt = {**per_joint, "type": ["object", "null"]}
    return _schema("ductpaint.Joints", f"commanded and actual joint positions, one every {TRACE_PERIOD_S} s", {
        "t": _T, "plan_time_s": _PLAN_T,
        "commanded": {**per_joint, "description": "[m | rad] by joint name"},
        "actual": {**opt, "description": "[m | rad] by joint name"},
        "following_error": {**opt, "description": "commanded − actual [m | rad] by joint name"},
    })


def _plan_schema(names: list[str]) -> bytes:
    ring = {"type": "object", "properties": {"ring": {"type": "integer"}, "pass": _STR, "t_start": _NUM,
                                             "t_end": _NUM, "nozzle_speed_m_s": _OPT_NUM}}
    return _schema("ductpaint.Plan", "the whole plan: its joints at every knot, its rings and gun events", {
        "name": _STR, "duration_s": _NUM,
        "joints": {"type": "array", "items": {"type": "object", "properties": {"name": _STR, "unit": _STR}}},
        "t": {**_NUMS, "description": "plan time [s] of each knot"},
        "q": {"type": "object", "properties": {n: _NUMS for n in names},
              "description": "joint positions [m | rad] at each knot, by joint name"},
        "rings": {"type": "array", "items": ring, "description": "the rings in painting order (plan time)"},
        "gun_events": {"type": "array", "items": {"type": "object", "properties": {
            "t": _NUM, "on": {"type": "boolean"}, "flux_l_min": _NUM, "ring": {"type": ["integer", "null"]}}}},
    })


def _header(folder: Path, notes: list[str]) -> dict[str, Any]:
    try:
        journal = read_journal(folder / JOURNAL)
    except OSError as exc:
        notes.append(f"{JOURNAL}: cannot read: {exc.strerror or exc}")
        return {}
    if journal and journal[0].get("kind") == "job":
        return journal[0]
    notes.append(f"{JOURNAL}: no job header (no start time, no plan)")
    return {}


def _start_ns(header: dict[str, Any], notes: list[str]) -> int:
    started = header.get("started")
    try:
        when = _dt.datetime.fromisoformat(started)
        if when.tzinfo is None or not 0 <= when.timestamp() <= EPOCH_MAX_S:
            raise ValueError("no time zone, or not a time of this record")
        return int(when.timestamp()) * _NS
    except (TypeError, ValueError, OverflowError, OSError):
        notes.append("the journal header has no usable start time: job time is logged from the epoch")
        return 0


def _plan(header: dict[str, Any], notes: list[str]):
    from ductpaint.plans.errors import PlanError
    from ductpaint.plans.planfile import MANIFEST, load_plan

    plan_dir = header.get("plan_dir")
    if not isinstance(plan_dir, str) or not plan_dir:
        notes.append("the journal names no plan folder: no plan channel")
        return None
    try:
        want = header.get("plan_sha256")
        if want and hashlib.sha256((Path(plan_dir) / MANIFEST).read_bytes()).hexdigest() != want:
            notes.append(f"{plan_dir}: the plan changed since the run: no plan channel")
            return None
        return load_plan(Path(plan_dir))
    except (PlanError, OSError, ValueError) as exc:
        notes.append(f"{plan_dir}: {exc}: no plan channel")
        return None


def _plan_message(plan) -> dict[str, Any]:
    return {"name": plan.name, "duration_s": plan.duration_s,
            "joints": [{"name": j.name, "unit": j.unit} for j in plan.joints],
            "t": plan.t.tolist(), "q": {n: plan.q[:, i].tolist() for i, n in enumerate(plan.joint_names)},
            "rings": [{"ring": s.ring, "pass": s.pass_, "t_start": s.t_start, "t_end": s.t_end,
                       "nozzle_speed_m_s": s.nozzle_speed_m_s} for s in plan.rings],
            "gun_events": [{"t": g.t, "on": g.on, "flux_l_min": g.flux_l_min, "ring": g.ring}
                           for g in plan.gun_events]}


def _positions(v: Any, n: int) -> bool:
    return isinstance(v, list) and len(v) == n and all(_num(x) for x in v)


def _dumps(obj: Any) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def write_mcap(folder: str | Path, out: str | Path) -> dict[str, Any]:
    """Write the run record in ``folder`` as the MCAP file ``out`` (atomically: a file beside it, renamed).

    Returns ``{"file", "channels": {topic: messages}, "skipped": [...], "notes": [...]}``. Raises
    :class:`NotARunRecord`, or an ``OSError`` naming the file that cannot be read or written."""
    folder, out = Path(folder), Path(out)
    check_run_folder(folder)
    skipped: list[str] = []
    notes: list[str] = []
    header = _header(folder, notes)
    start = _start_ns(header, notes)
    plan = _plan(header, notes)
    states = list(_json_lines(folder / "state.jsonl", skipped))
    events = list(_json_lines(folder / "events.jsonl", skipped))
    if plan is not None:
        names = list(plan.joint_names)
    else:  # the joint count most state lines have
        counts = Counter(len(s["q_cmd"]) for _, _, s in states if isinstance(s.get("q_cmd"), list) and s["q_cmd"])
        names = [f"j{i + 1}" for i in range(counts.most_common(1)[0][0] if counts else 0)]
    delays = header.get("valve_delays_s")
    if not (isinstance(delays, list) and len(delays) == 2 and all(map(_num, delays))):
        delays = None

    tmp = out.with_name(out.name + ".tmp")
    try:
        with ExitStack() as files:
            can_log = files.enter_context(open(folder / "can.log", "rb")) if (folder / "can.log").is_file() else None
            f = files.enter_context(open(tmp, "wb"))
            w = Writer(f)
            w.start(profile="", library="ductpaint")
            ch: dict[str, int] = {}
            for topic, name, data in (
                    ("/ductpaint/state", "ductpaint.State", STATE_SCHEMA),
                    ("/ductpaint/events", "ductpaint.Event", EVENT_SCHEMA),
                    ("/ductpaint/joints", "ductpaint.Joints", _joints_schema(names)),
                    ("/ductpaint/gun", "ductpaint.Gun", GUN_SCHEMA),
                    ("/ductpaint/can", "ductpaint.CanFrame", CAN_SCHEMA),
                    ("/ductpaint/plan", "ductpaint.Plan", _plan_schema(names))):
                sid = w.register_schema(name=name, encoding=SchemaEncoding.JSONSchema, data=data)
                ch[topic] = w.register_channel(topic=topic, message_encoding=MessageEncoding.JSON, schema_id=sid)
            count = dict.fromkeys(TOPICS, 0)

            def add(topic: str, log_time: int, data: bytes) -> None:
                w.add_message(ch[topic], log_time=log_time, data=data, publish_time=log_time, sequence=count[topic])
                count[topic] += 1

            w.add_metadata("ductpaint.run_record", {
                "run_dir": str(folder), "time_base": "job time t is logged at started + t; CAN frames at their "
                                                     "candump stamps (ns since the Unix epoch)",
                **{k: v if isinstance(v, str) else json.dumps(v) for k, v in header.items()}})
            if plan is not None:
                add("/ductpaint/plan", start, _dumps(_plan_message(plan)))

            last = None
            for k, raw, s in states:
                t = s.get("t")
                if not _time(t):
                    skipped.append(f"state.jsonl:{k}: t is not a number of seconds in 0..{BOUND:g}")
                    continue
                if last is not None and t <= last:
                    skipped.append(f"state.jsonl:{k}: t {t:g} s is not after the previous record's {last:g} s")
                    continue
                last = t
                at = start + round(t * _NS)
                add("/ductpaint/state", at, raw)
                qc, qa = s.get("q_cmd"), s.get("q_act")
                if not (_positions(qc, len(names)) and (qa is None or _positions(qa, len(names)))):
                    skipped.append(f"state.jsonl:{k}: q_cmd or q_act is not {len(names)} numbers within "
                                   f"±{BOUND:g}: no joints message")
                    continue
                add("/ductpaint/joints", at, _dumps({
                    "t": t, "plan_time_s": s["plan_time_s"] if _num(s.get("plan_time_s")) else None,
                    "commanded": dict(zip(names, qc, strict=True)),
                    "actual": dict(zip(names, qa, strict=True)) if qa is not None else None,
                    "following_error": ({n: c - a for n, c, a in zip(names, qc, qa, strict=True)}
                                        if qa is not None else None)}))

            at_last = None
            for k, raw, e in events:
                t = e.get("t")
                if not _time(t):
                    skipped.append(f"events.jsonl:{k}: t is not a number of seconds in 0..{BOUND:g}")
                    continue
                at = max(start + round(t * _NS), at_last or 0)
                at_last = at
                add("/ductpaint/events", at, raw)
                if e.get("kind") != "gun":
                    continue
                on, flux = e.get("on"), e.get("flux_l_min")
                if not isinstance(on, bool) or (flux is not None and not _num(flux)):
                    skipped.append(f"events.jsonl:{k}: gun event without a true/false on and a numeric flux: "
                                   "no gun message")
                    continue
                add("/ductpaint/gun", at, _dumps({
                    "t": t, "plan_time": e["plan_time"] if _num(e.get("plan_time")) else None, "on": on,
                    "flux_l_min": flux, "valve_t": t + delays[0 if on else 1] if delays else None}))

            if can_log is not None:
                at_last = None
                for m in can_frames(can_log, skipped):
                    at = max(round(m.timestamp * _NS), at_last or 0)
                    at_last = at
                    add("/ductpaint/can", at, _dumps({
                        "timestamp": m.timestamp, "id": m.arbitration_id, "id_hex": f"0x{m.arbitration_id:03X}",
                        "extended": m.is_extended_id, "rx": m.is_rx, "remote": m.is_remote_frame,
                        "error_frame": m.is_error_frame, "dlc": m.dlc, "data": list(m.data or b""),
                        "channel": str(m.channel)}))
            else:
                notes.append("the record has no can.log: no CAN frames")
            w.finish()
        os.replace(tmp, out)
    except BaseException as exc:
        with suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError) and exc.filename == str(tmp):  # name the file asked for, not the temporary
            raise OSError(exc.errno, exc.strerror, str(out)) from None
        raise
    return {"file": str(out), "channels": count, "skipped": skipped, "notes": notes}
