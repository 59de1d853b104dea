"""Damage to a run record's files, shared by the report fuzz test and ``bench/bench_fuzz_report.py``: one file of
the record (state trace, events, journal, cycle figures) truncated, a bit flipped, junk inserted, or one field of
one JSON line replaced by another value."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ductpaint.cell import load_cell
from ductpaint.cli import main
from ductpaint.plans.planwrite import save_plan
from ductpaint.plans.synthetic import synthetic_plan
from ductpaint.service.runrecord import JOURNAL

FILES = ("state.jsonl", "events.jsonl", JOURNAL, "cycles.npz")
HOWS = ("truncate", "flip", "field", "garbage")
CELL_YAML = Path(__file__).resolve().parents[2] / "config" / "cell.yaml"


def short_demo_record(tmp: Path, *demo_args: str) -> Path:
    """The run record of a short demo in ``tmp``: a synthetic plan of one ring (6 s), virtual time, no Zenoh;
    ``demo_args`` add to the demo's command line (``--until 4``)."""
    plan = save_plan(synthetic_plan(load_cell(CELL_YAML), duration_s=6.0, rings=1), tmp / "plan")
    assert main(["demo", "--json", "--no-zenoh", "--plan", str(plan), "--run-dir", str(tmp / "runs"),
                 *demo_args]) == 0
    (folder,) = (tmp / "runs").iterdir()
    return folder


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
