"""Supervision of the nodes from the frames the cycle reads: heartbeats (lost, back, NMT state), EMCY, feedback
that stops coming, bad frames; each becomes a :class:`DriveEvent`, and a fault is latched until fault_reset."""

from __future__ import annotations

import can

from ductpaint.drivers import cia402
from ductpaint.drivers.layout import _SW_ALERT, NMT_BOOTUP, NMT_OPERATIONAL, NMT_STATE_NAMES, DriveEvent


class Supervision:
    """What :class:`ductpaint.drivers.master.Drivers` watches."""

    def _event(self, node: int, joint: str | None, kind: str, text: str, now_s: float) -> None:
        self._events.append(DriveEvent(node, joint, kind, text, now_s))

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
