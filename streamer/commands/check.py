"""``ductpaint check [PLAN] --cell CELL [--json]``: validate a cell configuration, and a plan against it."""

from __future__ import annotations

import argparse

from cell import load_cell
from drivers import DriveFault, bus_load
from plans.planfile import load_plan
from streamer.cli import emit_json


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help="validate a cell configuration and optionally a plan against it")
    p.add_argument("plan", nargs="?", help="plan folder (manifest.yaml + arrays.npz)")
    p.add_argument("--cell", required=True, help="cell configuration (YAML)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def cell_summary(cell) -> dict:
    return {
        "cell": cell.name,
        "joints": list(cell.joint_names),
        "period_s": cell.period_s,
        "bus": {"interface": cell.bus.interface, "channel": cell.bus.channel, "bitrate": cell.bus.bitrate},
        "gun_node": cell.gun.node_id,
        "zenoh_prefix": cell.zenoh.prefix,
    }


def plan_summary(plan, cell) -> dict:
    (vpk, _), (apk, _), (jpk, _) = plan.trajectory().peaks()
    return {
        "name": plan.name,
        "duration_s": plan.duration_s,
        "samples": int(plan.t.shape[0]),
        "rings": len(plan.rings),
        "gun_on_s": plan.gun_on_s(),
        "paint_l": plan.paint_l(),
        "joints": [
            {
                "name": j.name,
                "unit": j.unit,
                "peak_velocity": float(vpk[i]),
                "velocity_max": j.velocity_max,
                "peak_acceleration": float(apk[i]),
                "acceleration_max": j.acceleration_max,
                "peak_jerk": float(jpk[i]),
                "jerk_max": j.jerk_max,
            }
            for i, j in enumerate(cell.joints)
        ],
        "figures": plan.figures,
    }


def run(args: argparse.Namespace) -> int:
    cell = load_cell(args.cell)
    load = bus_load(cell)
    if not load.ok:
        try:
            load.check()
        except DriveFault as exc:
            raise DriveFault(f"{args.cell}: bus: {exc}") from None
    from streamer.zenoh_io import open_control

    why = open_control(cell)
    control = {"open": why is not None, "why": why}
    out: dict = {"ok": True, "cell": cell_summary(cell) | {"bus_load": load.as_dict(), "control": control}}
    if args.plan:
        out["plan"] = plan_summary(load_plan(args.plan, cell), cell)
    if args.json:
        emit_json(out)
    else:
        _print(out)
    return 0


def _print(out: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    c = out["cell"]
    console.print(f"cell [bold]{c['cell']}[/]: {len(c['joints'])} joints, gun node {c['gun_node']}, "
                  f"{c['bus']['interface']}/{c['bus']['channel']} at {c['bus']['bitrate']} bit/s, "
                  f"cycle {c['period_s'] * 1000:g} ms: valid")
    b = c["bus_load"]
    console.print(f"bus load [bold]{b['load']:.1%}[/] of the bit rate per cycle: {b['bits_per_cycle']} "
                  f"worst-case bits, {b['frames_per_cycle']} frames"
                  f"{', frame sharing' if b['frame_sharing'] else ''} (budget {b['budget']:.0%})",
                  highlight=False)
    ctl = c["control"]
    console.print(f"control is [bold]OPEN[/]: {ctl['why']}; ductpaint run refuses it on the bus (ductpaint "
                  "credentials init writes a configuration with access control)" if ctl["open"] else
                  "control: user/password authentication and access control (deny by default)", highlight=False)
    p = out.get("plan")
    if not p:
        return
    console.print(f"plan [bold]{p['name']}[/]: {p['duration_s']:.1f} s, {p['rings']} rings, gun on "
                  f"{p['gun_on_s']:.1f} s, paint {p['paint_l']:.3f} L: valid")
    table = Table("joint", "peak v", "v max", "peak a", "a max", "peak j", "j max")
    for j in p["joints"]:
        u = j["unit"]
        table.add_row(j["name"], f"{j['peak_velocity']:.3f}", f"{j['velocity_max']:g} {u}/s",
                      f"{j['peak_acceleration']:.3f}", f"{j['acceleration_max']:g} {u}/s²",
                      f"{j['peak_jerk']:.2f}", f"{j['jerk_max']:g} {u}/s³")
    console.print(table)
