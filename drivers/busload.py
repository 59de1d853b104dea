"""Worst-case CAN bus load of the cyclic traffic for a cell: bits per cycle with bit stuffing.

A standard (11-bit identifier) data frame with n data bytes takes at most ``8n+47+floor((34+8n-1)/4)`` bits on
the wire: 47 bits of frame overhead (SOF, identifier, control, CRC, delimiters, ACK, EOF, intermission) plus
the worst case of one stuff bit per four bits over the 34 + 8n stuffable bits. An 8-byte frame is 135 bits, a
SYNC (no data) 55.

Per cycle the bus carries: one RPDO per axis (target position INTEGER32 + controlword UNSIGNED16, 6 bytes),
one TPDO per axis (position actual value INTEGER32 + statusword UNSIGNED16, 6 bytes), the gun RPDO (digital
outputs UNSIGNED8 + analog output INTEGER16, 3 bytes) and the SYNC. With frame sharing (CiA 301 dummy
mapping), two axes whose device files allow Dummy0007 share one 8-byte RPDO carrying both targets; their
controlwords then travel in a second RPDO sent only when they change (enabling, stopping), so it is not
steady-state traffic. Heartbeats (1 byte) of the master and every node are spread over their periods and
counted as their average per cycle, rounded up.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import canopen

from ductpaint.cell import CellConfig
from ductpaint.drivers.errors import DriveFault

EDS_DIR = Path(__file__).resolve().parent / "eds"
DRIVE_EDS = EDS_DIR / "ductpaint_drive.eds"
GUN_EDS = EDS_DIR / "ductpaint_gun.eds"

AXIS_RPDO_BYTES = 6
AXIS_TPDO_BYTES = 6
SHARED_RPDO_BYTES = 8
GUN_RPDO_BYTES = 3
HEARTBEAT_BYTES = 1


def frame_bits(n_bytes: int) -> int:
    """Worst-case bits of a standard CAN data frame with ``n_bytes`` data bytes, bit stuffing included."""
    if not 0 <= n_bytes <= 8:
        raise ValueError(f"a classic CAN frame carries 0..8 data bytes, not {n_bytes}")
    return 8 * n_bytes + 47 + (34 + 8 * n_bytes - 1) // 4


@dataclass(frozen=True)
class FrameGroup:
    name: str
    count: int  # frames per cycle
    data_bytes: int
    bits: int  # all frames of the group per cycle


@dataclass(frozen=True)
class BusLoad:
    period_s: float
    bitrate: int
    sharing: bool
    groups: tuple[FrameGroup, ...]
    budget: float
    pairs: tuple[tuple[str, str], ...] = ()  # axes sharing an RPDO
    notes: tuple[str, ...] = field(default=())

    @property
    def bits_per_cycle(self) -> int:
        return sum(g.bits for g in self.groups)

    @property
    def frames_per_cycle(self) -> int:
        return sum(g.count for g in self.groups if g.name != "heartbeats (average)")

    @property
    def bits_available(self) -> float:
        return self.bitrate * self.period_s

    @property
    def load(self) -> float:
        """Share of the bit rate used per cycle (0..)."""
        return self.bits_per_cycle / self.bits_available

    @property
    def ok(self) -> bool:
        return self.load <= self.budget

    def as_dict(self) -> dict:
        return {
            "period_s": self.period_s,
            "bitrate": self.bitrate,
            "frame_sharing": self.sharing,
            "bits_per_cycle": self.bits_per_cycle,
            "frames_per_cycle": self.frames_per_cycle,
            "load": round(self.load, 4),
            "budget": self.budget,
            "ok": self.ok,
            "groups": [g.__dict__ for g in self.groups],
            "pairs": [list(p) for p in self.pairs],
            "notes": list(self.notes),
        }

    def summary(self) -> str:
        return (
            f"bus load {self.load:.1%} of {self.bitrate / 1e6:g} Mbit/s per {self.period_s * 1e3:g} ms cycle "
            f"({self.bits_per_cycle} worst-case bits, {self.frames_per_cycle} frames"
            f"{', frame sharing' if self.sharing else ''}; budget {self.budget:.0%})"
        )

    def check(self) -> None:
        """Raise DriveFault when the load exceeds the budget."""
        if not self.ok:
            raise DriveFault(
                f"bus load {self.load:.1%} exceeds the budget {self.budget:.0%} "
                f"({self.bits_per_cycle} bits per {self.period_s * 1e3:g} ms cycle at {self.bitrate} bit/s): "
                "lengthen period_s, raise the bit rate"
                f"{'' if self.sharing else ', or enable bus.frame_sharing where the drives allow it'}"
            )


def can_share(eds: Path | None, node_id: int) -> bool:
    """Whether a drive can share an RPDO: its device file allows Dummy0007 (UNSIGNED32) mapping and has a
    second RPDO (0x1401/0x1601) for the controlword."""
    od = load_od(eds or DRIVE_EDS, node_id)
    return "Dummy0007" in od and 0x1401 in od and 0x1601 in od


def load_od(path: Path, node_id: int) -> canopen.ObjectDictionary:
    """The object dictionary of a device file for ``node_id``, parsed by canopen.

    Parsing takes tens of milliseconds, and a boot, a simulated cell and the bus-load model each need the
    same files: parsed dictionaries are kept per (file, modification time, node id). Nothing in the drivers or
    the simulator changes a dictionary (values live in the nodes and the SDO server's data store).
    """
    try:
        st = os.stat(path)
    except OSError as exc:
        raise DriveFault(f"node {node_id}: cannot read device file {path}: {exc.strerror or exc}") from None
    return _load_od(str(Path(path).resolve()), st.st_mtime_ns, st.st_size, node_id)


@functools.lru_cache(maxsize=256)
def _load_od(path: str, mtime_ns: int, size: int, node_id: int) -> canopen.ObjectDictionary:
    try:
        return canopen.import_od(path, node_id)
    except Exception as exc:  # the parser raises many kinds (configparser errors, ValueError, KeyError)
        raise DriveFault(f"node {node_id}: cannot read device file {path}: {exc}") from None


def share_pairs(cell: CellConfig) -> tuple[tuple[int, int], ...]:
    """Axes (indices, in config order) that share an RPDO: neighbours whose device files allow Dummy0007."""
    pairs: list[tuple[int, int]] = []
    waiting: int | None = None
    for i, j in enumerate(cell.joints):
        if not can_share(j.eds, j.node_id):
            continue
        if waiting is None:
            waiting = i
        else:
            pairs.append((waiting, i))
            waiting = None
    return tuple(pairs)


def bus_load(
    cell: CellConfig, sharing: bool | None = None, period_s: float | None = None, bitrate: int | None = None
) -> BusLoad:
    """The worst-case load of ``cell``'s cyclic traffic (defaults from the cell's bus and cycle)."""
    sharing = cell.bus.frame_sharing if sharing is None else sharing
    period = cell.period_s if period_s is None else period_s
    rate = cell.bus.bitrate if bitrate is None else bitrate
    n = len(cell.joints)
    pairs = share_pairs(cell) if sharing else ()
    shared = 2 * len(pairs)
    groups = []
    if pairs:
        groups.append(
            FrameGroup(
                "shared axis RPDOs (2 targets)",
                len(pairs),
                SHARED_RPDO_BYTES,
                len(pairs) * frame_bits(SHARED_RPDO_BYTES),
            )
        )
    if n - shared:
        groups.append(
            FrameGroup(
                "axis RPDOs (target + controlword)",
                n - shared,
                AXIS_RPDO_BYTES,
                (n - shared) * frame_bits(AXIS_RPDO_BYTES),
            )
        )
    groups += [
        FrameGroup("axis TPDOs (position + statusword)", n, AXIS_TPDO_BYTES, n * frame_bits(AXIS_TPDO_BYTES)),
        FrameGroup("gun RPDO (on/off + flux)", 1, GUN_RPDO_BYTES, frame_bits(GUN_RPDO_BYTES)),
        FrameGroup("SYNC", 1, 0, frame_bits(0)),
    ]
    hb = cell.heartbeat
    per_cycle = period / hb.master_period_s + (n + 1) * period / hb.node_period_s
    groups.append(
        FrameGroup(
            "heartbeats (average)",
            math.ceil(per_cycle),
            HEARTBEAT_BYTES,
            math.ceil(per_cycle * frame_bits(HEARTBEAT_BYTES)),
        )
    )
    notes = []
    if sharing and shared < n:
        alone = [cell.joints[i].name for i in range(n) if all(i not in p for p in pairs)]
        notes.append(f"not sharing (device file lacks Dummy0007, or odd one out): {', '.join(alone)}")
    if pairs:
        notes.append("controlwords of sharing axes go in RPDO2 only when they change (not counted)")
    return BusLoad(
        period,
        rate,
        bool(sharing),
        tuple(groups),
        cell.bus.load_budget,
        tuple((cell.joints[a].name, cell.joints[b].name) for a, b in pairs),
        tuple(notes),
    )
