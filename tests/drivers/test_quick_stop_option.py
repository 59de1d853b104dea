"""The quick stop option code 0x605A per joint (cell config ``quick_stop_option``): written at boot with
read-back, and what the drive does at rest after a quick stop, seen in the TPDOs on the bus."""

from __future__ import annotations

import dataclasses
import struct

import can
import numpy as np
import pytest

from ductpaint.drivers import DriveFault
from ductpaint.drivers.sim.node import NMT_PRE_OPERATIONAL

# j1: quick-stop ramp, stay in quick stop active; j2: quick-stop ramp, then switch on disabled (the default);
# j3: slow-down ramp, stay in quick stop active
OPTIONS = {"j1": 6, "j3": 5}


def _cell_with_options(cell, vcell, bus_kind):
    joints = tuple(dataclasses.replace(j, quick_stop_option=OPTIONS.get(j.name, 2)) for j in cell.joints)
    return vcell(dataclasses.replace(cell, joints=joints), bus_kind)


def test_boot_writes_each_joints_quick_stop_option(cell, vcell, bus_kind, make_rig):
    rig = make_rig(_cell_with_options(cell, vcell, bus_kind))
    report = rig.boot()
    assert report.warnings == []
    assert [d.value(0x605A) for d in rig.sim.drives] == [6, 2, 5, 2, 2, 2, 2, 2, 2, 2]



def test_a_drive_that_refuses_the_option_fails_the_boot_naming_node_object_and_value(cell, vcell, bus_kind,
                                                                                      make_rig):
    rig = make_rig(_cell_with_options(cell, vcell, bus_kind))
    rig.sim.refuse(3, 0x605A, 0, 0x06090030)  # a drive without the slow-down ramp: value range exceeded
    with pytest.raises(DriveFault) as exc:
        rig.boot()
    msg = str(exc.value)
    assert msg.startswith("node 3 (j3): writing 0x605A:00 (Quick stop option code) = 5 (0x5) refused: "
                          "SDO abort 0x06090030"), msg
    assert all(n.nmt == NMT_PRE_OPERATIONAL for n in rig.sim.nodes.values())  # nothing started

def _statuswords(tap: can.BusABC, node_ids: tuple[int, ...]) -> dict[int, list[int]]:
    """Statusword (TPDO1 bytes 4..5) of every TPDO1 of ``node_ids`` waiting on the tap, per node."""
    out: dict[int, list[int]] = {nid: [] for nid in node_ids}
    while (msg := tap.recv(0.0)) is not None:
        nid = msg.arbitration_id - 0x180
        if nid in out and len(msg.data) >= 6:
            out[nid].append(struct.unpack_from("<H", msg.data, 4)[0])
    return out


def test_quick_stop_ends_as_each_joints_option_says(cell, vcell, bus_kind, make_rig):
    """Option 6 holds the axis in quick stop active at rest, option 2 ends in switch on disabled, option 5
    stops on the slower ramp (a longer way than the quick-stop ramp from the same speed)."""
    rig = make_rig(_cell_with_options(cell, vcell, bus_kind))
    rig.boot()
    tap = can.Bus(interface=rig.cell.bus.interface, channel=rig.cell.bus.channel, receive_own_messages=False)
    try:
        fb = rig.enable()
        start = fb.positions.copy()
        ramp = np.zeros(10)
        ramp[:3] = 0.2  # m, j1..j3 at the same speed
        k0 = rig.k

        def q(t, fb):
            return start + ramp * min(1.0, (rig.k - k0) / 400)  # 0.125 m/s

        rig.run(40, positions=q)
        assert all(abs(d.vel) > 100 for d in rig.sim.drives[:3])  # counts/s: they move
        at_stop = rig.fb.positions[:3].copy()
        _statuswords(tap, (1, 2, 3))  # only what follows the quick stop
        rig.drv.quick_stop(["j1", "j2", "j3"])
        fb = rig.run(80, positions=q)
        sw = _statuswords(tap, (1, 2, 3))
    finally:
        tap.shutdown()
    assert all(abs(d.vel) < 100 for d in rig.sim.drives[:3])  # all three at rest
    # 0x6F masks: quick stop active xxx0 x111 (0x07), switch on disabled x1xx 0000 (0x40)
    j1, j2, j3 = ([w & 0x6F for w in sw[n]] for n in (1, 2, 3))
    assert len(j1) >= 70 and j1[0] == 0x07 and set(j1) == {0x07}  # at rest and still held by the drive
    assert j3[0] == 0x07 and set(j3) == {0x07}
    assert j2[0] == 0x07 and j2[-1] & 0x4F == 0x40  # stopped, then switch on disabled
    assert fb.axis_states[:3] == ("quick_stop_active", "switch_on_disabled", "quick_stop_active")
    assert all(s == "operation_enabled" for s in fb.axis_states[3:])
    assert not fb.faulted and rig.events == []
    # the way from the last feedback before the request (a cycle's travel, the lag, the ramp): the slow-down
    # ramp of the simulated drive is twice as long as its quick-stop ramp (v / omega, 0.4 mm at 0.125 m/s)
    way = fb.positions[:3] - at_stop
    ramp_way = 0.125 / (rig.sim.drives[0].omega)
    assert abs(way[1] - way[0]) < 2e-5, way  # options 2 and 6 share the quick-stop ramp
    assert 0.6 * ramp_way < way[2] - way[0] < 1.4 * ramp_way, (way, ramp_way)

    # from quick stop active the master brings the axis back through switch on disabled, as from a stop
    rig.drv.enable()
    fb = rig.until(lambda fb: fb.enabled, 20, positions=fb.positions)
    assert not fb.faulted
