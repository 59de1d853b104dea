"""``ductpaint check [PLAN] --cell CELL [--json]``: validate a cell configuration, and a plan against it.

The cell is checked for all that ``run`` needs before it touches the bus: the file itself, every device
file (EDS) present, parsed by canopen and carrying the objects the boot maps, the bus interface one python-can
knows, the Zenoh config file readable by Zenoh, and the bus load within budget. Every fault is reported
(the first, "(and N more)"; ``--json`` lists them all).
"""

from __future__ import annotations

import argparse

from ductpaint.cell import ConfigError, load_cell
from ductpaint.cell.yamlread import many, read_bytes
from ductpaint.cli import COMMANDS, emit_json
from ductpaint.drivers import DriveFault, bus_load
from ductpaint.drivers.busload import DRIVE_EDS, GUN_EDS, load_od
from ductpaint.plans.planfile import load_plan

# objects the boot writes or maps (drivers/boot.py): a device file without them cannot run
_DRIVE_OBJECTS = ((0x6040, None), (0x6041, None), (0x6064, None), (0x1400, None), (0x1600, None), (0x1800, None),
                  (0x1A00, None))
_DRIVE_TARGETS = ((0x607A, None), (0x60C1, 1))  # one of: CSP target position, or interpolated position data
_GUN_OBJECTS = ((0x6200, 1), (0x6411, 1), (0x1400, None), (0x1600, None))


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help=COMMANDS["check"])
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
        # how each joint finds its zero: a job starts only when none is undeclared
        "referencing": {j.name: "absolute" if j.absolute else f"homing method {j.homing.method}" if j.homing
                        else "undeclared" for j in cell.joints},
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


def _has(od, index: int, sub: int | None) -> bool:
    if index not in od:
        return False
    return sub is None or (hasattr(od[index], "subindices") and sub in od[index])


def _device_problems(where: str, eds, node_id: int, gun: bool) -> list[str]:
    try:
        read_bytes(eds, ConfigError, "the device file", max_bytes=16 << 20)  # a FIFO or a folder: refused here
        od = load_od(eds, node_id)
    except (ConfigError, DriveFault) as exc:
        return [f"{where}: {' '.join(str(exc).split())}"]
    if gun:
        missing = [(i, s) for i, s in _GUN_OBJECTS if not _has(od, i, s)]
    else:
        missing = [(i, s) for i, s in _DRIVE_OBJECTS if not _has(od, i, s)]
        if not any(_has(od, i, s) for i, s in _DRIVE_TARGETS):
            missing.append(_DRIVE_TARGETS[0])
    if not missing:
        return []
    names = ", ".join(f"0x{i:04X}" + (f":{s:02X}" if s is not None else "") for i, s in missing)
    return [f"{where}: {eds} lacks {names}: not a device file for this {'gun node' if gun else 'drive'}"]


def cell_problems(cell) -> list[str]:
    """What ``run`` would refuse in a cell file that reads: device files, bus interface, Zenoh config file."""
    from can.interfaces import VALID_INTERFACES

    src = cell.source
    problems: list[str] = []
    for i, j in enumerate(cell.joints):
        problems += _device_problems(f"{src}: joints[{i}].eds", j.eds or DRIVE_EDS, j.node_id, gun=False)
    problems += _device_problems(f"{src}: gun.eds", cell.gun.eds or GUN_EDS, cell.gun.node_id, gun=True)
    if cell.bus.interface not in VALID_INTERFACES:
        problems.append(f"{src}: bus.interface: python-can knows no interface {cell.bus.interface!r} "
                        f"(it knows {', '.join(sorted(VALID_INTERFACES))})")
    if cell.zenoh.config_file is not None:
        problems += _zenoh_problems(cell)
    return problems


def _zenoh_problems(cell) -> list[str]:
    import zenoh

    from ductpaint.service.zenoh_io import zenoh_config

    where = f"{cell.source}: zenoh.config_file"
    try:
        read_bytes(cell.zenoh.config_file, ConfigError, "the Zenoh config file")
        zenoh_config(cell)  # as run builds it
    except ConfigError as exc:
        return [f"{where}: {exc}"]
    except zenoh.ZError as exc:
        reason = " ".join(str(exc).split()).split(" at /", 1)[0]  # drop the Rust source location
        return [f"{where}: {cell.zenoh.config_file}: Zenoh cannot read it: {reason}"]
    return []


def run(args: argparse.Namespace) -> int:
    cell = load_cell(args.cell)
    problems = cell_problems(cell)
    load = bus_load(cell) if not problems else None  # the bus-load model reads the device files too
    if load is not None and not load.ok:
        try:
            load.check()
        except DriveFault as exc:
            problems.append(f"{args.cell}: bus: {exc}")
    if problems:
        raise many(ConfigError, problems)
    from ductpaint.service.zenoh_io import open_control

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
    undeclared = [n for n, how in c["referencing"].items() if how == "undeclared"]
    if undeclared:
        console.print(f"[bold]no job can start[/]: {', '.join(undeclared)} declare neither absolute: true nor a "
                      "homing block (how the drive finds its zero)", highlight=False)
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
