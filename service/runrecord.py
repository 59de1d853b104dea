"""Run records: one folder per job, and the crash-safe journal of completed rings.

A run folder (``<run_dir>/<UTC time>-<plan>/``) holds::

    events.jsonl     every event once, one JSON object a line (the same objects as on …/event)
    state.jsonl      the state snapshot every TRACE_PERIOD_S of job time (decimated from the 25 Hz stream)
    can.log          every CAN frame in candump format (written by the drivers through python-can)
    journal.jsonl    the journal: the job and every ring that was finished, crash-safe
    summary.json     the job summary (written at the end)

The journal (format version 1, documented in docs/streamer.md) is JSON lines, each line an object with a
``crc`` field: the CRC-32 of the line's JSON without that field (keys sorted, no spaces). Line 1 is the job
header (``"kind": "job"``), then one ``"kind": "ring"`` line per finished ring in painting order, and a
``"kind": "end"`` line when the job ended cleanly. Every update rewrites the whole file to ``journal.jsonl.tmp``,
fsyncs it, renames it over ``journal.jsonl`` and fsyncs the folder: after a crash the file is the old or the new
version, never a mix. :func:`read_journal` still survives a file cut at any byte (a copy, a disk that lied):
it keeps the lines before the first one that does not parse or whose CRC does not match.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import re
import zlib
from pathlib import Path
from typing import Any

from ductpaint.cell.atomic import write_atomic

JOURNAL = "journal.jsonl"
JOURNAL_VERSION = 1
TRACE_PERIOD_S = 0.2


def _canonical(obj: dict[str, Any]) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def journal_line(obj: dict[str, Any]) -> str:
    body = {k: v for k, v in obj.items() if k != "crc"}
    return _canonical({**body, "crc": zlib.crc32(_canonical(body).encode())}) + "\n"


def _not_json(name: str) -> Any:
    raise ValueError(f"{name} is not JSON")


def read_journal(path: str | Path) -> list[dict[str, Any]]:
    """The valid prefix of a journal: every record up to the first damaged or incomplete line."""
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        return []
    out: list[dict[str, Any]] = []
    for raw in data.split(b"\n"):
        if not raw:
            break
        try:  # NaN/Infinity (which our writer never writes), huge numbers and deep nesting are damage too
            obj = json.loads(raw.decode("utf-8"), parse_constant=_not_json)
        except (UnicodeDecodeError, ValueError, RecursionError):
            break
        if not isinstance(obj, dict) or "crc" not in obj:
            break
        body = {k: v for k, v in obj.items() if k != "crc"}
        if zlib.crc32(_canonical(body).encode()) != obj["crc"]:
            break
        out.append(body)
    # a last line without its newline is complete only if it passed the CRC; anything after a bad line is lost
    return out


def completed_rings(records: list[dict[str, Any]]) -> list[int]:
    """Rings the journal records as painted completely (what a resume after a crash can skip)."""
    return [r["ring"] for r in records if r.get("kind") == "ring" and r.get("complete")]


class Journal:
    """Writes the journal atomically: whole-file rewrite, fsync, rename, fsync of the folder."""

    def __init__(self, folder: Path, header: dict[str, Any]) -> None:
        self.path = folder / JOURNAL
        self.records: list[dict[str, Any]] = [{"kind": "job", "version": JOURNAL_VERSION, **header}]
        self._write()

    def append(self, record: dict[str, Any]) -> None:
        self.records.append(record)
        self._write()

    def _write(self) -> None:
        write_atomic(self.path, "".join(journal_line(r) for r in self.records).encode())


class RunRecord:
    """The files of one job. Written only from the I/O thread, never from the cycle.

    A write that fails (a full disk) is remembered in :attr:`error` and ends the record's writing: the files
    keep what was written before (the journal its last whole version) and the job is never held up by them;
    the command that ran the job reports the error in one line at its end."""

    def __init__(self, root: str | Path, plan_name: str, header: dict[str, Any], folder: str | Path | None = None
                 ) -> None:
        if folder is None:
            stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%S")
            safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", plan_name)[:40] or "plan"
            folder = Path(root) / f"{stamp}-{safe}"
            n = 1
            while folder.exists():
                n += 1
                folder = Path(root) / f"{stamp}-{safe}-{n}"
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.can_log = self.folder / "can.log"
        self.error: str | None = None
        self._events = open(self.folder / "events.jsonl", "a", encoding="utf-8")  # noqa: SIM115 - closed in close()
        self._trace = open(self.folder / "state.jsonl", "a", encoding="utf-8")  # noqa: SIM115
        self.journal = Journal(self.folder, header)
        self._next_trace = 0.0

    def _failed(self, exc: OSError, path: Path) -> None:
        if self.error is None:
            self.error = f"{exc.filename or path}: cannot write the run record: {exc.strerror or exc}"

    def event(self, ev: dict[str, Any]) -> None:
        if self.error is not None:
            return
        try:
            self._events.write(json.dumps(ev, separators=(",", ":")) + "\n")
            if ev.get("kind") == "ring_done":
                self.journal.append({"kind": "ring", **{k: ev.get(k) for k in (
                    "ring", "pass", "t_start", "t_end", "complete", "reason", "speed", "t")}})
        except OSError as exc:
            self._failed(exc, self.folder / "events.jsonl")

    def trace(self, snap: dict[str, Any]) -> None:
        t = float(snap.get("t", 0.0))
        if self.error is None and t + 1e-9 >= self._next_trace:
            try:
                self._trace.write(json.dumps(snap, separators=(",", ":")) + "\n")
            except OSError as exc:
                self._failed(exc, self.folder / "state.jsonl")
            self._next_trace = t + TRACE_PERIOD_S

    def close(self, summary: dict[str, Any]) -> None:
        if self.error is None:
            try:
                self.journal.append({"kind": "end", "state": summary.get("state"),
                                     "plan_time_s": summary.get("plan_time_s")})
                write_atomic(self.folder / "summary.json", (json.dumps(summary, indent=1) + "\n").encode())
            except OSError as exc:
                self._failed(exc, self.folder)
        self._close_files()

    def _close_files(self) -> None:
        for f in (self._events, self._trace):
            try:
                f.flush()
                os.fsync(f.fileno())
            except OSError as exc:
                self._failed(exc, Path(f.name))
            finally:
                try:
                    f.close()  # closes the file even when its last flush fails (and raises that again)
                except OSError as exc:
                    self._failed(exc, Path(f.name))
