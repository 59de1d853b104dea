"""Damage to a run record's files, shared by the report fuzz test and ``bench/bench_fuzz_report.py``: one file of
the record (state trace, events, journal, cycle figures) truncated, a bit flipped, junk inserted, or one field of
one JSON line replaced by another value."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ductpaint.service.runrecord import JOURNAL

FILES = ("state.jsonl", "events.jsonl", JOURNAL, "cycles.npz")
HOWS = ("truncate", "flip", "field", "garbage")


def damage_record(folder: Path, name: str, how: str, pos: int, value: Any, junk: bytes) -> None:
    """Damage ``folder/name`` in place; ``pos`` picks the place, ``value`` a field's new value, ``junk`` bytes."""
    path = folder / name
    data = path.read_bytes()
    if how == "truncate":
        data = data[: pos % (len(data) + 1)]
    elif how == "flip":
        i = pos % len(data)
        data = data[:i] + bytes([data[i] ^ (1 << (pos % 8))]) + data[i + 1:]
    elif how == "garbage":
        i = pos % (len(data) + 1)
        data = data[:i] + junk + data[i:]
    elif name.endswith(".jsonl"):
        lines = data.split(b"\n")
        i = pos % max(1, len(lines) - 1)
        try:
            obj = json.loads(lines[i])
            key = sorted(obj)[pos % len(obj)]
            obj[key] = value
            lines[i] = json.dumps(obj).encode()
        except (ValueError, ZeroDivisionError):
            lines[i] = junk
        data = b"\n".join(lines)
    path.write_bytes(data)
