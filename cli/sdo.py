"""``ductpaint sdo read NODE INDEX[:SUB] [--type T]`` / ``ductpaint sdo write NODE INDEX[:SUB] VALUE [--type T]``.

One SDO transfer with canopen's SDO client. When the cell's service is alive (its ``…/alive`` token), the
transfer goes through the service's ``sdo`` verb (operator identity), which refuses it while a job moves and
runs it outside the control cycle; with no service, directly on the cell's bus; ``--sim`` on the simulated cell
in this process. An abort prints its code and meaning and exits 1; bad input exits 2 before any frame.
INDEX is hex (``6041``, ``0x1018:2``); without ``--type`` the node's device file gives the type.
"""

from __future__ import annotations

import argparse
import sys

from ductpaint.cell import load_cell
from ductpaint.cli import COMMANDS, EXIT_FAIL, EXIT_OK, UsageError, emit_json
from ductpaint.cli.cmd import add_connection_args, cell_path
from ductpaint.drivers import open_bus
from ductpaint.drivers import sdo as sdo_io
from ductpaint.drivers.busload import DRIVE_EDS, GUN_EDS, load_od
from ductpaint.drivers.errors import error_code_text


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sdo", help=COMMANDS["sdo"])
    ops = p.add_subparsers(dest="op", required=True, parser_class=type(p))
    for op in ("read", "write"):
        s = ops.add_parser(op, help=f"{op} one object")
        s.add_argument("node", help="node id 1..127")
        s.add_argument("object", metavar="INDEX[:SUB]", help="hex index and sub-index, e.g. 6041 or 0x1018:2")
        if op == "write":
            s.add_argument("value", help="the value (decimal, 0x hex; text for str; hex bytes for hex)")
        s.add_argument("--type", choices=sorted(sdo_io.TYPES), help="data type (default: from the device file)")
        add_connection_args(s)
        s.add_argument("--sim", action="store_true", help="the simulated cell in this process")
        s.add_argument("--json", action="store_true", help="print one JSON object")
        s.set_defaults(func=run)


def _device_var(cell, addr: sdo_io.Address):
    eds = next((j.eds or DRIVE_EDS for j in cell.joints if j.node_id == addr.node), None)
    if eds is None and addr.node == cell.gun.node_id:
        eds = cell.gun.eds or GUN_EDS
    if eds is None:
        return None
    od = load_od(eds, addr.node)
    if addr.index not in od:
        return None
    obj = od[addr.index]
    return obj if not hasattr(obj, "subindices") else obj.get(addr.sub)


def run(args: argparse.Namespace) -> int:
    cell = load_cell(cell_path(args.cell))
    addr = sdo_io.parse_address(args.node, args.object)
    typ = sdo_io.type_name(_device_var(cell, addr), args.type)
    data = None
    if args.op == "write":
        if typ is None:
            raise UsageError(f"sdo write: {addr}: not in the node's device file: give --type "
                             f"({', '.join(sdo_io.TYPES)})")
        data = sdo_io.encode(args.value, typ)
    if not args.sim:
        routed = _through_service(args, cell, addr, typ)
        if routed is not None:
            return routed
    return _direct(args, cell, addr, typ, data)


def _through_service(args, cell, addr: sdo_io.Address, typ: str | None) -> int | None:
    """The transfer through the live service's ``sdo`` verb; None when no service is there."""
    from ductpaint.cli.cmd import endpoints
    from ductpaint.service.operator import (
        NoService,
        SessionRefused,
        open_session,
        read_credentials,
        send_command,
        service_alive,
    )

    connect, prefix = endpoints(cell, args.connect)
    try:
        session = open_session(connect, read_credentials(args.credentials), timeout_ms=1000)
    except NoService:
        return None  # nothing listens: no service owns the bus
    except SessionRefused as exc:
        raise UsageError(f"sdo: a service listens at {', '.join(connect)} but refused the session, so whether "
                         f"it runs a job is unknown: {exc}") from None
    try:
        if not service_alive(session, prefix):
            return None
        body = {"op": args.op, "node": addr.node, "index": addr.index, "sub": addr.sub}
        if typ is not None:
            body["type"] = typ
        if args.op == "write":
            body["value"] = args.value
        try:
            reply = send_command(session, prefix, "sdo", body, 8.0)
        except NoService as exc:
            print(f"ductpaint: sdo: {exc}", file=sys.stderr)
            return EXIT_FAIL
    finally:
        session.close()
    result = reply.get("sdo") or {}
    if reply.get("ok"):
        _print(args, addr, typ, result.get("value"), result.get("raw"), via="service")
        return EXIT_OK
    return _refused(args, addr, str(reply.get("error")), result.get("abort_code"))


def _direct(args, cell, addr: sdo_io.Address, typ: str | None, data: bytes | None) -> int:
    import canopen

    sim = None
    if args.sim:
        from ductpaint.drivers.sim import SimCell
        from ductpaint.service.runner import virtual_cell

        cell = virtual_cell(cell)
        sim = SimCell(cell)
        sim.start()
    bus = open_bus(cell.bus)
    network = canopen.Network(bus).connect()
    try:
        node = canopen.RemoteNode(addr.node, canopen.ObjectDictionary())
        network.add_node(node)
        try:
            if data is None:
                raw = sdo_io.read(node.sdo, addr)
            else:
                sdo_io.write(node.sdo, addr, data)
        except sdo_io.SdoRefused as exc:
            return _refused(args, addr, str(exc), exc.code)
    finally:
        network.notifier.stop(1.0)
        bus.shutdown()
        if sim is not None:
            sim.close()
    if data is None:
        _print(args, addr, typ, sdo_io.decode(raw, typ), raw.hex(), via="bus")
    else:
        _print(args, addr, typ, None, data.hex(), via="bus")
    return EXIT_OK


def _print(args, addr: sdo_io.Address, typ: str | None, value, raw: str | None, via: str) -> None:
    if args.json:
        extra = {"meaning": error_code_text(value)} if addr.index == 0x603F and isinstance(value, int) else {}
        emit_json({"ok": True, "op": args.op, "node": addr.node, "index": addr.index, "sub": addr.sub,
                   "type": typ, "value": value, "raw": raw, "via": via, **extra})
    elif args.op == "read":
        shown = f"{value} (0x{value:X})" if isinstance(value, int) else repr(value)
        if addr.index == 0x603F and isinstance(value, int):  # a drive's error code, in words
            shown += f": {error_code_text(value)}"
        print(f"{addr} = {shown} [{typ or 'raw hex'}]")
    else:
        print(f"{addr} <- {args.value} [{typ}]: written")


def _refused(args, addr: sdo_io.Address, error: str, code: int | None) -> int:
    if args.json:
        emit_json({"ok": False, "op": args.op, "node": addr.node, "index": addr.index, "sub": addr.sub,
                   "error": error, "abort_code": code})
    print(f"ductpaint: sdo {args.op}: {error}", file=sys.stderr)
    return EXIT_FAIL
