"""Fault injection on the simulated devices: each gives the right event, state and gun reaction."""

from __future__ import annotations

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ductpaint.drivers.sim.node import NMT_PRE_OPERATIONAL


@pytest.fixture
def painting(rig):
    """Enabled and painting: the gun is open, the axes hold position."""
    rig.enable()
    rig.run(5, gun_on=True, flux=0.17)
    assert rig.sim.gun.output_on
    rig.events.clear()
    return rig


def _streamer(rig):
    """What the streamer does on a fault: close the gun, hold the position."""

    def q(t, fb):
        return fb.positions

    return {"positions": q, "gun_on": False}


def _of(rig, kind, node):
    return [e for e in rig.events if e.kind == kind and e.node == node]


def test_a_silent_node_is_reported_and_stops_itself(painting):
    rig = painting
    rig.sim.silence(3)
    hb = rig.cell.heartbeat.consumer_timeout_s
    fb = rig.until(
        lambda fb: _of(rig, "heartbeat_lost", 3) and _of(rig, "feedback_missing", 3),
        int(2 * hb / rig.cell.period_s),
        gun_on=True,
        flux=0.17,
    )
    assert fb.faulted
    assert "no heartbeat from node 3 (j3)" in _of(rig, "heartbeat_lost", 3)[0].text
    assert _of(rig, "feedback_missing", 3)
    assert {e.node for e in rig.events} == {3}
    # the drive, cut off, lost the master's heartbeat too and quick-stopped (0x6007 = 3, 0x605A = 2)
    assert rig.sim.drive(3).master_lost
    assert rig.sim.drive(3).state == "switch_on_disabled"
    rig.run(1, **_streamer(rig))
    assert not rig.sim.gun.output_on and rig.sim.gun.records[-1].reason == "command"


def test_an_emcy_is_decoded_to_text(painting):
    rig = painting
    rig.sim.inject_emcy(4, 0x4310, 0x09, b"\x2a")
    fb = rig.cycle(gun_on=True, flux=0.17)
    fb = rig.cycle(gun_on=True, flux=0.17)
    (e,) = _of(rig, "emcy", 4)
    assert e.joint == "j4"
    assert e.text == (
        "EMCY 0x4310 excess temperature drive (class Temperature), error register 0x09 (generic, "
        "temperature), data 2a00000000"
    )
    assert fb.enabled and not fb.faulted  # a warning: the drive still runs
    assert fb.counters["emcy"] == 1


def test_a_drive_fault_gives_emcy_fault_and_a_reset_path(painting):
    rig = painting
    rig.sim.fault(5)  # over-current
    fb = rig.until(lambda fb: fb.axis_states[4] == "fault", 10, gun_on=True, flux=0.17)
    assert fb.faulted and not fb.enabled
    assert "continuous over-current" in _of(rig, "emcy", 5)[0].text
    assert "drive j5 (node 5) reports a fault (statusword 0x" in _of(rig, "fault", 5)[0].text
    assert all(s == "operation_enabled" for i, s in enumerate(fb.axis_states) if i != 4)
    fb = rig.cycle(**_streamer(rig))
    rig.cycle(**_streamer(rig))
    assert not rig.sim.gun.output_on
    rig.drv.fault_reset()
    fb = rig.until(lambda fb: fb.axis_states[4] == "switch_on_disabled", 10, **_streamer(rig))
    assert not fb.faulted
    assert all(s == "operation_enabled" for i, s in enumerate(fb.axis_states) if i != 4)  # untouched
    assert "error reset or no error" in rig.events[-1].text  # the drive's EMCY 0x0000 after the reset
    fb = rig.enable()
    assert fb.enabled and not fb.faulted


def test_frozen_feedback_is_a_following_error(painting):
    rig = painting
    start = rig.fb.positions.copy()
    rig.sim.freeze(6)
    ramp = np.zeros(10)
    ramp[5] = 0.1  # rad
    fb = (
        rig.until(
            lambda fb: _of(rig, "following_error", 6),
            100,
            positions=lambda t, fb: start + ramp * min(1.0, (rig.k - k0) / 50),
            gun_on=True,
            flux=0.17,
        )
        if (k0 := rig.k) is not None
        else None
    )
    (e,) = _of(rig, "following_error", 6)
    assert "j6: following error" in e.text and "exceeds the window 0.02 rad" in e.text
    assert fb.faulted
    assert rig.sim.drive(6).state == "operation_enabled"  # the drive itself does not know


def test_a_rebooted_node_is_reported(painting):
    rig = painting
    rig.sim.reboot(7)
    fb = rig.until(lambda fb: _of(rig, "bootup", 7), 5, gun_on=True, flux=0.17)
    assert "node 7 (j7) booted unexpectedly" in _of(rig, "bootup", 7)[0].text
    assert fb.faulted
    assert rig.sim.drive(7).nmt == NMT_PRE_OPERATIONAL and rig.sim.drive(7).state == "switch_on_disabled"
    hb = rig.cell.heartbeat.consumer_timeout_s
    rig.until(lambda fb: _of(rig, "feedback_missing", 7), int(2 * hb / rig.cell.period_s), **_streamer(rig))
    assert not rig.sim.gun.output_on


def test_a_following_error_in_the_drive(painting):
    rig = painting
    jump = rig.fb.positions.copy()
    jump[0] += 0.01  # 10 mm in one cycle, window 5 mm
    fb = rig.until(lambda fb: fb.axis_states[0] == "fault", 30, positions=jump, gun_on=True, flux=0.17)
    assert "following error (class Monitoring)" in _of(rig, "emcy", 1)[0].text
    assert _of(rig, "following_error", 1)
    assert fb.faulted


def test_bad_frames_are_counted_and_ignored(painting):
    rig = painting
    sim = rig.sim
    sim.short_pdo(8)  # TPDO of node 8 with 2 bytes
    sim.send_raw(0x6A5, b"\x01\x02\x03")  # unknown COB-ID
    sim.send_raw(0x70B, b"")  # heartbeat without data
    sim.send_raw(0x08C, b"\x01\x02\x03")  # EMCY of a node that does not exist
    sim.send_raw(0x084, b"\x10")  # EMCY too short
    sim.send_raw(0x584, b"\x60\x00\x00\x00\x00\x00\x00\x00")  # SDO answer nobody asked for
    sim.send_raw(0x7FF, bytes(8))  # unknown COB-ID
    sim.bus.send(can.Message(arbitration_id=0x181, is_extended_id=True, data=b"\xff" * 8))
    sim.bus.send(can.Message(arbitration_id=0x182, is_remote_frame=True, is_extended_id=False))
    fb = rig.cycle(gun_on=True, flux=0.17)
    c = fb.counters
    assert c["short_frames"] == 3 and c["unknown_cob_id"] == 5 and c["bad_frames"] == 9
    kinds = [e.kind for e in fb.events]
    assert kinds.count("bad_frame") == 9
    assert any("ignored 0x188 [2] 0102: TPDO with 2 data bytes (6 expected)" in e.text for e in fb.events)
    # nothing of that reached an axis
    fb = rig.run(3, gun_on=True, flux=0.17)
    assert fb.enabled and not fb.faulted
    # the same garbage again is counted, not reported again
    sim.send_raw(0x6A5, b"\x01")
    sim.send_raw(0x6A5, b"\x01")
    fb = rig.cycle(gun_on=True, flux=0.17)
    assert fb.counters["unknown_cob_id"] == 7 and fb.events == []


def test_a_hung_loop_stops_every_axis_and_closes_the_gun(painting):
    """No SYNC, no master heartbeat: the drives quick-stop and the gun node closes the gun by itself."""
    rig = painting
    g = rig.sim.gun
    t = rig.t
    hb = rig.cell.heartbeat
    for k in range(int((hb.consumer_timeout_s + 2 * hb.master_period_s) / rig.cell.period_s)):
        rig.sim.step(t + k * rig.cell.period_s)
    assert all(d.master_lost for d in rig.sim.drives)
    assert all(d.state == "switch_on_disabled" for d in rig.sim.drives)
    assert all(abs(d.vel) < 100 for d in rig.sim.drives)
    assert not g.output_on
    off = g.records[-1]
    assert off.reason == "master heartbeat lost" and not off.on
    assert off.valve_s == pytest.approx(off.time_s + rig.cell.gun.valve_off_delay_s)
    assert all(code == 0x8130 for _, code, _ in g.emcy_sent)


def test_a_silent_gun_node_is_reported_and_closes_the_gun_itself(painting):
    rig = painting
    rig.sim.silence(11)
    hb = rig.cell.heartbeat.consumer_timeout_s
    fb = rig.until(lambda fb: _of(rig, "heartbeat_lost", 11), int(2 * hb / rig.cell.period_s), gun_on=True,
                   flux=0.17)
    assert fb.faulted and _of(rig, "heartbeat_lost", 11)[0].joint == "gun"
    rig.run(int(0.2 / rig.cell.period_s), gun_on=True, flux=0.17)
    assert not rig.sim.gun.output_on and rig.sim.gun.records[-1].reason == "master heartbeat lost"


def test_error_frames_and_failing_sends_are_bus_errors(painting, monkeypatch):
    rig = painting
    if rig.cell.bus.interface == "virtual":  # SocketCAN error frames come from the controller, not a socket
        rig.sim.bus.send(can.Message(arbitration_id=0x20000004, is_error_frame=True, data=b"\x00\x04" + bytes(6)))
        fb = rig.cycle(gun_on=True, flux=0.17)
        (e,) = [e for e in fb.events if e.kind == "bus_error"]
        assert e.text.startswith("controller problem (RX error warning") and fb.counters["bus_errors"] == 1
        assert not fb.faulted  # a warning
        rig.sim.bus.send(can.Message(arbitration_id=0x20000040, is_error_frame=True, data=bytes(8)))
        fb = rig.cycle(gun_on=True, flux=0.17)
        assert fb.events[0].text.startswith("bus off") and fb.faulted
        rig.drv.fault_reset()

    def refuse(msg, timeout=None):
        raise can.CanOperationError("Failed to transmit: No buffer space available")

    monkeypatch.setattr(rig.bus, "send", refuse)
    fb = rig.cycle(gun_on=True, flux=0.17)  # never raises in the cycle
    fb = rig.cycle(gun_on=True, flux=0.17)
    assert [e.kind for e in fb.events] == ["bus_error"] and "No buffer space" in fb.events[0].text
    assert not fb.faulted  # a short hiccup is not a fault...
    fb = rig.run(int(1.5 * rig.cell.heartbeat.consumer_timeout_s / rig.cell.period_s), gun_on=True, flux=0.17)
    assert fb.faulted  # ... but frames that cannot go out for longer than the nodes tolerate are
    assert "frames cannot be sent for" in " ".join(e.text for e in rig.events)
    assert fb.counters["send_errors"] > 50


_frames = st.lists(st.tuples(
    st.integers(0, 0x7FF), st.binary(max_size=8), st.booleans(), st.booleans()), min_size=1, max_size=12)


def test_any_frame_is_taken_without_raising(cell, rig_cls, vcell):
    """Fuzz the receive path: whatever arrives, read() returns, counts and never raises."""
    rig = rig_cls(vcell(cell))
    try:
        rig.boot()
        rig.enable()

        @settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
        @given(frames=_frames)
        def fuzz(frames):
            for can_id, data, extended, remote in frames:
                if can_id in (0x000, 0x080) or 0x600 <= can_id < 0x680:
                    continue  # NMT, SYNC and SDO requests would command the simulated nodes themselves
                rig.sim.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=extended,
                                             is_remote_frame=remote and not data))
            before = rig.drv.counters["frames_rx"]
            fb = rig.drv.read(rig.t)
            assert fb.counters["frames_rx"] >= before
            assert np.all(np.isfinite(fb.positions))

        fuzz()
    finally:
        rig.close()


def test_a_flood_of_frames_does_not_hold_the_cycle(painting):
    rig = painting
    if rig.cell.bus.interface != "virtual":
        pytest.skip("a kernel socket buffer drops part of a 1500-frame burst; the count would not be exact")
    for _ in range(1500):
        rig.sim.send_raw(0x6A5, b"\x00")
    fb = rig.cycle(gun_on=True, flux=0.17)
    assert any("more than 1000 frames since the last cycle" in e.text for e in fb.events)
    fb = rig.cycle(gun_on=True, flux=0.17)  # the rest is taken in the next cycle
    assert fb.counters["unknown_cob_id"] == 1500 and fb.enabled


def test_fault_reset_does_not_hide_a_cause_that_persists(painting):
    rig = painting
    rig.sim.silence(3)
    timeout_cycles = int(2 * rig.cell.heartbeat.consumer_timeout_s / rig.cell.period_s)
    rig.until(lambda fb: fb.faulted, timeout_cycles, **_streamer(rig))
    rig.events.clear()
    rig.drv.fault_reset()
    fb = rig.until(lambda fb: _of(rig, "heartbeat_lost", 3), 5, **_streamer(rig))
    assert fb.faulted  # still silent: reported again at once
    rig.sim.silence(3, False)
    rig.until(lambda fb: any(e.kind == "heartbeat" and e.node == 3 for e in rig.events), timeout_cycles,
              **_streamer(rig))
    rig.drv.fault_reset()
    fb = rig.run(5, **_streamer(rig))
    assert not fb.faulted
    rig.sim.reboot(7)
    rig.until(lambda fb: _of(rig, "bootup", 7), 5, **_streamer(rig))
    rig.drv.fault_reset()
    assert rig.cycle(**_streamer(rig)).faulted  # a rebooted node needs a new boot
