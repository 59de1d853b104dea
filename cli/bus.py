"""``ductpaint bus scan --cell CELL [--sim] [--json]``: which nodes answer, and are they what cell.yaml expects.

Per configured node: the NMT state (heartbeat, boot-up or a node guarding answer), 0x1000, the identity 0x1018,
0x1008/0x1009/0x100A where present, the identity against the node's ``identity`` keys in cell.yaml, and the
device file against the device on the objects the master uses. Nodes the configuration does not name are
listed. Exit 0 when every configured node matches, 1 on a mismatch or a node that does not answer, 2 on bad
input. ``--sim`` scans the simulated cell in this process. Nothing is written to any node.
"""

from __future__ import annotations

import argparse

from ductpaint.cell import load_cell
from ductpaint.cli import COMMANDS, EXIT_FAIL, EXIT_OK, UsageError, emit_json
from ductpaint.drivers import open_bus
from ductpaint.drivers.scan import ScanReport, scan_bus


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bus", help=COMMANDS["bus"])
    verbs = p.add_subparsers(dest="bus_verb", required=True, parser_class=type(p))
    s = verbs.add_parser("scan", help="identify every node and check it against cell.yaml and its device file")
    s.add_argument("--cell", required=True, help="cell configuration (YAML)")
    s.add_argument("--sim", action="store_true", help="scan the simulated drives and gun node in this process")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("--credentials", metavar="FILE", help="to ask the cell's service whether it runs (user:password)")
    s.set_defaults(func=run)


def _text(report: ScanReport) -> str:
    lines = []
    for n in report.nodes:
        ident = n.identity
        parts = [f"node {n.node_id:3d} {n.name:<4} {n.nmt or 'not heard':<16}"]
        if n.device_type is not None:
            parts.append(f"type 0x{n.device_type:08X}")
        if ident:
            parts.append(" ".join(f"{k.split('_')[0]} 0x{v:08X}" for k, v in ident.items()))
        if n.names:
            parts.append(" / ".join(repr(v) for v in n.names.values()))
        parts.append("ok" if n.ok else "MISMATCH: " + "; ".join(n.problems))
        lines.append("  ".join(parts))
    unknown = ", ".join(str(u) for u in report.unknown) or "none"
    lines.append(f"nodes on the bus that cell.yaml does not name: {unknown}")
    lines.append("all configured nodes match" if report.ok else
                 f"{sum(not n.ok for n in report.nodes)} of {len(report.nodes)} configured nodes do not match")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    cell = load_cell(args.cell)
    if args.sim:
        from ductpaint.drivers.sim import SimCell
        from ductpaint.service.runner import virtual_cell

        cell = virtual_cell(cell)
        sim = SimCell(cell)
        sim.start()
    else:
        sim = None
        _refuse_while_the_service_runs(cell, args)
    bus = open_bus(cell.bus)
    try:
        report = scan_bus(cell, bus)
    finally:
        bus.shutdown()
        if sim is not None:
            sim.close()
    if args.json:
        emit_json(report.as_dict())
    else:
        print(_text(report))
    return EXIT_OK if report.ok else EXIT_FAIL



def _refuse_while_the_service_runs(cell, args) -> None:
    """A scan puts SDO requests to every node id on the bus: never under a running service's cycle."""
    from ductpaint.service.operator import NoService, SessionRefused, open_session, read_credentials, service_alive

    connect = list(cell.zenoh.listen or cell.zenoh.connect)
    prefix = cell.zenoh.prefix.rstrip("/")
    try:
        session = open_session(connect, read_credentials(args.credentials), timeout_ms=1000)
    except NoService:
        return
    except SessionRefused:
        alive = True  # something serves the cell's endpoint and keeps us out: take it as running
    else:
        try:
            alive = service_alive(session, prefix)
        finally:
            session.close()
    if alive:
        raise UsageError(f"bus scan: the cell's service runs at {', '.join(connect)} ({prefix}/alive): stop it "
                         "first (systemctl stop ductpaint); a scan would put its SDO traffic under the cycle")
