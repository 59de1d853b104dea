"""Boot and configuration (blocking, before the cycle): NMT reset and boot-ups, each node's configuration by
SDO with every write read back, PDO mapping, heartbeats; canopen for NMT, SDO and the device files."""

from __future__ import annotations

import time
from pathlib import Path

import can
import canopen
from canopen.network import MessageListener
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from ductpaint.drivers import cia402, gun
from ductpaint.drivers.busload import DRIVE_EDS, GUN_EDS, bus_load, load_od
from ductpaint.drivers.errors import DriveFault, abort_text
from ductpaint.drivers.layout import (
    ABORT_QUICK_STOP,
    DUMMY_U32,
    EVENT_DRIVEN,
    MODES,
    NMT_BOOTUP,
    NMT_ENTER_PREOPERATIONAL,
    NMT_OPERATIONAL,
    NMT_RESET_COMM,
    NMT_START,
    NMT_STATE_NAMES,
    PDO_DISABLED,
    SDO_TIMEOUT_S,
    SYNCHRONOUS,
    BootReport,
    _Axis,
)


class _NmtWatch(can.Listener):
    """What each node said since the master's NMT command: boot-ups latched as they arrive (the heartbeat that
    follows must not hide one), the last frame heard (for the error), the NMT state of its last heartbeat."""

    def __init__(self, record, expected: set[int]) -> None:
        self.record = record
        self.expected = expected
        self.booted: set[int] = set()
        self.heard: dict[int, str] = {}
        self.nmt: dict[int, int] = {}

    def on_message_received(self, msg: can.Message) -> None:
        self.record(msg, True)
        cob = msg.arbitration_id
        nid, function = cob & 0x7F, cob & 0x780
        if nid not in self.expected or msg.is_extended_id or function in (0x000, 0x600):
            return  # NMT and SDO requests come from a master, not from the node
        if function == 0x700 and msg.dlc >= 1 and not msg.is_remote_frame:
            state = msg.data[0] & 0x7F
            self.nmt[nid] = state
            if state == NMT_BOOTUP:
                self.booted.add(nid)
            self.heard[nid] = f"heartbeat {NMT_STATE_NAMES.get(state, hex(state))}"
        else:
            self.heard[nid] = f"frame 0x{cob:03X}"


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


class Boot:
    """The boot half of :class:`ductpaint.drivers.master.Drivers`."""

    # --- lifecycle: configure, activate, deactivate (ros2_control's names) --------------------------------

    def boot(self, timeout_s: float = 5.0) -> BootReport:
        """:meth:`configure`, then :meth:`activate`: what the service does before its cycle starts."""
        t0 = time.monotonic()
        report = self.configure(timeout_s)
        self.activate(timeout_s)
        report.duration_s = time.monotonic() - t0
        return report

    def configure(self, timeout_s: float = 5.0) -> BootReport:
        """Reset communication, wait for every boot-up, configure every node by SDO (verified by read-back).
        The nodes stay pre-operational (no PDOs) until :meth:`activate`. Raises DriveFault naming the node, the
        object and the abort code."""
        t0 = time.monotonic()
        self._booted = False
        bus_load(self.cell).check()  # refused before a single frame goes out
        network = _Network(self.bus, self._record, self._log_lock, self._stamp)
        self._network = network
        watch = _NmtWatch(self._record, set(self._node_names))
        # the frame is logged before canopen hands it on: a request the boot sends in answer to it is logged after
        notifier = can.Notifier(self.bus, [watch, MessageListener(network)], timeout=0.005)
        report = BootReport([], {}, 0.0)
        try:
            network.send_message(0, bytes([NMT_RESET_COMM, 0]))
            self._wait(lambda: watch.booted >= watch.expected, timeout_s,
                       lambda: self._no_bootup([n for n in watch.expected if n not in watch.booted], watch.heard,
                                               timeout_s))
            for ax in self._axes:
                self._configure_drive(network, ax, report)
            self._configure_gun(network, report)
        finally:
            notifier.stop(timeout=1.0)
        report.duration_s = time.monotonic() - t0
        return report

    def activate(self, timeout_s: float = 5.0) -> None:
        """Start every configured node (NMT start) and wait for its operational heartbeat; from then on the
        cycle's ``read``/``write``/``sync`` run. The axes stay disabled until ``enable``."""
        if self._network is None:
            raise DriveFault("activate() before configure(): configure the nodes first")
        watch = _NmtWatch(self._record, set(self._node_names))
        notifier = can.Notifier(self.bus, [watch], timeout=0.005)
        try:
            self._network.send_message(0, bytes([NMT_START, 0]))
            start_s = max(timeout_s, 3 * self._hb.node_period_s)
            self._wait(
                lambda: all(watch.nmt.get(n) == NMT_OPERATIONAL for n in watch.expected),
                start_s,
                lambda: self._missing(
                    "no heartbeat in operational state",
                    [n for n in watch.expected if watch.nmt.get(n) != NMT_OPERATIONAL],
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

    def deactivate(self) -> None:
        """End the cyclic exchange: every node to pre-operational (NMT), so its PDOs stop by the master's word
        rather than by a lost heartbeat; the cycle's calls are refused until the next :meth:`activate`. An axis
        still enabled reacts as its 0x6007 (abort connection option) says: disable the axes first."""
        if not self._booted:
            return
        self._booted = False
        self._network.send_message(0, bytes([NMT_ENTER_PREOPERATIONAL, 0]))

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
        value, index = _period_code(self.cell.period_s)
        sdo.write_optional([(0x60C2, 1, value), (0x60C2, 2, index)],
                           "0x60C2 (interpolation time period): the drive does not know the cycle period")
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
        self._heartbeats(sdo)
        sdo.write_optional([(0x6007, 0, ABORT_QUICK_STOP)],
                           "0x6007 (abort connection option): when the master's heartbeat stops the drive "
                           "reacts as its firmware does, not by a configured quick stop")
        sdo.write_optional([(0x6065, 0, ax.scaling.distance_to_counts(j.following_error_window))],
                           "0x6065 (following error window): only the master watches the following error")
        # the quick stop option code is per joint, validated against CiA 402 by the config
        sdo.write_optional([(0x605A, 0, j.quick_stop_option)],
                           "0x605A (quick stop option code): the drive's own quick-stop behaviour applies")
        lo, hi = ax.scaling.limits_to_counts(j.position_min, j.position_max)
        sdo.write_optional([(0x607D, 1, lo), (0x607D, 2, hi)],
                           "0x607D (software position limits): only the streamer's limits protect the axis")
        # the first TPDO comes with the first SYNC, after the first cycle's RPDOs: until then the target sent to
        # the (not enabled) axis is the position it stands at, read here, never a stale 0
        ax.actual = ax.target = ax.target_in_effect = ax.target_followed = sdo.read(0x6064, 0)

    def _heartbeats(self, sdo: _Sdo) -> None:
        sdo.write(0x1017, 0, _ms(self._hb.node_period_s))
        sdo.write_optional([(0x1016, 1, self._hb.master_node_id << 16 | _ms(self._hb.consumer_timeout_s))],
                           "0x1016 (heartbeat consumer): the node cannot notice that the master stopped")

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
        self._heartbeats(sdo)
        # on a communication error, output bit 0 takes its error value, which is "gun off"
        sdo.write_optional([(0x6206, 1, gun.GUN_ON_BIT), (0x6207, 1, 0)],
                           "0x6206/0x6207 (error mode/value output): the gun node's own default decides the gun "
                           "state on a communication error")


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

    def write_optional(self, writes: list[tuple[int, int, int]], lacks: str) -> None:
        """Write an object the master can do without, or warn (``lacks``: the object and what its absence
        costs) when the device file does not have all of it."""
        if all(self.has(index, sub) for index, sub, _ in writes):
            for index, sub, value in writes:
                self.write(index, sub, value)
        else:
            self.report.warnings.append(f"{self.who}: {self.eds.name} lacks {lacks}")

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
