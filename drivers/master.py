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
import threading
import time
from pathlib import Path

import can
import canopen
import numpy as np
from canopen.sdo.client import SdoClient

from ductpaint.cell import CellConfig
from ductpaint.drivers import cia402
from ductpaint.drivers.boot import Boot, _Network
from ductpaint.drivers.cyclic import Cyclic
from ductpaint.drivers.errors import DriveFault
from ductpaint.drivers.layout import NMT_OPERATIONAL, SDO_TIMEOUT_S, SYNC_ID, DriveEvent, _Axis
from ductpaint.drivers.scaling import Scaling
from ductpaint.drivers.supervision import Supervision


class _SdoSender:
    """What canopen's SdoClient needs of a network while the cycle owns the bus: ``send_message``."""

    def __init__(self, drivers: Drivers) -> None:
        self._drv = drivers

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        msg = can.Message(arbitration_id=can_id, data=bytes(data), is_extended_id=False)
        self._drv.bus.send(msg)
        self._drv._record(msg, False)


class Drivers(Boot, Cyclic, Supervision):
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

    def home(self, joints=None) -> None:
        """Enable these axes and start their homing (controlword bit 4); each drive must be in homing mode
        already (0x6060 = 6, by SDO outside the cycle). ``read()`` reports each one's progress
        (``Feedback.homing``); disable or quick-stop ends it."""
        for ax in self._select(joints):
            ax.sm.ask(cia402.HOME)

    def mode_of(self, joint: str) -> int:
        """The mode of operation the boot chose for a joint (CSP 8, or IP 7): what homing hands back to."""
        return self._select([joint])[0].sm.mode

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
            if self._nmt.get(nid, NMT_OPERATIONAL) != NMT_OPERATIONAL:  # booted or stopped: only a new configure()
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
        """Deactivate (the nodes go pre-operational by the master's word), stop recording. The bus stays open (it
        belongs to the caller)."""
        try:
            self.deactivate()
        except (can.CanError, OSError):
            self._booted = False  # a bus that is gone: the nodes' heartbeat consumers stop the axes instead
        with self._log_lock:
            if self._log is not None:
                try:
                    self._log.stop()
                except OSError as exc:
                    self.log_error = self.log_error or f"cannot write the CAN log: {exc.strerror or exc}"
                self._log = None
