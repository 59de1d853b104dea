"""The cyclic process data: ``read`` the TPDOs (and every other frame) that arrived since the last SYNC,
``write`` the RPDOs and the gun output, ``sync``: SYNC and the master heartbeat on their grid. No thread, no
clock of its own; PDOs packed with ``struct``."""

from __future__ import annotations

import can
import numpy as np

from ductpaint.drivers import cia402, gun
from ductpaint.drivers.busload import share_pairs
from ductpaint.drivers.errors import ERR_BUS_OFF, DriveFault, can_error_text, emcy_text
from ductpaint.drivers.layout import _AXIS, _CW, _SHARED, MAX_FRAMES_PER_READ, Feedback


class Cyclic:
    """The cyclic half of :class:`ductpaint.drivers.master.Drivers`."""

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

    # --- the cyclic path ----------------------------------------------------------------------------------

    def _rebase(self, now_s: float) -> None:
        for nid in self._hb_seen:
            self._hb_seen[nid] = now_s
        for ax in self._axes:
            ax.seen_s = now_s

    def read(self, now_s: float) -> Feedback:
        """Take in every frame that arrived since the last call; advance each axis' state machine one step."""
        if not self._booted:
            raise DriveFault("read() before boot: configure and activate the drives first")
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

    def _feedback(self, now_s: float) -> Feedback:
        # the position sampled at SYNC k results from following the target taken at SYNC k-1; an axis that
        # is not enabled follows nothing: its "target" is its actual position, so its following error is 0
        # ten values: plain floats (the same IEEE operations numpy would do, a tenth of the cost each)
        states, pos, fe, over = [], [], [], []
        homing: list[str] | None = None
        enabled = True
        _, _, gains, offsets = self._counts_of
        for i, (ax, gain, offset, window) in enumerate(zip(self._axes, gains, offsets, self._window_of,
                                                            strict=True)):
            s = ax.sm.state
            states.append(s)
            p = (ax.actual - offset) / gain
            pos.append(p)
            if ax.sm.request == cia402.HOME:  # the drive runs its own homing demand: no setpoint to follow
                homing = homing or [""] * len(self._axes)
                homing[i] = ax.sm.homing_status(ax.statusword)
                fe.append(0.0)
                enabled = False
            elif s == cia402.OPERATION_ENABLED and ax.sm.request != cia402.ENABLE:
                fe.append(0.0)  # being disabled or quick-stopped: the drive stops on its own ramp, not a target
            elif s == cia402.OPERATION_ENABLED:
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
        return Feedback(positions, tuple(states), enabled, faulted, np.array(fe), events, dict(self.counters),
                        tuple(homing) if homing else ())

    def write(self, positions, gun_on: bool, flux_l_min: float) -> None:
        """Setpoints for the next SYNC (SI): pack and send the RPDOs. Axes not yet in operation enabled get
        their actual position as target. Raises DriveFault (and sends nothing) for a bad setpoint."""
        if not self._booted:
            raise DriveFault("write() before boot: configure and activate the drives first")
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
            raise DriveFault("sync() before boot: configure and activate the drives first")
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
