"""Start-up of the command line: how long ``ductpaint cmd status`` takes before it does anything, and what it loads.

    python bench/bench_cli_startup.py [--n 20] [--json]

Runs each command ``--n`` times as a fresh process (``python -m ductpaint.cli …``, ``--help`` so that no
service is needed) and prints the median and p90 wall time, against ``python -c pass`` measured in the same run,
and which heavy libraries the command imported. ``cmd`` and ``monitor`` must load neither pinocchio nor canopen.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time

HEAVY = ("pinocchio", "canopen", "can", "matplotlib", "zenoh", "numpy", "ruckig", "rich", "yaml")
COMMANDS = (("cmd", "status", "--help"), ("monitor", "--help"), ("check", "--help"), ("plan", "--help"), ("--help",))

_PROBE = """
import runpy, sys
sys.argv = ["ductpaint", *{argv!r}]
try:
    runpy.run_module("ductpaint.cli", run_name="__main__")
except SystemExit:
    pass
sys.stderr.write(" ".join(m for m in {heavy!r} if m in sys.modules) + "\\n")
"""


def _times(argv: list[str], n: int) -> list[float]:
    out = []
    for _ in range(n):
        t = time.perf_counter()
        subprocess.run(argv, capture_output=True, check=False)
        out.append(time.perf_counter() - t)
    return out


def _pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, round(q * (len(xs) - 1)))]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    py = sys.executable
    base = _times([py, "-c", "pass"], args.n)
    rows = []
    for argv in COMMANDS:
        ts = _times([py, "-m", "ductpaint.cli", *argv], args.n)
        probe = subprocess.run([py, "-c", _PROBE.format(argv=list(argv), heavy=HEAVY)], capture_output=True,
                               text=True, check=False)
        loaded = probe.stderr.strip().splitlines()[-1].split() if probe.stderr.strip() else []
        rows.append({"command": " ".join(argv), "median_ms": statistics.median(ts) * 1e3,
                     "p90_ms": _pct(ts, 0.9) * 1e3, "loaded": loaded})
    result = {"n": args.n, "python_pass_median_ms": statistics.median(base) * 1e3, "commands": rows}
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"python -c pass: median {result['python_pass_median_ms']:.0f} ms (baseline, same run, n={args.n})")
    for r in rows:
        ratio = r["median_ms"] / result["python_pass_median_ms"]
        print(f"ductpaint {r['command']:<18} median {r['median_ms']:5.0f} ms  p90 {r['p90_ms']:5.0f} ms  "
              f"({ratio:4.1f}x baseline)  loads: {' '.join(r['loaded']) or '-'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
