"""The fast virtual bus behaves as python-can's virtual interface: every other bus instance on the channel gets
its own copy of each frame, plain ``can.Bus(interface="virtual")`` instances on the same channel included."""

from __future__ import annotations

import uuid

import can

from ductpaint.drivers.bus import FastVirtualBus, virtual_bus


def _channel() -> str:
    return f"vbus-{uuid.uuid4().hex[:8]}"


def test_frames_reach_plain_and_fast_buses_as_independent_copies():
    ch = _channel()
    fast, other, plain = virtual_bus(ch), virtual_bus(ch), can.Bus(interface="virtual", channel=ch)
    try:
        assert isinstance(fast, FastVirtualBus)
        msg = can.Message(arbitration_id=0x201, data=bytearray(b"\x01\x02\x03"), is_extended_id=False)
        fast.send(msg)
        msg.data[0] = 0xFF  # the sender reuses its frame: what was sent must not change
        for bus in (other, plain):
            got = bus.recv(0)
            assert got is not None and got is not msg
            assert bytes(got.data) == b"\x01\x02\x03" and got.arbitration_id == 0x201
            assert got.is_rx and got.channel == ch and not got.is_extended_id and got.dlc == 3
        assert fast.recv(0) is None  # not its own frames
        err = can.Message(arbitration_id=0x20000004, is_error_frame=True, data=bytes(8))
        rtr = can.Message(arbitration_id=0x701, is_remote_frame=True, is_extended_id=False, dlc=1)
        plain.send(err)
        plain.send(rtr)
        a, b = fast.recv(0), fast.recv(0)
        assert a.is_error_frame and a.arbitration_id == 0x20000004
        assert b.is_remote_frame and b.dlc == 1 and b.arbitration_id == 0x701
        assert fast.recv(0.01) is None  # a blocking receive with a timeout, through python-can's recv
    finally:
        for bus in (fast, other, plain):
            bus.shutdown()


def test_send_fresh_hands_the_frame_over_and_copies_when_more_listen():
    ch = _channel()
    a, b = virtual_bus(ch), virtual_bus(ch)
    try:
        msg = can.Message(arbitration_id=0x181, data=b"\x00" * 6, is_extended_id=False)
        a.send_fresh(msg)
        got = b.recv(0)
        assert got is msg and got.is_rx and got.channel == ch
        tap = can.Bus(interface="virtual", channel=ch)
        try:
            fresh = can.Message(arbitration_id=0x182, data=b"\x01" * 6, is_extended_id=False)
            a.send_fresh(fresh)
            x, y = b.recv(0), tap.recv(0)
            assert x is not y and bytes(x.data) == bytes(y.data) == b"\x01" * 6
        finally:
            tap.shutdown()
    finally:
        a.shutdown()
        b.shutdown()
