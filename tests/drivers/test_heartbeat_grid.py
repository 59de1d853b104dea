"""The master heartbeat on a fixed grid (k·period from the first SYNC), and no target but the actual position
before an axis is enabled, from the first cycle on. Both read from the frames on the bus (a listener of our
own, decoded with struct)."""

from __future__ import annotations

import struct

import can
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

HB_ID = 0x77F


def _tap(rig) -> can.BusABC:
    return can.Bus(interface="virtual", channel=rig.cell.bus.channel)


def _frames(tap) -> list[can.Message]:
    out = []
    while (m := tap.recv(0.0)) is not None:
        out.append(m)
    return out


def test_the_first_cycle_sends_every_axis_the_position_it_stands_at(make_rig, cell):
    """Drives standing away from 0 (30 % into their range): the very first RPDOs, before the first SYNC
    and before any TPDO came back, carry each axis' actual position in counts, with controlword 0."""
    lo = np.array([j.position_min for j in cell.joints])
    hi = np.array([j.position_max for j in cell.joints])
    rig = make_rig(initial_positions=lo + 0.3 * (hi - lo))
    rig.boot()
    tap = _tap(rig)
    try:
        standing = [round(d.pos) for d in rig.sim.drives]
        assert min(abs(p) for p in standing) > 1000  # not at 0: a stale 0 target would show
        rig.cycle(positions=np.zeros(len(cell.joints)))  # even a setpoint of 0 is not sent to a disabled axis
        frames = _frames(tap)
    finally:
        tap.shutdown()
    first_sync = next(i for i, m in enumerate(frames) if m.arbitration_id == 0x080)
    rpdo = {m.arbitration_id - 0x200: struct.unpack_from("<iH", bytes(m.data)) for m in frames[:first_sync]
            if 0x201 <= m.arbitration_id <= 0x20A}
    assert sorted(rpdo) == [j.node_id for j in cell.joints]
    for j, p in zip(cell.joints, standing, strict=True):
        assert rpdo[j.node_id] == (p, 0), j.name


def _hb_sync_numbers(frames) -> list[int]:
    """For each master heartbeat, how many SYNCs were sent before it (the heartbeat follows its SYNC)."""
    syncs, out = 0, []
    for m in frames:
        if m.arbitration_id == 0x080:
            syncs += 1
        elif m.arbitration_id == HB_ID:
            out.append(syncs)
    return out


def test_the_heartbeat_keeps_its_grid_in_lock_step(rig):
    """Virtual time at exactly k·period: one heartbeat every master_period / period SYNCs, never one late
    (with now + period the float sums fell on the wrong side now and then: 26 cycles instead of 25)."""
    tap = _tap(rig)
    try:
        rig.run(1000)
        hb = _hb_sync_numbers(_frames(tap))
    finally:
        tap.shutdown()
    per = round(rig.cell.heartbeat.master_period_s / rig.cell.period_s)
    assert hb[0] == 1 and np.diff(hb).tolist() == [per] * (len(hb) - 1)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_the_heartbeat_does_not_drift_with_late_wake_ups(cell, seed):
    """Real time wakes late by a random amount each cycle (here up to 40 % of a period); the heartbeat still
    falls on the grid t0 + k·period: after N periods exactly N + 1 heartbeats, each sent by the first cycle
    that woke at or after its grid point (less half a cycle). With now + period it lost a cycle's phase each
    time (2 672 of 8 625 intervals were 104 ms)."""
    from ductpaint.drivers import Drivers, open_bus
    from tests.drivers.conftest import virtual_cell

    c = virtual_cell(cell)
    bus = open_bus(c.bus)
    tap = can.Bus(interface="virtual", channel=c.bus.channel)
    try:
        drv = Drivers(c, bus)
        drv._booted = True  # the heartbeat logic alone: no nodes on this bus
        rng = np.random.default_rng(seed)
        dt, period = c.period_s, c.heartbeat.master_period_s
        cycles = 2000
        nows = 100.0 + np.arange(cycles) * dt + rng.uniform(0.0, 0.4 * dt, cycles)
        sent_at = []
        for now in nows:
            drv.sync(float(now))
            if any(m.arbitration_id == HB_ID for m in _frames(tap)):
                sent_at.append(now)
    finally:
        tap.shutdown()
        bus.shutdown()
    t0 = nows[0]
    n_periods = int((nows[-1] - t0 + dt / 2) // period)
    assert len(sent_at) == n_periods + 1
    grid = t0 + np.arange(len(sent_at)) * period
    late = np.array(sent_at) - grid
    assert (late >= -dt / 2).all() and (late < dt * 1.5).all(), late
