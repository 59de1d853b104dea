"""Damaged run records by the thousand: what ``ductpaint report`` makes of them (target: 0 tracebacks, 0 hangs,
0 NaN in its JSON, every refusal one line).

    python bench/bench_fuzz_report.py [--cases N] [--seed S] [--json]

It records one short demo job (a synthetic 6 s plan), then N times copies the record, damages one of its files
(tests/fuzz/records.py: truncated, a bit flipped, junk inserted, or one field of a JSON line replaced by a
value of another type, NaN, inf, a 400-digit number…) and runs ``report --json`` on it in this process with the
figures laid out but not rendered. A case is: reported (exit 0, one JSON line, no NaN or inf in report.json),
refused (exit 2, one line on stderr), or a failure: traceback, hang (over 30 s), multi-line, NaN in the JSON.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import io
import json
import math
import random
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.fuzz.records import FILES, HOWS, damage_record  # noqa: E402

OUTCOMES = ("reported", "refused", "traceback", "hang", "multi-line", "NaN in JSON")
_VALUES = (None, True, False, 0, -1, 10**400, -(10**400), 1e308, math.nan, math.inf, -math.inf, "", "abc", "1.5",
           [], [1.0] * 12, [math.nan] * 10, {"a": 1}, [[1]], "\x00", "é" * 3)


class _Hang(Exception):
    pass


def _alarm(signum, frame):
    raise _Hang


def _no_constant(name: str):
    raise ValueError(name)


def _record(tmp: Path) -> Path:
    from ductpaint.cell import load_cell
    from ductpaint.cli import main
    from ductpaint.plans.planwrite import save_plan
    from ductpaint.plans.synthetic import synthetic_plan

    plan = save_plan(synthetic_plan(load_cell(ROOT / "config" / "cell.yaml"), duration_s=6.0, rings=1), tmp / "plan")
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        rc = main(["demo", "--json", "--no-zenoh", "--plan", str(plan), "--run-dir", str(tmp / "runs")])
    assert rc == 0, "the demo record could not be made"
    (folder,) = (tmp / "runs").iterdir()
    return folder


def _case(record: Path, work: Path, rng: random.Random) -> tuple[str, str]:
    from ductpaint.cli import main

    name, how = rng.choice(FILES), rng.choice(HOWS)
    folder = work / "run"
    if folder.exists():
        shutil.rmtree(folder)
    shutil.copytree(record, folder)
    if not (folder / name).exists():
        return "reported", f"{name} absent"
    damage_record(folder, name, how, rng.randrange(10**9), rng.choice(_VALUES), rng.randbytes(rng.randrange(41)))
    out, err = io.StringIO(), io.StringIO()
    what = f"{name} {how}"
    signal.alarm(30)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = main(["report", str(folder), "--json", "--out", str(folder / "report")])
    except _Hang:
        return "hang", what
    except BaseException as exc:  # what escapes main() is what a user would see as a traceback
        return "traceback", f"{what}: {type(exc).__name__}: {exc}"
    finally:
        signal.alarm(0)
    e = err.getvalue().strip().splitlines()
    if rc == 0:
        try:
            json.loads((folder / "report" / "report.json").read_text(), parse_constant=_no_constant)
        except ValueError:
            return "NaN in JSON", what
        return ("reported" if len(out.getvalue().splitlines()) == 1 else "multi-line"), what
    return ("refused" if rc == 2 and len(e) == 1 else "multi-line"), f"{what}: {e[:2]}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    from matplotlib.figure import Figure

    Figure.savefig = lambda self, path, **kw: Path(path).write_bytes(b"")  # laid out, not rendered
    Figure.tight_layout = lambda self, **kw: None
    signal.signal(signal.SIGALRM, _alarm)
    rng = random.Random(args.seed)
    counts: collections.Counter = collections.Counter()
    failures: list[str] = []
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        record = _record(Path(tmp))
        for _ in range(args.cases):
            t0 = time.perf_counter()
            outcome, what = _case(record, Path(tmp), rng)
            times.append(time.perf_counter() - t0)
            counts[outcome] += 1
            if outcome not in ("reported", "refused"):
                failures.append(f"{outcome}: {what}")
    times.sort()
    res = {"cases": args.cases, "seed": args.seed, **{k: counts[k] for k in OUTCOMES},
           "median_s": round(times[len(times) // 2], 3), "max_s": round(times[-1], 3), "failures": failures[:20]}
    if args.json:
        print(json.dumps(res))
    else:
        print(f"report over {args.cases} damaged records (seed {args.seed}): "
              + ", ".join(f"{k} {counts[k]}" for k in OUTCOMES)
              + f"; per case median {res['median_s']} s, slowest {res['max_s']} s")
        for f in failures[:20]:
            print("  " + f)
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(main())
