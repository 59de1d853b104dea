"""Boot: reset communication, boot-ups, configuration by SDO with read-back, NMT start; clear failures."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from ductpaint.drivers import DriveFault
from ductpaint.drivers.sim.node import NMT_OPERATIONAL, NMT_PRE_OPERATIONAL

DATA = Path(__file__).resolve().parents[1] / "data" / "eds"
CIA402_SLAVE, PRBT = DATA / "cia402_slave.eds", DATA / "prbt_0_1.dcf"


def test_boot_configures_ten_drives_and_the_gun_node(rig):
    report = rig.boot()  # a second boot works the same as the first
    cell = rig.cell
    assert report.warnings == []
    assert report.modes == {j.name: "csp" for j in cell.joints}
    for j, d in zip(cell.joints, rig.sim.drives, strict=True):
        assert d.nmt == NMT_OPERATIONAL
        assert d.mode == 8
        assert (d.value(0x60C2, 1), d.value(0x60C2, 2)) == (4, -3)  # 4 * 10^-3 s
        assert d.value(0x1400, 1) == 0x200 + j.node_id
        assert d.value(0x1400, 2) == 1
        assert [d.value(0x1600, s) for s in range(d.value(0x1600, 0) + 1)] == [2, 0x607A0020, 0x60400010]
        assert d.value(0x1800, 1) == 0x180 + j.node_id
        assert [d.value(0x1A00, s) for s in range(d.value(0x1A00, 0) + 1)] == [2, 0x60640020, 0x60410010]
        assert d.value(0x1A01, 0) == 1 and d.value(0x1801, 1) & 0x80000000  # other PDOs stay disabled
        assert d.value(0x1017) == 100
        assert d.value(0x1016, 1) == 0x7F << 16 | 300
        assert d.value(0x6007) == 3  # quick stop on master heartbeat loss
        assert d.value(0x605A) == 2
        assert d.value(0x6065) == round(j.following_error_window * j.counts_per_unit)
        lo, hi = d.value(0x607D, 1), d.value(0x607D, 2)
        assert lo == round(j.position_min * j.counts_per_unit) and hi == round(
            j.position_max * j.counts_per_unit
        )
    g = rig.sim.gun
    assert g.nmt == NMT_OPERATIONAL
    assert g.value(0x1400, 1) == 0x20B and g.value(0x1400, 2) == 1
    assert [g.value(0x1600, s) for s in range(3)] == [2, 0x62000108, 0x64110110]
    assert g.value(0x1016, 1) == 0x7F << 16 | 300
    assert (g.value(0x6206, 1), g.value(0x6207, 1)) == (1, 0)


def test_the_lifecycle_configures_activates_and_deactivates(rig):
    """configure: every node configured and pre-operational, the cycle refused; activate: operational, the
    cycle runs and the axes enable; deactivate: the master puts every node back to pre-operational by NMT and
    the cycle is refused again."""
    nodes = list(rig.sim.nodes.values())
    rig.sim.start()
    try:
        report = rig.drv.configure(timeout_s=5.0)
    finally:
        rig.sim.stop()
    assert report.modes == {j.name: "csp" for j in rig.cell.joints}
    assert {n.nmt for n in nodes} == {NMT_PRE_OPERATIONAL}
    with pytest.raises(DriveFault, match=r"read\(\) before boot"):
        rig.drv.read(0.0)
    rig.sim.start()
    try:
        rig.drv.activate(timeout_s=5.0)
    finally:
        rig.sim.stop()
    assert {n.nmt for n in nodes} == {NMT_OPERATIONAL}
    assert rig.enable().enabled
    rig.drv.disable()
    rig.run(5)
    rig.drv.deactivate()
    rig.sim.step(rig.t)
    assert {n.nmt for n in nodes} == {NMT_PRE_OPERATIONAL}
    with pytest.raises(DriveFault, match=r"sync\(\) before boot"):
        rig.drv.sync(rig.t)


def test_the_drivers_have_every_method_of_the_hardware_protocol():
    from ductpaint.drivers import Drivers
    from ductpaint.streamer.interface import Hardware

    wanted = {name for name in vars(Hardware) if not name.startswith("_")}
    assert {"configure", "activate", "deactivate", "read", "write", "sync"} <= wanted
    assert [name for name in sorted(wanted) if not callable(getattr(Drivers, name, None))
            and not isinstance(getattr(Drivers, name, None), property)] == []


def test_missing_nodes_are_named_after_the_timeout(make_rig):
    rig = make_rig()
    rig.sim.silence(4)
    rig.sim.silence(11)
    with pytest.raises(DriveFault) as exc:
        rig.boot(timeout_s=1.0)
    msg = str(exc.value)
    assert msg == ("boot: no frame at all within 1 s from node 4 (j4), node 11 (gun): check power, wiring, "
                   "node ids and the bit rate")
    assert all(d.nmt != NMT_OPERATIONAL for d in rig.sim.drives)
    with pytest.raises(DriveFault, match="before boot"):
        rig.drv.read(0.0)


def test_sdo_abort_fails_the_boot_with_node_object_and_code(make_rig):
    rig = make_rig()
    rig.sim.refuse(5, 0x6065, 0, 0x06090031)
    with pytest.raises(DriveFault) as exc:
        rig.boot()
    msg = str(exc.value)
    assert msg.startswith("node 5 (j5): writing 0x6065:00 (Following error window)")
    assert "SDO abort 0x06090031" in msg and "Value of parameter written too high" in msg
    # nothing started: no node went operational, and the cyclic path refuses to run
    assert all(n.nmt == NMT_PRE_OPERATIONAL for n in rig.sim.nodes.values())
    with pytest.raises(DriveFault, match="before boot"):
        rig.drv.write([0.0] * 10, False, 0.0)


def test_a_mode_the_drive_does_not_support_is_refused_by_the_drive(make_rig):
    rig = make_rig()
    rig.sim.drive(2).refusals[(0x6060, 0)] = 0x06090030
    with pytest.raises(
        DriveFault,
        match=r"node 2 \(j2\): writing 0x6060:00 .* = 8 .*SDO abort 0x06090030 "
        r"\(.*Value range of parameter exceeded\)",
    ):
        rig.boot()


def test_a_node_that_never_starts_is_named(make_rig):
    rig = make_rig()
    rig.sim.drive(9).on_nmt = lambda command: None  # ignores NMT start (and resets)
    with pytest.raises(DriveFault, match=r"^boot: no frame at all within 1 s from node 9 \(j9\): check power"):
        rig.boot(timeout_s=1.0)


def test_a_node_that_talks_but_does_not_reset_is_told_apart_from_a_silent_one(make_rig):
    # node 9 sends heartbeats (its stored 0x1017) but ignores NMT reset; node 4 is cut off the bus
    rig = make_rig(stored_heartbeat_ms={9: 20})
    rig.sim.drive(9).on_nmt = lambda command: None
    rig.sim.silence(4)
    with pytest.raises(DriveFault) as exc:
        rig.boot(timeout_s=1.0)
    assert str(exc.value) == (
        "boot: no frame at all within 1 s from node 4 (j4): check power, wiring, node ids and the bit rate; "
        "frames but no boot-up within 1 s from node 9 (j9, last: heartbeat pre-operational): the node is on "
        "the bus but did not answer NMT reset communication; power-cycle it or check its NMT slave")


def test_nodes_whose_heartbeat_runs_from_boot_up_boot(make_rig):
    # every node's stored 0x1017 = 1 ms: the first heartbeat follows the boot-up within a millisecond, so the
    # latest state byte of a node is almost never "boot-up" when the master looks; the boot-ups are latched
    rig = make_rig(stored_heartbeat_ms=1)
    assert rig.sim.drive(1).value(0x1017) == 1
    report = rig.boot(timeout_s=2.0)
    assert set(report.modes.values()) == {"csp"}
    assert all(n.nmt == NMT_OPERATIONAL for n in rig.sim.nodes.values())
    assert rig.sim.drive(1).value(0x1017) == 100  # the master's producer time replaces the stored one


def _mixed(cell, bus_kind, virtual_cell):
    joints = list(cell.joints)
    joints[1] = dataclasses.replace(joints[1], eds=CIA402_SLAVE)
    joints[2] = dataclasses.replace(joints[2], eds=PRBT)
    joints[6] = dataclasses.replace(joints[6], eds=PRBT)
    return virtual_cell(dataclasses.replace(cell, joints=tuple(joints)), bus_kind)


def test_mixed_cell_boots_enables_and_streams(cell, bus_kind, make_rig, vcell):
    rig = make_rig(_mixed(cell, bus_kind, vcell))
    report = rig.boot()
    assert report.modes["j1"] == "csp" and report.modes["j2"] == "csp"
    assert report.modes["j3"] == "ip" and report.modes["j7"] == "ip"
    text = "\n".join(report.warnings)
    assert "node 2 (j2): cia402_slave.eds lacks 0x6007" in text
    assert (
        "node 3 (j3): prbt_0_1.dcf lacks 0x6007" in text and "node 3 (j3): prbt_0_1.dcf lacks 0x605A" in text
    )
    assert "node 3 (j3): no cyclic synchronous position mode (0x6502 = 0x00000040)" in text
    assert not any("node 1 " in w for w in report.warnings)
    prbt = rig.sim.drive(3)
    assert prbt.mode == 7
    assert [prbt.value(0x1600, s) for s in range(3)] == [2, 0x60C10120, 0x60400010]
    assert (prbt.value(0x60C2, 1), prbt.value(0x60C2, 2)) == (4, -3)
    assert prbt.value(0x1802, 1) & 0x80000000  # its TPDO3, enabled in the DCF, is switched off
    fb = rig.enable()
    start = fb.positions.copy()
    step = [0.0, 0.001, 0.002, 0.0, 0.0, 0.0, 0.003, 0.0, 0.0, 0.0]
    fb = rig.run(100, positions=lambda t, fb: start + [s * min(t, 0.2) / 0.2 for s in step])
    assert fb.enabled and not fb.faulted
    moved = fb.positions - start
    assert moved[1] == pytest.approx(0.001, abs=2e-5)
    assert moved[2] == pytest.approx(0.002, abs=2e-5)  # PRBT in interpolated position mode follows 0x60C1
    assert moved[6] == pytest.approx(0.003, abs=2e-5)
    assert prbt.ip_active
    assert "bad_frame" not in rig.kinds()


def test_a_cell_above_the_bus_load_budget_is_refused_before_any_frame(cell, bus_kind, make_rig, vcell):
    fast = vcell(dataclasses.replace(cell, period_s=0.002), bus_kind)
    rig = make_rig(fast)
    rx = rig.sim.frames_rx
    with pytest.raises(DriveFault, match=r"bus load 122.8% exceeds the budget 70%"):
        rig.drv.boot()
    rig.sim.step(0.01)
    assert rig.sim.frames_rx == rx and rig.drv.counters["frames_tx"] == 0
