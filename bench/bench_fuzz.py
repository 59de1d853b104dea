"""Damaged inputs by the thousand: how every loader handles them (target: 0 tracebacks, 0 hangs, 0 wrongly
accepted, every refusal one line).

    python bench/bench_fuzz.py [--cases N] [--cli N] [--seed S] [--json]

For each kind of input (cell, duct, process, task plan, plan manifest, plan arrays, demo script) it damages
the valid input N times (tests/fuzz/damage.py: truncation, flipped bytes, non-UTF-8 and control bytes,
wrong types, dropped and unknown keys, NaN, inf, 1e308, zero, negative, deep nesting, changed arrays) and
loads each in this process, then runs ``--cli`` of the cases that must be refused through the ``ductpaint``
command (exit status 2 and one line on stderr expected). Prints one row per kind: cases, clean one-line
refusals, valid inputs accepted (a damage that left the input valid: a flipped byte in a comment, a dropped
optional key, a zero where zero is allowed), wrongly accepted, tracebacks, hangs (over 30 s), multi-line
refusals, and the slowest load.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.fuzz.damage import CLI_KINDS, KINDS, Bases, cli_args, damage, loaders, verdict, write_case  # noqa: E402

COLUMNS = ("refused", "accepted", "wrongly accepted", "traceback", "hang", "multi-line")


def _cli(kind: str, case, folder: Path) -> str:
    path = write_case(case, folder / "in")
    script = Path(sys.executable).with_name("ductpaint")
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "ductpaint.cli"]
    try:
        r = subprocess.run([*cmd, *cli_args(kind, path, folder / "out")], capture_output=True, text=True,
                           timeout=120, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    except subprocess.TimeoutExpired:
        return "hang"
    if "Traceback" in r.stderr:
        return "traceback"
    if r.returncode == 0:
        return "wrongly accepted"
    lines = r.stderr.strip().splitlines()
    return "refused" if r.returncode == 2 and len(lines) == 1 else "multi-line"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=1000, help="damaged inputs per kind, loaded in this process")
    ap.add_argument("--cli", type=int, default=10, help="of them, per kind, run through the command")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    table = loaders()
    rows: dict[str, dict] = {}
    bad: list[str] = []
    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        bases = Bases.build(tmp / "bases")
        for kind in KINDS:
            counts: collections.Counter = collections.Counter()
            slowest = 0.0
            must, n_must = [], 0
            for i in range(args.cases):
                case = damage(kind, bases, random.Random(f"{args.seed}-{kind}-{i}"))
                v = verdict(case, write_case(case, tmp / "case"), *table[kind])
                counts[v.outcome] += 1
                slowest = max(slowest, v.seconds)
                if v.outcome not in ("refused", "accepted"):
                    last = v.message.splitlines()[-1] if v.message else ""
                    bad.append(f"{kind} #{i} {case.op}: {v.outcome}: {last}")
                n_must += case.must_refuse
                if case.must_refuse and len(must) < args.cli:
                    must.append(case)
            cli: collections.Counter = collections.Counter()
            if kind in CLI_KINDS:
                for j, case in enumerate(must):
                    outcome = _cli(kind, case, tmp / f"cli-{kind}-{j}")
                    cli[outcome] += 1
                    if outcome != "refused":
                        bad.append(f"{kind} cli {case.op}: {outcome}")
            rows[kind] = {"cases": args.cases, **{c: counts[c] for c in COLUMNS}, "slowest_s": round(slowest, 3),
                          "must_refuse": n_must, "cli": dict(cli)}
    elapsed = time.perf_counter() - t_all
    if args.json:
        print(json.dumps({"rows": rows, "problems": bad, "elapsed_s": round(elapsed, 1)}, indent=1))
        return 1 if bad else 0
    head = ("input", "cases", "certainly invalid", "one-line refusal", "valid, accepted", "wrongly accepted",
            "traceback", "hang", "multi-line", "slowest load", "via ductpaint")
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for kind, r in rows.items():
        cli = ", ".join(f"{n} {k}" for k, n in sorted(r["cli"].items())) or "-"
        print(f"| {kind} | {r['cases']} | {r['must_refuse']} | {r['refused']} | {r['accepted']} | "
              f"{r['wrongly accepted']} | {r['traceback']} | {r['hang']} | {r['multi-line']} | "
              f"{r['slowest_s'] * 1000:.0f} ms | {cli} |")
    total = sum(r["cases"] for r in rows.values())
    print(f"\n{total} damaged inputs in {elapsed:.0f} s; seed {args.seed}")
    for line in bad:
        print("PROBLEM:", line)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
