"""Bus scan: which nodes answer, in which NMT state, are they the devices the cell configuration expects, and do
their device files agree with them on the objects the master uses.

Runs only while no cycle runs (commissioning): it owns the bus for a moment, listens for heartbeats and
boot-ups, asks silent configured nodes by node guarding, reads the identity by SDO (canopen's SDO client), and
looks for nodes the configuration does not name with canopen's ``NodeScanner`` (an SDO upload of 0x1000 to
every node id). Nothing is written to any node.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import can
import canopen
from canopen.objectdictionary import ODVariable
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from ductpaint.cell import CellConfig, Identity
from ductpaint.drivers.busload import DRIVE_EDS, GUN_EDS, load_od
from ductpaint.drivers.errors import abort_text
from ductpaint.drivers.layout import NMT_STATE_NAMES, SDO_TIMEOUT_S

ABORT_NO_OBJECT = (0x06020000, 0x06090011)  # object / sub-index does not exist

# the objects the master reads, writes or maps (drivers/boot.py): each must exist on the device where the
# device file lists it; the read-only ones must also have the file's value
_DRIVE_USED = ((0x6041, 0), (0x6064, 0), (0x6060, 0), (0x1017, 0), (0x1016, 1), (0x1400, 1), (0x1600, 0),
               (0x1800, 1), (0x1A00, 0), (0x607A, 0), (0x60C1, 1), (0x60C2, 1), (0x60C2, 2), (0x6065, 0),
               (0x605A, 0), (0x607D, 1), (0x607D, 2), (0x6007, 0))
_GUN_USED = ((0x6200, 1), (0x6411, 1), (0x1017, 0), (0x1016, 1), (0x1400, 1), (0x1600, 0), (0x6206, 1),
             (0x6207, 1))
_COMPARED = ((0x1000, 0), (0x1018, 1), (0x1018, 2), (0x6502, 0))  # read-only values a file states


@dataclass
class NodeScan:
    node_id: int
    name: str | None  # joint name, "gun", or None: a node the configuration does not name
    device_file: str | None
    nmt: str | None = None  # from its heartbeat or boot-up, or a node guarding answer; None: never heard
    device_type: int | None = None
    identity: dict[str, int] = field(default_factory=dict)  # vendor_id, product_code, revision, serial
    names: dict[str, str] = field(default_factory=dict)  # device_name, hardware_version, software_version
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def as_dict(self) -> dict:
        return {"node_id": self.node_id, "name": self.name, "device_file": self.device_file, "nmt": self.nmt,
                "device_type": self.device_type, "identity": self.identity, "names": self.names,
                "ok": self.ok, "problems": self.problems}


@dataclass
class ScanReport:
    nodes: list[NodeScan]  # the configured ones, in configuration order
    unknown: list[int]  # node ids heard or answering that the configuration does not name

    @property
    def ok(self) -> bool:
        return all(n.ok for n in self.nodes)

    def as_dict(self) -> dict:
        return {"ok": self.ok, "nodes": [n.as_dict() for n in self.nodes], "unknown_nodes": self.unknown}


def _decode(raw: bytes, var: ODVariable | None, string: bool) -> int | str:
    if string:
        return raw.decode("latin-1").rstrip("\0 ")
    if var is not None:
        return var.decode_raw(raw)
    return int.from_bytes(raw[:4].ljust(4, b"\0"), "little")


class _Reader:
    """SDO uploads from one node; absent objects give None, a silent node raises SdoCommunicationError."""

    def __init__(self, network: canopen.Network, node_id: int, od: canopen.ObjectDictionary | None) -> None:
        self.od = od
        self.node = canopen.RemoteNode(node_id, od or canopen.ObjectDictionary())
        self.node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT_S  # the boot's: a loaded PC may answer late, not wrongly
        self.node.sdo.MAX_RETRIES = 1  # canopen counts attempts: one, no retry
        network.add_node(self.node)

    def var(self, index: int, sub: int) -> ODVariable | None:
        if self.od is None or index not in self.od:
            return None
        obj = self.od[index]
        if isinstance(obj, ODVariable):
            return obj if sub == 0 else None
        return obj.get(sub)

    def read(self, index: int, sub: int = 0, string: bool = False):
        try:
            raw = self.node.sdo.upload(index, sub)
        except SdoAbortedError as exc:
            if exc.code in ABORT_NO_OBJECT:
                return None
            return exc
        return _decode(raw, self.var(index, sub), string)


def _identity_problems(want: Identity | None, got: dict[str, int]) -> list[str]:
    if want is None:
        return []
    out = []
    for key, label in (("vendor_id", "vendor id"), ("product_code", "product code")):
        w = getattr(want, key)
        if w is not None and got.get(key) != w:
            have = got.get(key)
            out.append(f"{label} 0x{have:08X}, cell.yaml expects 0x{w:08X}" if have is not None
                       else f"no {label} (0x1018), cell.yaml expects 0x{w:08X}")
    if want.revision_min is not None and (got.get("revision") or 0) < want.revision_min:
        out.append(f"revision 0x{got.get('revision') or 0:08X} below the minimum 0x{want.revision_min:08X} "
                   "in cell.yaml")
    return out


def _file_value(var: ODVariable | None):
    if var is None:
        return None
    return var.value if var.value is not None else var.default


def _scan_node(network, nid: int, name: str, eds: Path, identity: Identity | None, used, nmt: dict) -> NodeScan:
    out = NodeScan(nid, name, eds.name)
    od = load_od(eds, nid)
    r = _Reader(network, nid, od)
    try:
        device_type = r.read(0x1000)
    except SdoCommunicationError:
        out.nmt = nmt.get(nid)
        out.problems.append("no SDO answer" + ("" if out.nmt else " and no heartbeat: check power, wiring, "
                                                "node id and the bit rate"))
        return out
    out.nmt = nmt.get(nid)
    out.device_type = device_type if isinstance(device_type, int) else None
    try:
        _read_node(r, out, eds, identity, used, device_type)
    except SdoCommunicationError as exc:  # it answered 0x1000, then went silent: say so, the scan goes on
        out.problems.append(f"stopped answering SDO during the scan ({exc})")
    return out


def _read_node(r: _Reader, out: NodeScan, eds: Path, identity: Identity | None, used, device_type) -> None:
    for key, sub in (("vendor_id", 1), ("product_code", 2), ("revision", 3), ("serial", 4)):
        v = r.read(0x1018, sub)
        if isinstance(v, int):
            out.identity[key] = v
    for key, index in (("device_name", 0x1008), ("hardware_version", 0x1009), ("software_version", 0x100A)):
        v = r.read(index, string=True)
        if isinstance(v, str):
            out.names[key] = v
    out.problems += _identity_problems(identity, out.identity)
    for index, sub in _COMPARED:
        want = _file_value(r.var(index, sub))
        if want is None:
            continue
        got = device_type if index == 0x1000 else r.read(index, sub)
        if isinstance(got, SdoAbortedError):
            out.problems.append(f"0x{index:04X}:{sub:02X}: SDO abort 0x{got.code:08X} ({abort_text(got.code)})")
        elif got != want:
            what = r.var(index, sub).name
            shown = "absent" if got is None else f"0x{got:X}"
            out.problems.append(f"0x{index:04X}:{sub:02X} ({what}) is {shown} on the device, {eds.name} says "
                                f"0x{want:X}")
    for index, sub in used:
        var = r.var(index, sub)
        if var is None or not var.readable:
            continue  # not in the file: the boot skips it (and warns); write-only: cannot be read back
        if r.read(index, sub) is None:  # any other abort (no data right now...) says the object exists
            out.problems.append(f"0x{index:04X}:{sub:02X} ({var.name}) is in {eds.name} but not on the device")


def scan_bus(cell: CellConfig, bus: can.BusABC, listen_s: float = 0.3, search: bool = True) -> ScanReport:
    """Scan ``bus`` (the caller owns it) for the nodes of ``cell`` and any others."""
    network = canopen.Network(bus)
    nmt: dict[int, str] = {}
    master = cell.heartbeat.master_node_id

    def heard(can_id: int, data: bytearray, timestamp: float) -> None:
        if data:
            nmt[can_id - 0x700] = NMT_STATE_NAMES.get(data[0] & 0x7F, f"0x{data[0] & 0x7F:02X}")

    for nid in range(1, 128):
        network.subscribe(0x700 + nid, heard)
    network.connect()
    try:
        time.sleep(listen_s)  # heartbeats at their producer time (the master configures 100 ms)
        configured = [(j.node_id, j.name, j.eds or DRIVE_EDS, j.identity, _DRIVE_USED) for j in cell.joints]
        configured.append((cell.gun.node_id, "gun", cell.gun.eds or GUN_EDS, cell.gun.identity, _GUN_USED))
        silent = [c[0] for c in configured if c[0] not in nmt]
        for nid in silent:  # node guarding: a node without a heartbeat producer answers its state
            bus.send(can.Message(arbitration_id=0x700 + nid, is_remote_frame=True, dlc=1, is_extended_id=False))
        if silent:
            time.sleep(0.1)
        nodes = [_scan_node(network, *c, nmt) for c in configured]
        names = {c[0] for c in configured} | {master}
        if search:
            network.scanner.search()
            time.sleep(SDO_TIMEOUT_S)
        found = set(network.scanner.nodes) | set(nmt)
        return ScanReport(nodes, sorted(found - names))
    finally:
        network.notifier.stop(1.0)
        for nid in list(network):
            del network[nid]
