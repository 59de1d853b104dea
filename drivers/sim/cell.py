"""Simulated drives and gun node of a cell on their own python-can bus instance (same channel as the master).

``step(now_s)`` runs them in lock-step in the caller's thread: advance every node to ``now_s``, process every
pending frame, then produce heartbeats and check the heartbeat consumers. Same inputs, same frames.
``start()`` runs the same steps in a thread on the monotonic clock, for the boot (the master blocks on SDO) or
for real-time runs; ``stop()`` returns to lock-step.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import can

from ductpaint.cell import CellConfig
from ductpaint.drivers.bus import virtual_bus
from ductpaint.drivers.busload import DRIVE_EDS, GUN_EDS
from ductpaint.drivers.errors import DriveFault
from ductpaint.drivers.sim.drive import SimDrive
from ductpaint.drivers.sim.gun import SimGun
from ductpaint.drivers.sim.node import SimNode

_Message = can.Message


class SimCell:
    """The cell's nodes: ``drives`` (by joint order), ``gun``; fault injection by node id."""

    def __init__(
        self,
        cell: CellConfig,
        channel: str | None = None,
        interface: str = "virtual",
        omega: float | None = None,
        initial_positions=None,
        stored_heartbeat_ms: int | dict[int, int] | None = None,
        true_zero: dict[int, int] | None = None,
        **bus_kwargs,
    ) -> None:
        """``stored_heartbeat_ms``: the 0x1017 the nodes keep across resets (their heartbeat then runs from the
        boot-up on), for every node or per node id; None: the device files' values. ``true_zero``: per drive node
        id, the counts (as reported after power-on) at which its home reference lies (default: where it stands,
        the initial position)."""
        self.cell = cell
        stored = (stored_heartbeat_ms if isinstance(stored_heartbeat_ms, dict)
                  else dict.fromkeys([j.node_id for j in cell.joints] + [cell.gun.node_id], stored_heartbeat_ms))
        ch = channel or cell.bus.channel
        self.bus = (virtual_bus(ch, **bus_kwargs) if interface == "virtual"
                    else can.Bus(interface=interface, channel=ch, **bus_kwargs))
        self._lock = threading.RLock()
        # a frame built for one send needs no copy on the fast virtual bus
        self._send_frame = getattr(self.bus, "send_fresh", self.bus.send)
        master = cell.heartbeat.master_node_id
        self.drives: list[SimDrive] = []
        for i, j in enumerate(cell.joints):
            start = (
                0.5 * (j.position_min + j.position_max) if initial_positions is None else initial_positions[i]
            )
            counts = round(j.sign * j.counts_per_unit * start) + j.offset_counts
            kw = {"omega": omega} if omega else {}
            self.drives.append(
                SimDrive(
                    j.node_id,
                    Path(j.eds or DRIVE_EDS),
                    self._send,
                    j.name,
                    master,
                    initial_counts=counts,
                    stored_heartbeat_ms=stored.get(j.node_id),
                    true_zero=(true_zero or {}).get(j.node_id, counts),
                    **kw,
                )
            )
        self.gun = SimGun(cell.gun, Path(cell.gun.eds or GUN_EDS), self._send, master,
                          stored_heartbeat_ms=stored.get(cell.gun.node_id))
        self.nodes: dict[int, SimNode] = {d.id: d for d in self.drives} | {self.gun.id: self.gun}
        self._master_hb = 0x700 + master
        self._rpdo_map: dict[int, list[SimNode]] | None = None
        self._last_now: float | None = None
        self._clock: str | None = None
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self.frames_rx = 0
        self.frames_tx = 0
        for node in self.nodes.values():
            node.boot(0.0)  # power on: every node announces itself

    # --- bus ----------------------------------------------------------------------------------------------

    def _send(self, can_id: int, data: bytes) -> None:
        self.frames_tx += 1
        # positional: timestamp, arbitration_id, is_extended_id, is_remote_frame, is_error_frame, channel, dlc,
        # data (the keyword call costs a third more, for every frame of every node)
        self._send_frame(_Message(0.0, can_id, False, False, False, None, None, data))

    def send_raw(self, can_id: int, data: bytes, dlc: int | None = None) -> None:
        """Put any frame on the bus (malformed or unknown frames for tests)."""
        msg = can.Message(arbitration_id=can_id, data=data, is_extended_id=False)
        if dlc is not None:
            msg.dlc = dlc
        with self._lock:
            self.bus.send(msg)

    def short_pdo(self, node_id: int) -> None:
        """A TPDO of ``node_id`` with 2 data bytes instead of its mapping's 6."""
        self.send_raw(0x180 + node_id, b"\x01\x02")

    # --- lock-step and real time -------------------------------------------------------------------------

    def step(self, now_s: float) -> None:
        """Run every node up to ``now_s`` in the caller's thread (lock-step)."""
        if self._thread is not None:
            raise DriveFault("SimCell.step() while the real-time thread runs: call stop() first")
        with self._lock:
            self._step("lockstep", now_s, None)

    def _step(self, clock: str, now: float, first: can.Message | None) -> None:
        if clock != self._clock or self._last_now is None or now < self._last_now:
            self._clock = clock
            for node in self.nodes.values():
                node.rebase(now)
        self._last_now = now
        for d in self.drives:
            d.advance(now)
        for node in self.nodes.values():
            node.now = now
        msg = first
        recv, dispatch = self.bus.recv, self._dispatch
        while True:
            if msg is None:
                msg = recv(0.0)
                if msg is None:
                    break
            dispatch(msg)
            msg = None
        for node in self.nodes.values():
            node.tick(now)

    def _dispatch(self, msg: can.Message) -> None:
        self.frames_rx += 1
        if msg.is_extended_id or msg.is_error_frame:
            return
        if msg.is_remote_frame:  # node guarding: the node answers its NMT state
            node = self.nodes.get(msg.arbitration_id - 0x700)
            if node is not None and not node.silent:
                node.on_guard()
            return
        cid = msg.arbitration_id
        data = bytes(msg.data)
        nodes = self.nodes
        if 0x200 <= cid < 0x580:  # RPDOs first: most of the frames
            if self._rpdo_map is None:
                self._rpdo_map = {}
                for node in nodes.values():
                    for cob in node.rpdo_ids():
                        self._rpdo_map.setdefault(cob, []).append(node)
            for node in self._rpdo_map.get(cid, ()):
                if not node.silent:
                    node.on_rpdo(cid, data)
        elif cid == 0x000:
            if len(data) >= 2:
                for node in nodes.values():
                    if data[1] in (0, node.id) and not node.silent:
                        node.on_nmt(data[0])
                self._rpdo_map = None
        elif cid == 0x080:
            for node in nodes.values():
                if not node.silent:
                    node.on_sync()
        elif cid == self._master_hb:
            for node in nodes.values():
                if not node.silent:
                    node.on_master_heartbeat(data)
        elif 0x601 <= cid <= 0x67F:
            node = nodes.get(cid - 0x600)
            if node is not None and not node.silent:
                node.on_sdo(data)
                self._rpdo_map = None

    def start(self) -> None:
        """Run the nodes in a thread on the monotonic clock (until ``stop()``)."""
        if self._thread is not None:
            return
        self._running.set()
        self._thread = threading.Thread(target=self._run, name="ductpaint.drivers.sim", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while self._running.is_set():
            msg = self.bus.recv(0.001)
            with self._lock:
                self._step("realtime", time.monotonic(), msg)

    def stop(self) -> None:
        if self._thread is None:
            return
        self._running.clear()
        self._thread.join(timeout=2.0)
        self._thread = None

    def close(self) -> None:
        self.stop()
        self.bus.shutdown()

    def __enter__(self) -> SimCell:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- fault injection ---------------------------------------------------------------------------------

    def node(self, node_id: int) -> SimNode:
        try:
            return self.nodes[node_id]
        except KeyError:
            raise DriveFault(
                f"the simulated cell has no node {node_id} (nodes: {sorted(self.nodes)})"
            ) from None

    def drive(self, node_id: int) -> SimDrive:
        node = self.node(node_id)
        if not isinstance(node, SimDrive):
            raise DriveFault(f"node {node_id} is not a drive")
        return node

    def silence(self, node_id: int, silent: bool = True) -> None:
        """Cut a node off the bus: it neither sends nor receives (its own consumer then loses the master)."""
        with self._lock:
            self.node(node_id).silent = silent

    def inject_emcy(self, node_id: int, code: int, register: int = 0x01, data: bytes = b"") -> None:
        with self._lock:
            self.node(node_id).emcy(code, register, data)

    def fault(self, node_id: int, code: int = 0x2310) -> None:
        """The drive detects a fault (default: continuous over-current): fault reaction, EMCY."""
        with self._lock:
            self.drive(node_id).fault(code)

    def freeze(self, node_id: int, frozen: bool = True) -> None:
        """The drive keeps reporting the position it has now (a stuck encoder value) while it moves on."""
        with self._lock:
            d = self.drive(node_id)
            d.frozen = d.reported_position if frozen else None

    def reboot(self, node_id: int) -> None:
        """Power-cycle a node: it forgets its configuration and sends a boot-up."""
        with self._lock:
            node = self.node(node_id)
            node.boot(node.now)
            self._rpdo_map = None

    def refuse(self, node_id: int, index: int, subindex: int = 0, abort_code: int = 0x06090030) -> None:
        """SDO writes to ``index:subindex`` of that node are aborted with ``abort_code``."""
        with self._lock:
            self.node(node_id).refusals[(index, subindex)] = abort_code
