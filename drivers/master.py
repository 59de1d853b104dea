"""The CANopen master of the cell: boot and configure the drives and the gun node, then the cyclic path.

Boot (blocking, before the cycle) uses the canopen library for NMT and SDO. The cyclic path (``read`` →
streamer update → ``write`` → ``sync``) reads frames from the bus itself, without a Notifier thread, and packs
PDOs with ``struct``: no thread, no clock of its own, so a lock-step run in virtual time is deterministic.

CANopen layout (DESIGN.md section 2): joint RPDO1 0x200+id = target position (0x607A, or 0x60C1:01 in
interpolated position mode) INTEGER32 + controlword UNSIGNED16; TPDO1 0x180+id = position actual value
INTEGER32 + statusword UNSIGNED16, both synchronous (transmission type 1); gun RPDO1 0x200+id (see
``ductpaint.drivers.gun``); SYNC 0x080 and the master heartbeat 0x700+0x7F from ``sync()``.
"""

from __future__ import annotations

import contextlib
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import can
import canopen
import numpy as np
from canopen.network import MessageListener
from canopen.sdo.client import SdoClient
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from ductpaint.cell import CellConfig, JointConfig
from ductpaint.drivers import cia402, gun
from ductpaint.drivers.busload import DRIVE_EDS, GUN_EDS, bus_load, load_od, share_pairs
from ductpaint.drivers.errors import ERR_BUS_OFF, DriveFault, abort_text, can_error_text, emcy_text
from ductpaint.drivers.scaling import Scaling

NMT_START, NMT_RESET_COMM = 0x01, 0x82
NMT_OPERATIONAL, NMT_BOOTUP = 0x05, 0x00
NMT_STATE_NAMES = {0x00: "boot-up", 0x04: "stopped", 0x05: "operational", 0x7F: "pre-operational"}
SYNC_ID = 0x080
ABORT_QUICK_STOP = 3  # 0x6007: on master heartbeat loss, quick stop
SYNCHRONOUS = 1  # PDO transmission type: every SYNC
EVENT_DRIVEN = 0xFF
PDO_DISABLED = 0x80000000
DUMMY_U32 = 0x00070020
SDO_TIMEOUT_S = 1.0  # per attempt (canopen retries once); drives answer in ms, a loaded PC may take longer
MAX_FRAMES_PER_READ = 1000  # a 1 Mbit/s bus carries under 100 frames per 4 ms: the bound only stops a flood
MODES = {cia402.MODE_CSP: "csp", cia402.MODE_IP: "ip"}

_AXIS = struct.Struct("<iH")  # target / actual position INTEGER32 + controlword / statusword UNSIGNED16
_SHARED = struct.Struct("<ii")  # two targets in one RPDO (dummy mapping)
_CW = struct.Struct("<H")
_SW_ALERT = cia402.SW_FAULT | cia402.SW_FOLLOWING_ERROR


@dataclass(frozen=True)
class DriveEvent:
    """Something a node did or failed to do. ``kind``: bootup, heartbeat_lost, nmt_state, emcy, emcy_reset, fault,
    following_error, feedback_missing, bus_error, bad_frame."""

    node: int
    joint: str | None  # joint name, "gun", or None for the bus
    kind: str
    text: str
    time_s: float


@dataclass
class Feedback:
    """What ``read`` returns each cycle (SI units)."""

    positions: np.ndarray  # (n,) m or rad, from the TPDOs of the last SYNC
    axis_states: tuple[str, ...]  # CiA 402 state names (ductpaint.drivers.cia402)
    enabled: bool  # every axis in operation enabled
    faulted: bool  # a drive fault or a fault the master detected, latched until fault_reset()
    following_error: np.ndarray  # (n,) target followed until the last SYNC minus actual, SI (0: not enabled)
    events: list[DriveEvent]
    counters: dict[str, int]


@dataclass
class BootReport:
    warnings: list[str]
    modes: dict[str, str]  # joint -> "csp" | "ip"
    duration_s: float
    sdo_transfers: int = 0


@dataclass
class _Axis:
    joint: JointConfig
    scaling: Scaling
    od: canopen.ObjectDictionary | None = None
    sm: cia402.Axis = field(default_factory=cia402.Axis)
    actual: int = 0  # counts, last TPDO
    statusword: int | None = None
    target: int = 0  # counts, last sent
    target_in_effect: int = 0  # sent before the last SYNC (the drive took it at that SYNC)
    target_followed: int = 0  # sent before the SYNC before: what the drive followed until the last SYNC
    controlword: int = 0
    seen_s: float | None = None
    fault_reported: bool = False
    fe_reported: bool = False
    missing_reported: bool = False


class _SdoSender:
    """What canopen's SdoClient needs of a network while the cycle owns the bus: ``send_message``."""

    def __init__(self, drivers: Drivers) -> None:
        self._drv = drivers

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        msg = can.Message(arbitration_id=can_id, data=bytes(data), is_extended_id=False)
        self._drv.bus.send(msg)
        self._drv._record(msg, False)


class _Network(canopen.Network):
    """canopen's network with every sent frame also recorded (the candump log holds both directions)."""

    def __init__(self, bus: can.BusABC, record, log_lock, stamp) -> None:
        super().__init__(bus)
        self._record = record
        self._log_lock = log_lock
        self._stamp = stamp

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        msg = can.Message(arbitration_id=can_id, data=data, is_extended_id=False, is_remote_frame=remote)
        # causal order in the log: stamped before it goes out, and logged before the Notifier thread can log
        # the reply it causes (that thread records under the same lock)
        with self.send_lock, self._log_lock:
            stamp = self._stamp()
            self.bus.send(msg)
            self._record(msg, False, stamp)


def _period_code(period_s: float) -> tuple[int, int]:
    """0x60C2 (value UNSIGNED8, index INTEGER8): period = value * 10^index s."""
    for index in (-3, -4, -5, -6):
        value = period_s / 10.0**index
        if abs(value - round(value)) < 1e-6 and round(value) <= 255:
            return round(value), index
    raise DriveFault(
        f"cycle period {period_s} s cannot be written to 0x60C2 (value * 10^index, value <= 255)"
    )


def _ms(seconds: float) -> int:
    return max(1, round(seconds * 1000))


class Drivers:
    """The master: ``boot()`` once, then every cycle ``read(now)`` → ``write(...)`` → ``sync(now)``.

    ``bus`` belongs to the caller (``open_bus``); ``close()`` leaves it open. ``can_log``: path of a candump
    (``candump -L``) log of every frame sent and received, written with python-can's CanutilsLogWriter.
    """

    def __init__(self, cell: CellConfig, bus: can.BusABC, can_log: str | Path | None = None) -> None:
        self.cell = cell
        self.bus = bus
        self._axes = [_Axis(j, Scaling.of(j)) for j in cell.joints]
        self._n = len(self._axes)
        self._names = cell.joint_names
        self._gun = cell.gun
        self._hb = cell.heartbeat
        self._log_lock = threading.RLock()  # _Network.send_message holds it around the send and the record
        self.log_error: str | None = None  # why the CAN log ended early (a full disk)
        # a virtual-time run sets this (the cycle, at its start): frames are then stamped log_epoch + the
        # cycle's time, so the log shows the cadence the job ran at and replays at it; None: the wall clock
        self.log_epoch: float | None = None
        try:
            self._log = can.CanutilsLogWriter(str(can_log), channel=cell.bus.channel) if can_log else None
        except OSError as exc:
            raise DriveFault(f"cannot write the CAN log {can_log}: {exc.strerror or exc}") from None
        self._events: list[DriveEvent] = []
        self.counters = {
            "frames_rx": 0,
            "frames_tx": 0,
            "bad_frames": 0,
            "unknown_cob_id": 0,
            "short_frames": 0,
            "emcy": 0,
            "bus_errors": 0,
            "send_errors": 0,
        }
        self._reported_bad: set[tuple[int, str]] = set()
        self._booted = False
        self._faults: set[str] = set()  # latched master-side faults (until fault_reset)
        self._node_names = {a.joint.node_id: a.joint.name for a in self._axes} | {self._gun.node_id: "gun"}
        self._hb_seen: dict[int, float | None] = dict.fromkeys(self._node_names)
        self._hb_lost: set[int] = set()
        self._nmt: dict[int, int] = {}
        self._hb_t0: float | None = None  # the master heartbeat's grid: t0 + k·master_period_s (see sync)
        self._hb_k = 0
        self._hb_slack = cell.period_s / 2
        self._last_now: float | None = None
        self._wrote = False
        self._gun_on = False
        self._gun_flux_raw = 0
        self._syncs = 0
        self._send_fail_since: float | None = None
        self._positions = np.zeros(self._n)
        self._out: list[tuple[can.Message, tuple]] = []
        self._cw_frames: dict[int, can.Message] = {}  # axis index -> controlword RPDO2 (frame sharing)
        self._rx: dict[int, tuple[str, int]] = {}
        self._network: _Network | None = None
        self.last_emcy: dict[int, str] = {}  # node -> its last EMCY, decoded (for the fault's 0x603F report)
        self._sdo_lock = threading.Lock()
        self._sdo_pending: tuple[int, SdoClient] | None = None  # (COB-ID of the answers, client)
        self._pairs: tuple[tuple[int, int], ...] = ()
        # per axis, as plain floats: the limits as write() checks them, counts per SI unit, offset in counts
        self._counts_of = ([j.position_min - 1e-9 for j in cell.joints], [j.position_max + 1e-9 for j in cell.joints],
                           [float(a.scaling.gain) for a in self._axes],
                           [float(a.scaling.offset_counts) for a in self._axes])
        self._window_of = [float(j.following_error_window) for j in cell.joints]
        self._gun_msg = can.Message(
            arbitration_id=0x200 + self._gun.node_id, data=bytearray(3), is_extended_id=False
        )
        self._sync_msg = can.Message(arbitration_id=SYNC_ID, data=b"", is_extended_id=False)
        self._hb_msg = can.Message(
            arbitration_id=0x700 + self._hb.master_node_id,
            data=bytes([NMT_OPERATIONAL]),
            is_extended_id=False,
        )
        self._build_cyclic()

    # --- frames -------------------------------------------------------------------------------------------

    def _record(self, msg: can.Message, rx: bool, stamp: float | None = None) -> None:
        # during boot the Notifier thread records received frames while this thread records sent ones
        with self._log_lock:
            self.counters["frames_rx" if rx else "frames_tx"] += 1
            if self._log is not None:
                # stamped as a sniffer would: when it is logged (received), or just before it went out (sent)
                msg.timestamp = self._stamp() if stamp is None else stamp
                if not rx:  # our own frame (sent, the bus has its copies): write it as it is
                    msg.is_rx = False
                    msg.channel = self.cell.bus.channel
                try:
                    self._log.on_message_received(msg)
                except OSError as exc:  # a full disk: the log ends, the job faults (latched), nothing raises
                    self._log_failed(exc)

    def _log_failed(self, exc: OSError) -> None:
        text = f"cannot write the CAN log {self._log.file.name}: {exc.strerror or exc}"
        self.log_error = text
        log, self._log = self._log, None
        with contextlib.suppress(OSError):
            log.stop()
        self._faults.add("can log")
        self._event(0, None, "log_error", text, self._last_now or 0.0)

    def _stamp(self, now_s: float | None = None) -> float:
        """A log timestamp: the wall clock, or in a virtual-time run the cycle's time (the last one outside it)."""
        if self.log_epoch is None:
            return time.time()
        return self.log_epoch + (now_s if now_s is not None else (self._last_now or 0.0))

    def _send(self, msg: can.Message, now_s: float) -> None:
        stamp = self._stamp(now_s)  # before it goes out: a reply is never stamped ahead of its request
        try:
            self.bus.send(msg)
        except can.CanError as exc:
            self.counters["send_errors"] += 1
            if self._send_fail_since is None:
                self._send_fail_since = now_s
                self._event(0, None, "bus_error", f"sending 0x{msg.arbitration_id:03X} failed: {exc}", now_s)
            elif now_s - self._send_fail_since > self._hb.consumer_timeout_s and "bus" not in self._faults:
                self._faults.add("bus")
                self._event(
                    0,
                    None,
                    "bus_error",
                    f"frames cannot be sent for {now_s - self._send_fail_since:.2f} s:"
                    " the drives will stop on their heartbeat consumers",
                    now_s,
                )
            return
        self._send_fail_since = None
        if self._log is None:
            self.counters["frames_tx"] += 1
        else:
            self._record(msg, False, stamp)

    def _event(self, node: int, joint: str | None, kind: str, text: str, now_s: float) -> None:
        self._events.append(DriveEvent(node, joint, kind, text, now_s))

    def _build_cyclic(self) -> None:
        """The frame tables of the cyclic path: RPDOs out, and what each received COB-ID means."""
        self._pairs = share_pairs(self.cell) if self.cell.bus.frame_sharing else ()
        paired = {i for p in self._pairs for i in p}
        self._out = []
        for a, b in self._pairs:
            msg = can.Message(
                arbitration_id=0x200 + self._axes[a].joint.node_id, data=bytearray(8), is_extended_id=False
            )
            self._out.append((msg, (a, b)))
        for i, ax in enumerate(self._axes):
            if i in paired:
                self._cw_frames[i] = can.Message(
                    arbitration_id=0x300 + ax.joint.node_id, data=bytearray(2), is_extended_id=False
                )
            else:
                self._out.append(
                    (
                        can.Message(
                            arbitration_id=0x200 + ax.joint.node_id, data=bytearray(6), is_extended_id=False
                        ),
                        (i,),
                    )
                )
        self._last_cw: dict[int, int | None] = dict.fromkeys(self._cw_frames)
        rx: dict[int, tuple[str, int]] = {}
        for i, ax in enumerate(self._axes):
            nid = ax.joint.node_id
            rx[0x180 + nid] = ("tpdo", i)
        for nid in self._node_names:
            rx[0x700 + nid] = ("hb", nid)
            rx[0x080 + nid] = ("emcy", nid)
            rx[0x580 + nid] = ("sdo", nid)
        self._rx = rx

    # --- boot ---------------------------------------------------------------------------------------------

    def boot(self, timeout_s: float = 5.0) -> BootReport:
        """Reset communication, wait for every boot-up, configure every node by SDO (verified by read-back),
        start them. Raises DriveFault naming the node, the object and the abort code."""
        t0 = time.monotonic()
        self._booted = False
        bus_load(self.cell).check()  # refused before a single frame goes out
        network = _Network(self.bus, self._record, self._log_lock, self._stamp)
        self._network = network
        expected = set(self._node_names)
        booted: set[int] = set()  # boot-ups latched as they arrive: the heartbeat that follows must not hide one
        heard: dict[int, str] = {}  # node -> the last frame heard from it since the NMT command (what it was)
        nmt: dict[int, int] = {}  # node -> NMT state of its last heartbeat

        class _Watch(can.Listener):
            def on_message_received(inner, msg: can.Message) -> None:
                self._record(msg, True)
                cob = msg.arbitration_id
                nid, function = cob & 0x7F, cob & 0x780
                if nid not in expected or msg.is_extended_id or function in (0x000, 0x600):
                    return  # NMT and SDO requests come from a master, not from the node
                if function == 0x700 and msg.dlc >= 1 and not msg.is_remote_frame:
                    state = msg.data[0] & 0x7F
                    nmt[nid] = state
                    if state == NMT_BOOTUP:
                        booted.add(nid)
                    heard[nid] = f"heartbeat {NMT_STATE_NAMES.get(state, hex(state))}"
                else:
                    heard[nid] = f"frame 0x{cob:03X}"

        # the frame is logged before canopen hands it on: a request the boot sends in answer to it is logged after
        notifier = can.Notifier(self.bus, [_Watch(), MessageListener(network)], timeout=0.005)
        report = BootReport([], {}, 0.0)
        try:
            network.send_message(0, bytes([NMT_RESET_COMM, 0]))
            self._wait(lambda: booted >= expected, timeout_s,
                       lambda: self._no_bootup([n for n in expected if n not in booted], heard, timeout_s))
            for ax in self._axes:
                self._configure_drive(network, ax, report)
            self._configure_gun(network, report)
            nmt.clear()
            network.send_message(0, bytes([NMT_START, 0]))
            start_s = max(timeout_s, 3 * self._hb.node_period_s)
            self._wait(
                lambda: all(nmt.get(n) == NMT_OPERATIONAL for n in expected),
                start_s,
                lambda: self._missing(
                    "no heartbeat in operational state",
                    [n for n in expected if nmt.get(n) != NMT_OPERATIONAL],
                    start_s,
                    "the node did not start (NMT start) or does not produce its heartbeat",
                ),
            )
        finally:
            notifier.stop(timeout=1.0)
        for ax in self._axes:
            ax.sm = cia402.Axis(mode=ax.sm.mode)
            ax.statusword = None
            ax.seen_s = None
        self._nmt = dict.fromkeys(self._node_names, NMT_OPERATIONAL)
        self._hb_seen = dict.fromkeys(self._node_names)
        self._hb_lost.clear()
        self._faults.clear()
        self._hb_t0 = None
        self._last_now = None
        self._syncs = 0
        self._booted = True
        report.duration_s = time.monotonic() - t0
        return report

    def _missing(self, what: str, nodes: list[int], timeout_s: float, hint: str) -> DriveFault:
        names = ", ".join(f"node {n} ({self._node_names[n]})" for n in sorted(nodes))
        return DriveFault(f"boot: {what} within {timeout_s:g} s from {names}: {hint}")

    def _no_bootup(self, nodes: list[int], heard: dict[int, str], timeout_s: float) -> DriveFault:
        """Silent nodes (wiring, power, bit rate) told apart from nodes that talk but did not reset."""
        silent = sorted(n for n in nodes if n not in heard)
        talking = sorted(n for n in nodes if n in heard)
        parts = []
        if silent:
            names = ", ".join(f"node {n} ({self._node_names[n]})" for n in silent)
            parts.append(f"no frame at all within {timeout_s:g} s from {names}: check power, wiring, node ids "
                         "and the bit rate")
        if talking:
            names = ", ".join(f"node {n} ({self._node_names[n]}, last: {heard[n]})" for n in talking)
            parts.append(f"frames but no boot-up within {timeout_s:g} s from {names}: the node is on the bus "
                         "but did not answer NMT reset communication; power-cycle it or check its NMT slave")
        return DriveFault("boot: " + "; ".join(parts))

    @staticmethod
    def _wait(done, timeout_s: float, fail) -> None:
        end = time.monotonic() + timeout_s
        while not done():
            if time.monotonic() > end:
                raise fail()
            time.sleep(0.002)

    def _node(self, network: _Network, nid: int, eds: Path) -> canopen.RemoteNode:
        od = load_od(eds, nid)
        if nid in network:
            del network[nid]
        node = canopen.RemoteNode(nid, od)
        node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT_S
        network.add_node(node)
        return node

    def _configure_drive(self, network: _Network, ax: _Axis, report: BootReport) -> None:
        j = ax.joint
        nid = j.node_id
        eds = j.eds or DRIVE_EDS
        node = self._node(network, nid, eds)
        ax.od = node.object_dictionary
        sdo = _Sdo(node, f"node {nid} ({j.name})", eds, report)
        modes = sdo.read(0x6502, 0) if sdo.has(0x6502) else None
        if modes is None:
            report.warnings.append(
                f"{sdo.who}: {eds.name} lacks 0x6502 (supported drive modes): assuming CSP"
            )
            modes = 0x80
        if modes & 0x80:
            mode = cia402.MODE_CSP
        elif modes & 0x40:
            mode = cia402.MODE_IP
            report.warnings.append(
                f"{sdo.who}: no cyclic synchronous position mode (0x6502 = 0x{modes:08X}): "
                "running interpolated position mode (7), setpoints in 0x60C1:01"
            )
        else:
            raise DriveFault(
                f"{sdo.who}: supports neither cyclic synchronous position (8) nor interpolated "
                f"position mode (7): 0x6502 = 0x{modes:08X}; use a drive that offers one of them"
            )
        ax.sm = cia402.Axis(mode=mode)
        report.modes[j.name] = MODES[mode]
        sdo.write(0x6060, 0, mode)
        if sdo.has(0x60C2, 1) and sdo.has(0x60C2, 2):
            value, index = _period_code(self.cell.period_s)
            sdo.write(0x60C2, 1, value)
            sdo.write(0x60C2, 2, index)
        else:
            report.warnings.append(
                f"{sdo.who}: {eds.name} lacks 0x60C2 (interpolation time period): the drive "
                "does not know the cycle period"
            )
        target = (0x60C1, 1) if mode == cia402.MODE_IP else (0x607A, 0)
        idx = self._axes.index(ax)
        pair = next((p for p in self._pairs if idx in p), None)
        tgt_map = target[0] << 16 | target[1] << 8 | 32
        if pair is None:
            sdo.map_pdo(0x1400, 0x200 + nid, [tgt_map, 0x60400010], SYNCHRONOUS)
            others = (1, 2, 3)
        else:
            first = pair[0] == idx
            cob = 0x200 + self._axes[pair[0]].joint.node_id
            sdo.map_pdo(0x1400, cob, [tgt_map, DUMMY_U32] if first else [DUMMY_U32, tgt_map], SYNCHRONOUS)
            sdo.map_pdo(0x1401, 0x300 + nid, [0x60400010], EVENT_DRIVEN)
            others = (2, 3)
        sdo.map_pdo(0x1800, 0x180 + nid, [0x60640020, 0x60410010], SYNCHRONOUS)
        for k in others:
            sdo.disable_pdo(0x1400 + k)
        for k in (1, 2, 3):
            sdo.disable_pdo(0x1800 + k)
        self._heartbeats(sdo, eds)
        if sdo.has(0x6007):
            sdo.write(0x6007, 0, ABORT_QUICK_STOP)
        else:
            report.warnings.append(
                f"{sdo.who}: {eds.name} lacks 0x6007 (abort connection option): when the "
                "master's heartbeat stops the drive reacts as its firmware does, not by a "
                "configured quick stop"
            )
        if sdo.has(0x6065):
            sdo.write(0x6065, 0, ax.scaling.distance_to_counts(j.following_error_window))
        else:
            report.warnings.append(
                f"{sdo.who}: {eds.name} lacks 0x6065 (following error window): only the "
                "master watches the following error"
            )
        if sdo.has(0x605A):
            sdo.write(0x605A, 0, j.quick_stop_option)  # per joint, validated against CiA 402 by the config
        else:
            report.warnings.append(
                f"{sdo.who}: {eds.name} lacks 0x605A (quick stop option code): the drive's "
                "own quick-stop behaviour applies"
            )
        if sdo.has(0x607D, 1) and sdo.has(0x607D, 2):
            lo, hi = ax.scaling.limits_to_counts(j.position_min, j.position_max)
            sdo.write(0x607D, 1, lo)
            sdo.write(0x607D, 2, hi)
        else:
            report.warnings.append(
                f"{sdo.who}: {eds.name} lacks 0x607D (software position limits): only the "
                "streamer's limits protect the axis"
            )
        # the first TPDO comes with the first SYNC, after the first cycle's RPDOs: until then the target sent to
        # the (not enabled) axis is the position it stands at, read here, never a stale 0
        ax.actual = ax.target = ax.target_in_effect = ax.target_followed = sdo.read(0x6064, 0)

    def _heartbeats(self, sdo: _Sdo, eds: Path) -> None:
        sdo.write(0x1017, 0, _ms(self._hb.node_period_s))
        if sdo.has(0x1016, 1):
            sdo.write(0x1016, 1, self._hb.master_node_id << 16 | _ms(self._hb.consumer_timeout_s))
        else:
            sdo.report.warnings.append(
                f"{sdo.who}: {eds.name} lacks 0x1016 (heartbeat consumer): the node "
                "cannot notice that the master stopped"
            )

    def _configure_gun(self, network: _Network, report: BootReport) -> None:
        g = self._gun
        eds = g.eds or GUN_EDS
        node = self._node(network, g.node_id, eds)
        sdo = _Sdo(node, f"gun node {g.node_id}", eds, report)
        for index in (0x6200, 0x6411):
            if not sdo.has(index, 1):
                raise DriveFault(
                    f"{sdo.who}: {eds} lacks 0x{index:04X}:01; the gun node needs digital output "
                    "0x6200:01 (bit 0 = gun on) and analog output 0x6411:01 (flux)"
                )
        sdo.write(0x6200, 1, 0)
        sdo.write(0x6411, 1, 0)
        sdo.map_pdo(0x1400, 0x200 + g.node_id, list(gun.RPDO_MAPPING), SYNCHRONOUS)
        for k in (1, 2, 3):
            sdo.disable_pdo(0x1400 + k)
        for k in (0, 1, 2, 3):
            sdo.disable_pdo(0x1800 + k)
        self._heartbeats(sdo, eds)
        if sdo.has(0x6206, 1) and sdo.has(0x6207, 1):
            sdo.write(
                0x6206, 1, gun.GUN_ON_BIT
            )  # on a communication error, output bit 0 takes its error value
            sdo.write(0x6207, 1, 0)  # ... which is "gun off"
        else:
            report.warnings.append(
                f"{sdo.who}: {eds.name} lacks 0x6206/0x6207 (error mode/value output): the "
                "gun node's own default decides the gun state on a communication error"
            )

    # --- the cyclic path ----------------------------------------------------------------------------------

    def _rebase(self, now_s: float) -> None:
        for nid in self._hb_seen:
            self._hb_seen[nid] = now_s
        for ax in self._axes:
            ax.seen_s = now_s

    def read(self, now_s: float) -> Feedback:
        """Take in every frame that arrived since the last call; advance each axis' state machine one step."""
        if not self._booted:
            raise DriveFault("read() before boot(): boot the drives first")
        if self._last_now is None or now_s < self._last_now:
            self._rebase(now_s)
        self._last_now = now_s
        recv = self.bus.recv
        rx = self._rx
        axes = self._axes
        log = self._log
        n = 0
        for _ in range(MAX_FRAMES_PER_READ):
            try:
                msg = recv(0.0)
            except can.CanError as exc:
                self.counters["bus_errors"] += 1
                self._event(0, None, "bus_error", f"receiving failed: {exc}", now_s)
                break
            if msg is None:
                break
            n += 1
            if log is not None:
                msg.timestamp = self._stamp(now_s)  # taken off the bus now: a sniffer's stamp
                with self._log_lock:
                    try:
                        log.on_message_received(msg)
                    except OSError as exc:
                        self._log_failed(exc)
                        log = None
            if msg.is_error_frame:
                self.counters["bus_errors"] += 1
                text = can_error_text(msg.arbitration_id, bytes(msg.data))
                if msg.arbitration_id & ERR_BUS_OFF:
                    self._faults.add("bus")  # the controller is off the bus: nothing goes out any more
                self._event(0, None, "bus_error", f"{text} (error frame 0x{msg.arbitration_id:08X} data "
                            f"{bytes(msg.data).hex()})", now_s)
                continue
            h = None if msg.is_extended_id or msg.is_remote_frame else rx.get(msg.arbitration_id)
            if h is None:
                self._bad(msg, "unknown_cob_id", "unknown COB-ID", now_s)
                continue
            kind, i = h
            data = msg.data
            if kind == "tpdo":
                if len(data) < 6:
                    self._bad(msg, "short_frames", f"TPDO with {len(data)} data bytes (6 expected)", now_s)
                    continue
                ax = axes[i]
                ax.actual, ax.statusword = _AXIS.unpack_from(data)
                ax.seen_s = now_s
            elif kind == "hb":
                if len(data) < 1:
                    self._bad(msg, "short_frames", "heartbeat without data", now_s)
                    continue
                self._heartbeat(i, data[0] & 0x7F, now_s)
            elif kind == "emcy":
                if len(data) < 3:
                    self._bad(msg, "short_frames", f"EMCY with {len(data)} data bytes", now_s)
                    continue
                code = data[0] | data[1] << 8
                self.counters["emcy"] += 1
                text = emcy_text(code, data[2], bytes(data[3:8]))
                self.last_emcy[i] = text
                # 0x0000: the node's "error reset / no error" after a fault reset, not a new fault
                self._event(i, self._node_names[i], "emcy_reset" if code == 0 else "emcy", text, now_s)
            else:  # an SDO answer: to the transfer a commissioning thread runs (sdo_client), else nobody asked
                pending = self._sdo_pending
                if pending is not None and pending[0] == msg.arbitration_id:
                    pending[1].on_response(msg.arbitration_id, data, now_s)  # a queue put: never blocks
                else:
                    self._bad(msg, "bad_frames", "SDO response outside boot", now_s)
        else:
            self.counters["bus_errors"] += 1
            self._event(0, None, "bus_error", f"more than {MAX_FRAMES_PER_READ} frames since the last cycle: "
                        "the rest waits for the next one (a node floods the bus?)", now_s)
        self.counters["frames_rx"] += n
        self._watch(now_s)
        return self._feedback(now_s)

    def _bad(self, msg: can.Message, counter: str, reason: str, now_s: float) -> None:
        self.counters[counter] += 1
        if counter != "bad_frames":
            self.counters["bad_frames"] += 1
        key = (msg.arbitration_id, reason)
        if key not in self._reported_bad:  # one event per COB-ID and reason; the counters keep the totals
            self._reported_bad.add(key)
            nid = msg.arbitration_id & 0x7F
            node = nid if nid in self._node_names else 0
            self._event(
                node,
                self._node_names.get(node),
                "bad_frame",
                f"ignored 0x{msg.arbitration_id:03X} [{len(msg.data)}] {bytes(msg.data).hex()}: {reason}"
                " (counted; further ones are not reported)",
                now_s,
            )

    def _heartbeat(self, nid: int, state: int, now_s: float) -> None:
        self._hb_seen[nid] = now_s
        name = self._node_names[nid]
        if nid in self._hb_lost:
            self._hb_lost.discard(nid)
            self._event(nid, name, "heartbeat", "heartbeat back", now_s)
        old = self._nmt.get(nid)
        self._nmt[nid] = state
        if state == old:
            return
        if state == NMT_BOOTUP:
            self._faults.add(f"bootup {nid}")
            self._event(
                nid,
                name,
                "bootup",
                f"node {nid} ({name}) booted unexpectedly: it lost its configuration; boot the drives again",
                now_s,
            )
        elif state != NMT_OPERATIONAL:
            self._faults.add(f"nmt {nid}")
            self._event(
                nid,
                name,
                "nmt_state",
                f"node {nid} ({name}) is {NMT_STATE_NAMES.get(state, hex(state))}, not operational",
                now_s,
            )

    def _watch(self, now_s: float) -> None:
        timeout = self._hb.consumer_timeout_s
        for nid, seen in self._hb_seen.items():
            if seen is not None and nid not in self._hb_lost and now_s - seen > timeout:
                self._hb_lost.add(nid)
                self._faults.add(f"hb {nid}")
                self._event(
                    nid,
                    self._node_names[nid],
                    "heartbeat_lost",
                    f"no heartbeat from node {nid} ({self._node_names[nid]}) for {now_s - seen:.3f} s "
                    f"(timeout {timeout:g} s)",
                    now_s,
                )
        check_fb = self._syncs > 0
        for ax in self._axes:
            sw = ax.statusword
            ax.controlword = ax.sm.update(sw)
            # the checks below change nothing unless a bit is set or was reported (the common case: none)
            if sw is not None and (sw & _SW_ALERT or ax.fault_reported or ax.fe_reported):
                j = ax.joint
                fault = bool(sw & cia402.SW_FAULT)
                if fault and not ax.fault_reported:
                    self._event(
                        j.node_id,
                        j.name,
                        "fault",
                        f"drive {j.name} (node {j.node_id}) reports a fault (statusword 0x{sw:04X})",
                        now_s,
                    )
                ax.fault_reported = fault
                fe = bool(sw & cia402.SW_FOLLOWING_ERROR)
                if fe and not ax.fe_reported:
                    self._event(
                        j.node_id,
                        j.name,
                        "following_error",
                        f"drive {j.name} (node {j.node_id}) reports "
                        f"a following error (statusword 0x{sw:04X})",
                        now_s,
                    )
                    ax.fe_reported = True
                elif not fe and "fe " + j.name not in self._faults:
                    ax.fe_reported = False
            if check_fb and ax.seen_s is not None and now_s - ax.seen_s > timeout:
                if not ax.missing_reported:
                    j = ax.joint
                    ax.missing_reported = True
                    self._faults.add(f"fb {j.name}")
                    self._event(
                        j.node_id,
                        j.name,
                        "feedback_missing",
                        f"no TPDO from {j.name} (node {j.node_id}) for {now_s - ax.seen_s:.3f} s",
                        now_s,
                    )
            elif ax.missing_reported:
                ax.missing_reported = False

    def _feedback(self, now_s: float) -> Feedback:
        # the position sampled at SYNC k results from following the target taken at SYNC k-1; an axis that
        # is not enabled follows nothing: its "target" is its actual position, so its following error is 0
        # ten values: plain floats (the same IEEE operations numpy would do, a tenth of the cost each)
        states, pos, fe, over = [], [], [], []
        enabled = True
        _, _, gains, offsets = self._counts_of
        for i, (ax, gain, offset, window) in enumerate(zip(self._axes, gains, offsets, self._window_of,
                                                            strict=True)):
            s = ax.sm.state
            states.append(s)
            p = (ax.actual - offset) / gain
            pos.append(p)
            if s == cia402.OPERATION_ENABLED:
                e = (ax.target_followed - offset) / gain - p
                fe.append(e)
                if abs(e) > window:
                    over.append(i)
            else:
                fe.append(0.0)
                enabled = False
        self._positions = positions = np.array(pos)
        for i in over:
            ax = self._axes[i]
            key = "fe " + ax.joint.name
            if key not in self._faults and not ax.fe_reported:
                ax.fe_reported = True
                self._faults.add(key)
                self._event(
                    ax.joint.node_id,
                    ax.joint.name,
                    "following_error",
                    f"{ax.joint.name}: following error {fe[i]:+.4g} {ax.joint.unit} exceeds the window "
                    f"{ax.joint.following_error_window:g} {ax.joint.unit} (feedback frozen or axis blocked?)",
                    now_s,
                )
        events, self._events = self._events, []
        faulted = bool(self._faults) or cia402.FAULT in states or cia402.FAULT_REACTION in states
        return Feedback(positions, tuple(states), enabled, faulted, np.array(fe), events, dict(self.counters))

    def write(self, positions, gun_on: bool, flux_l_min: float) -> None:
        """Setpoints for the next SYNC (SI): pack and send the RPDOs. Axes not yet in operation enabled get
        their actual position as target. Raises DriveFault (and sends nothing) for a bad setpoint."""
        if not self._booted:
            raise DriveFault("write() before boot(): boot the drives first")
        q = np.asarray(positions, dtype=float)
        if q.shape != (self._n,):
            raise DriveFault(f"write(): {q.shape} positions for {self._n} joints ({', '.join(self._names)})")
        # ten values: plain floats cost a tenth of a numpy operation each. round() rounds half to even, as rint
        targets = []
        for ax, x, lo, hi, gain, offset in zip(self._axes, q.tolist(), *self._counts_of, strict=True):
            sm = ax.sm
            if sm.state != cia402.OPERATION_ENABLED or sm.request != cia402.ENABLE:
                targets.append(ax.actual)  # not sent as a setpoint: the axis holds where it is; not checked
            elif lo <= x <= hi:  # False for NaN too
                targets.append(round(x * gain + offset))
            else:
                j = ax.joint
                raise DriveFault(
                    f"write(): joint {j.name} setpoint {x} {j.unit} outside its limits "
                    f"[{j.position_min:g}, {j.position_max:g}]: nothing sent"
                )
        flux_raw = gun.flux_to_raw(self._gun, flux_l_min)
        for ax, t in zip(self._axes, targets, strict=True):
            ax.target = t
        self._gun_on, self._gun_flux_raw = bool(gun_on), flux_raw
        self._send_rpdos(self._last_now or 0.0)

    def _send_rpdos(self, now_s: float) -> None:
        axes = self._axes
        send = self._send
        for msg, idx in self._out:
            if len(idx) == 1:
                ax = axes[idx[0]]
                _AXIS.pack_into(msg.data, 0, ax.target, ax.controlword)
            else:
                _SHARED.pack_into(msg.data, 0, axes[idx[0]].target, axes[idx[1]].target)
            send(msg, now_s)
        last_cw = self._last_cw
        for i, msg in self._cw_frames.items():
            cw = axes[i].controlword
            if cw != last_cw[i]:
                last_cw[i] = cw
                _CW.pack_into(msg.data, 0, cw)
                send(msg, now_s)
        gun.RPDO_STRUCT.pack_into(
            self._gun_msg.data, 0, gun.GUN_ON_BIT if self._gun_on else 0, self._gun_flux_raw
        )
        self._send(self._gun_msg, now_s)
        self._wrote = True

    def sync(self, now_s: float) -> None:
        """Send the SYNC (the RPDOs take effect on it) and the master heartbeat when due. Call it every cycle:
        if the loop stops, both stop, and the nodes' heartbeat consumers stop the axes and close the gun."""
        if not self._booted:
            raise DriveFault("sync() before boot(): boot the drives first")
        if not self._wrote:
            # nothing written this cycle (the write failed): hold the last setpoints, keep the state machines
            # going, close the gun (no paint without a setpoint the streamer stands behind)
            for ax in self._axes:
                if not (ax.sm.enabled and ax.sm.request == cia402.ENABLE):
                    ax.target = ax.actual
            self._gun_on, self._gun_flux_raw = False, 0
            self._send_rpdos(now_s)
        self._send(self._sync_msg, now_s)
        self._syncs += 1
        for ax in self._axes:
            ax.target_followed = ax.target_in_effect
            ax.target_in_effect = ax.target
        # the heartbeat on a fixed grid t0 + k·period from the first SYNC (never now + period: that drifts by a
        # cycle's phase each time); half a cycle of slack for wake-up jitter and rounding; after a stall the
        # missed ones are skipped, not sent in a burst; a clock that went back (a new run) restarts the grid
        t0 = self._hb_t0
        if t0 is None or now_s < t0 + self._hb_k * self._hb.master_period_s - 1.0:
            self._hb_t0, self._hb_k = now_s, 0
            self._send(self._hb_msg, now_s)
        else:
            k = int((now_s - t0 + self._hb_slack) // self._hb.master_period_s)
            if k > self._hb_k:
                self._hb_k = k
                self._send(self._hb_msg, now_s)
        self._wrote = False

    # --- axis requests (one step per cycle, never blocking) -------------------------------------------------

    def _select(self, joints) -> list[_Axis]:
        if joints is None:
            return self._axes
        out = []
        for j in joints:
            if isinstance(j, int) and 0 <= j < self._n:
                out.append(self._axes[j])
            elif j in self._names:
                out.append(self._axes[self._names.index(j)])
            else:
                raise DriveFault(f"no joint {j!r} (joints: {', '.join(self._names)})")
        return out

    def enable(self, joints=None) -> None:
        for ax in self._select(joints):
            ax.sm.ask(cia402.ENABLE)

    def disable(self, joints=None) -> None:
        for ax in self._select(joints):
            ax.sm.ask(cia402.DISABLE)

    def quick_stop(self, joints=None) -> None:
        for ax in self._select(joints):
            ax.sm.ask(cia402.QUICK_STOP)

    def fault_reset(self, joints=None) -> None:
        """Reset drive faults (controlword bit 7 edge) and clear the faults the master latched. A cause that
        persists (a node still silent, still not operational) is detected and reported again. With ``joints``,
        only those axes: the others keep their state, and only the faults latched for those axes and their
        nodes are cleared."""
        axes = self._select(joints)
        for ax in axes:
            if ax.sm.state in (cia402.FAULT, cia402.FAULT_REACTION):  # axes without a fault keep going
                ax.sm.ask(cia402.FAULT_RESET)
            ax.fe_reported = False
            ax.missing_reported = False
        if joints is None:
            self._faults.clear()
            self._hb_lost.clear()
            self._send_fail_since = None
            nodes = set(self._nmt)
        else:
            nodes = {ax.joint.node_id for ax in axes}
            names = {ax.joint.name for ax in axes}
            self._faults -= {f for f in self._faults if f.split(" ", 1)[-1] in names
                             or f.split(" ", 1)[-1] in {str(n) for n in nodes}}
            self._hb_lost -= nodes
        for nid in nodes:
            if self._nmt.get(nid, NMT_OPERATIONAL) != NMT_OPERATIONAL:  # booted or stopped: only a new boot()
                self._faults.add(f"nmt {nid}")

    @contextlib.contextmanager
    def sdo_client(self, node_id: int):
        """canopen's SDO client for a configured node while the cycle runs, for any thread but the cycle's: its
        requests go straight to the bus and ``read()`` hands it the node's answers (0x580+id), so a transfer
        neither runs in the cycle nor holds it (the cycle keeps its SYNC and heartbeat cadence; an SDO frame
        is one more 8-byte frame between cycles). One transfer at a time; it times out if no cycle runs."""
        if node_id not in self._node_names:
            raise DriveFault(f"sdo: node {node_id} is not in the cell (nodes: {sorted(self._node_names)})")
        with self._sdo_lock:
            client = SdoClient(0x600 + node_id, 0x580 + node_id, canopen.ObjectDictionary())
            client.RESPONSE_TIMEOUT = SDO_TIMEOUT_S
            client.network = _SdoSender(self)
            self._sdo_pending = (0x580 + node_id, client)
            try:
                yield client
            finally:
                self._sdo_pending = None

    @property
    def positions(self) -> np.ndarray:
        return self._positions

    def close(self) -> None:
        """Stop recording. The bus stays open (it belongs to the caller)."""
        self._booted = False
        with self._log_lock:
            if self._log is not None:
                try:
                    self._log.stop()
                except OSError as exc:
                    self.log_error = self.log_error or f"cannot write the CAN log: {exc.strerror or exc}"
                self._log = None


class _Sdo:
    """SDO writes verified by read-back, with errors that name the node, the object and the abort code."""

    def __init__(self, node: canopen.RemoteNode, who: str, eds: Path, report: BootReport) -> None:
        self.node = node
        self.od = node.object_dictionary
        self.who = who
        self.eds = eds
        self.report = report

    def has(self, index: int, sub: int = 0) -> bool:
        if index not in self.od:
            return False
        obj = self.od[index]
        return isinstance(obj, canopen.objectdictionary.ODVariable) or sub in obj

    def _var(self, index: int, sub: int):
        obj = self.od[index]
        return obj if isinstance(obj, canopen.objectdictionary.ODVariable) else obj[sub]

    def _name(self, index: int, sub: int) -> str:
        try:
            return f"0x{index:04X}:{sub:02X} ({self._var(index, sub).name})"
        except KeyError:
            return f"0x{index:04X}:{sub:02X}"

    def read(self, index: int, sub: int) -> int:
        var = self._var(index, sub)
        try:
            raw = self.node.sdo.upload(index, sub)
        except SdoAbortedError as exc:
            raise DriveFault(
                f"{self.who}: reading {self._name(index, sub)} refused: SDO abort "
                f"0x{exc.code:08X} ({abort_text(exc.code)})"
            ) from None
        except SdoCommunicationError as exc:
            raise DriveFault(f"{self.who}: reading {self._name(index, sub)}: no SDO answer ({exc})") from None
        finally:
            self.report.sdo_transfers += 1
        return var.decode_raw(raw)

    def write(self, index: int, sub: int, value: int) -> None:
        var = self._var(index, sub)
        what = f"{self._name(index, sub)} = {value} (0x{value & 0xFFFFFFFF:X})"
        try:
            self.node.sdo.download(index, sub, var.encode_raw(value))
        except SdoAbortedError as exc:
            raise DriveFault(
                f"{self.who}: writing {what} refused: SDO abort 0x{exc.code:08X} ({abort_text(exc.code)})"
            ) from None
        except SdoCommunicationError as exc:
            raise DriveFault(f"{self.who}: writing {what}: no SDO answer ({exc})") from None
        finally:
            self.report.sdo_transfers += 1
        back = self.read(index, sub)
        if back != value:
            raise DriveFault(f"{self.who}: wrote {what} but it reads back {back}: the device did not take it")

    def map_pdo(self, comm: int, cob_id: int, entries: list[int], transmission: int) -> None:
        mapping = comm + 0x200
        if not self.has(comm, 1) or not self.has(mapping, 0):
            raise DriveFault(f"{self.who}: {self.eds.name} lacks PDO objects 0x{comm:04X}/0x{mapping:04X}")
        for e in entries:
            index, sub = e >> 16, e >> 8 & 0xFF
            if index <= 7:  # dummy entry
                if f"Dummy{index:04d}" not in self.od:
                    raise DriveFault(
                        f"{self.who}: {self.eds.name} does not allow dummy mapping Dummy{index:04d}"
                    )
                continue
            if not self.has(index, sub) or not self._var(index, sub).pdo_mappable:
                raise DriveFault(
                    f"{self.who}: {self.eds.name}: 0x{index:04X}:{sub:02X} cannot be mapped to a PDO"
                )
        if not self.has(mapping, len(entries)):
            raise DriveFault(f"{self.who}: 0x{mapping:04X} has fewer than {len(entries)} mapping entries")
        self.write(comm, 1, cob_id | PDO_DISABLED)
        self.write(mapping, 0, 0)
        for k, e in enumerate(entries, start=1):
            self.write(mapping, k, e)
        self.write(mapping, 0, len(entries))
        self.write(comm, 2, transmission)
        self.write(comm, 1, cob_id)

    def disable_pdo(self, comm: int) -> None:
        if not self.has(comm, 1):
            return
        cob = self.read(comm, 1)
        if not cob & PDO_DISABLED:
            self.write(comm, 1, cob | PDO_DISABLED)
