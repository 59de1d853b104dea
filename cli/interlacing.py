"""``ductpaint interlacing [--c C --d D] [--figure PNG] [--json]``: the interlacing variance (paper 2.2.4).

With ``--c`` and ``--d`` (both as shares of the spray width W): v(c, d), the mean film and the film's
extremes over one period. Without: the low-variance regions of Figure 16 found by grid search, the pair the
paper recommends (least variance near d = 0.3) and the pair the planner takes by default (the evenest film,
``interlacing.choose_even``).
"""

from __future__ import annotations

import argparse

import numpy as np

from ductpaint.cli import COMMANDS, UsageError, emit_json
from ductpaint.plans import interlacing


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("interlacing", help=COMMANDS["interlacing"])
    p.add_argument("--c", type=float, help="interlacing distance C / W, in [0, 1 - d]")
    p.add_argument("--d", type=float, help="overlap D / W, in [0, 0.5]")
    p.add_argument("--figure", metavar="PNG", help="write the (c, d) map of Figure 16 here")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def evaluate(c: float, d: float) -> dict:
    v = interlacing.variance(c, d)
    x = np.linspace(0.0, 1.0 - d, 4001)
    f = interlacing.film(x, c, d)
    mean = interlacing.mean(d)
    regions = interlacing.low_variance_regions()
    inside = [r.as_dict() for r in regions
              if r.d_min <= d <= r.d_max and r.c_frac_min <= c / (1.0 - d) <= r.c_frac_max]
    return {"c": c, "d": d, "c_frac": c / (1.0 - d), "v": v, "mean": mean,
            "film_min_rel": float(f.min() / mean), "film_max_rel": float(f.max() / mean),
            "max_deviation": interlacing.max_deviation(c, d),
            "in_region": inside[0] if inside else None}


def run(args: argparse.Namespace) -> int:
    if (args.c is None) != (args.d is None):
        raise UsageError("interlacing: give both --c and --d, or neither")
    grid = interlacing.search_grid()
    if args.c is not None:
        out = {"ok": True, **evaluate(args.c, args.d)}
    else:
        regions = interlacing.low_variance_regions(grid=grid)
        out = {"ok": True, "threshold": interlacing.REGION_THRESHOLD,
               "regions": [r.as_dict() for r in regions], "paper": evaluate(*interlacing.choose()),
               "planner": evaluate(*interlacing.choose_even())}
    if args.figure:
        chosen = (args.c, args.d) if args.c is not None else (out["planner"]["c"], out["planner"]["d"])
        interlacing.figure(args.figure, grid=grid, chosen=chosen)
        out["figure"] = args.figure
    if args.json:
        emit_json(out)
    else:
        _print(out)
    return 0


def _print(out: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    con = Console()

    def point(e: dict) -> str:
        return (f"c = {e['c']:.4f}, d = {e['d']:.4f} (c/(1-d) = {e['c_frac']:.3f}): v = {e['v']:.6f}, "
                f"mean film {e['mean']:.4f}, film {100 * (e['film_min_rel'] - 1):+.1f}% / "
                f"{100 * (e['film_max_rel'] - 1):+.1f}% of the mean")

    if "regions" in out:
        t = Table("d", "c / (1 - d)", "v", "best (c/(1-d), d)",
                  title=f"low-variance regions (v < {out['threshold']:g})")
        for r in out["regions"]:
            t.add_row(f"{r['d_min']:.4f} .. {r['d_max']:.4f}", f"{r['c_frac_min']:.3f} .. {r['c_frac_max']:.3f}",
                      f"{r['v_min']:.6f} .. {r['v_max']:.6f}", f"{r['best_c_frac']:.3f}, {r['best_d']:.4f}")
        con.print(t)
        con.print("the paper's (least variance near d = 0.3): " + point(out["paper"]))
        con.print("the planner's (evenest film, robust to ±3 % wall pitch): " + point(out["planner"]))
    else:
        con.print(point(out))
        con.print("inside a low-variance region" if out["in_region"] else "outside the low-variance regions")
    if "figure" in out:
        con.print(f"figure: {out['figure']}")
