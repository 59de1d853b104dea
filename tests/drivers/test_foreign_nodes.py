"""The master against CANopen nodes nobody here wrote (canopen's LocalNode from third-party device files), and
our simulated drive driven by a master nobody here wrote (canopen's BaseNode402)."""

from __future__ import annotations

import contextlib
import dataclasses

import canopen
import pytest

from ductpaint.drivers import Drivers, open_bus
from ductpaint.drivers.busload import DRIVE_EDS, GUN_EDS
from ductpaint.drivers.scan import scan_bus
from ductpaint.drivers.sim import SimCell
from tests.drivers.conftest import CIA402_SLAVE, PRBT
from tests.drivers.foreign import BootingNode


@pytest.fixture
def foreign_cell(cell, vcell):
    """Two joints: node 1 = prbt_0_1.dcf (0x1017 = 100 ms stored), node 2 = cia402_slave.eds; the gun node."""
    joints = (dataclasses.replace(cell.joints[0], eds=PRBT), dataclasses.replace(cell.joints[1], eds=CIA402_SLAVE))
    return vcell(dataclasses.replace(cell, joints=joints))


@pytest.fixture
def foreign_nodes(foreign_cell):
    c = foreign_cell
    nodes = [BootingNode(c.bus.channel, j.node_id, j.eds) for j in c.joints]
    nodes.append(BootingNode(c.bus.channel, c.gun.node_id, GUN_EDS))
    yield nodes
    for n in nodes:
        n.close()


def test_the_master_boots_and_scans_local_nodes_whose_heartbeat_runs_from_boot_up(foreign_cell, foreign_nodes):
    bus = open_bus(foreign_cell.bus)
    drv = Drivers(foreign_cell, bus)
    try:
        report = drv.boot(timeout_s=5.0)
        scan = scan_bus(foreign_cell, bus, listen_s=0.3)  # heartbeats every 100 ms (the master set 0x1017)
    finally:
        drv.close()
        bus.shutdown()
    assert scan.ok and scan.unknown == []
    assert [n.nmt for n in scan.nodes] == ["operational"] * 3
    assert scan.nodes[1].device_file == "cia402_slave.eds"
    assert scan.nodes[2].names["device_name"] == "ductpaint spray gun"
    assert report.modes == {"j1": "ip", "j2": "csp"}
    assert all(n.bootups == 1 for n in foreign_nodes)
    prbt, slave, gun = (n.node for n in foreign_nodes)
    assert prbt.nmt.state == slave.nmt.state == gun.nmt.state == "OPERATIONAL"
    assert prbt.sdo[0x6060].raw == 7 and slave.sdo[0x6060].raw == 8
    assert prbt.sdo[0x1600][1].raw == 0x60C10120 and slave.sdo[0x1600][1].raw == 0x607A0020
    assert prbt.sdo[0x1017].raw == 100 and slave.sdo[0x1017].raw == 100


@contextlib.contextmanager
def _base_node_402(c, **sim_kwargs):
    """Node 1 of a simulated cell driven by canopen's BaseNode402 over its own PDOs (statusword + mode display
    in TPDO1 on canopen's SYNC producer, controlword + mode in an event-driven RPDO1)."""
    sim = SimCell(c, stored_heartbeat_ms=50, **sim_kwargs)
    network = canopen.Network(open_bus(c.bus)).connect()
    try:
        sim.start()
        node = canopen.BaseNode402(1, canopen.import_od(str(DRIVE_EDS), 1))
        for name in ("TIMEOUT_SWITCH_STATE_SINGLE", "TIMEOUT_SWITCH_STATE_FINAL", "TIMEOUT_SWITCH_OP_MODE",
                     "TIMEOUT_CHECK_TPDO"):
            setattr(node, name, 10.0)  # a loaded machine is slow; the test waits on states, not on time
        node.TIMEOUT_RESET_FAULT = 0.05  # canopen waits this long before it sends the edge (its FIXME)
        network.add_node(node)
        node.nmt.wait_for_heartbeat(10.0)
        node.nmt.state = "PRE-OPERATIONAL"
        node.tpdo.read()
        node.rpdo.read()
        for pdo in list(node.tpdo.values())[1:] + list(node.rpdo.values())[1:]:
            pdo.enabled = False
        tpdo, rpdo = node.tpdo[1], node.rpdo[1]
        tpdo.clear()
        tpdo.add_variable(0x6041)
        tpdo.add_variable(0x6061)
        tpdo.trans_type, tpdo.enabled = 1, True
        rpdo.clear()
        rpdo.add_variable(0x6040)
        rpdo.add_variable(0x6060)
        rpdo.trans_type, rpdo.enabled = 255, True
        node.tpdo.save()
        node.rpdo.save()
        node.setup_402_state_machine(read_pdos=False)
        node.nmt.state = "OPERATIONAL"
        network.sync.start(0.01)
        node.check_statusword(10.0)
        yield node, sim
    finally:
        network.sync.stop()
        network.disconnect()
        sim.close()


def test_base_node_402_drives_the_simulated_drive_through_its_state_machine(cell, vcell):
    with _base_node_402(vcell(cell)) as (node, sim):
        assert node.is_op_mode_supported("CYCLIC SYNCHRONOUS POSITION")
        assert node.is_op_mode_supported("INTERPOLATED POSITION")
        assert node.is_op_mode_supported("HOMING")
        assert not node.is_op_mode_supported("PROFILED POSITION")  # it advertises only what it does
        node.op_mode = "CYCLIC SYNCHRONOUS POSITION"
        assert node.op_mode == "CYCLIC SYNCHRONOUS POSITION"
        for state in ("READY TO SWITCH ON", "SWITCHED ON", "OPERATION ENABLED"):
            node.state = state
            assert node.state == state
        assert sim.drive(1).state == "operation_enabled"
        node.sdo[0x605A].raw = 6  # quick stop option: stop on the quick-stop ramp, stay in quick stop active
        node.state = "QUICK STOP ACTIVE"
        node.state = "SWITCH ON DISABLED"
        node.state = "OPERATION ENABLED"
        sim.fault(1)
        while not node.is_faulted():
            node.check_statusword(10.0)
        assert sim.drive(1).error_code == 0x2310
        node.reset_from_fault()  # canopen's fault reset ends in operation enabled
        assert node.state == "OPERATION ENABLED" and sim.drive(1).error_code == 0
        node.state = "SWITCH ON DISABLED"
        with pytest.raises(canopen.SdoAbortedError) as exc:
            node.sdo[0x6060].raw = 1  # profile position: refused, not accepted and then never enabled
        assert exc.value.code == 0x06090030
        node.sdo[0x6060].raw = 0  # "no mode", the value after a reset, is accepted


@pytest.mark.parametrize(("method", "offset", "expected"), [
    (17, 0, 0),  # negative limit switch at the true zero: the switch then reads the home offset
    (18, 500, 500),
    (33, 0, 0),  # the index pulse at or below: at the true zero (25 000 counts = 2.5 pitches below the start)
    (34, 0, 0),  # the index pulse above: 5000 counts above the start (one pitch is 10 000 counts)
    (35, 1000, 1000),  # the current position becomes the offset, no motion
])
def test_base_node_402_homes_the_simulated_drive(cell, vcell, method, offset, expected):
    c = vcell(cell)
    start = round(0.5 * (c.joints[0].position_min + c.joints[0].position_max) * c.joints[0].counts_per_unit)
    with _base_node_402(c, true_zero={1: start - 25_000}) as (node, sim):
        drive = sim.drive(1)
        before = drive.reported_position
        assert before - drive.true_zero == 25_000  # not homed: the reported position is off by 25 mm
        node.sdo[0x6098].raw = method
        node.sdo[0x6099][1].raw = 200_000  # counts/s
        node.sdo[0x6099][2].raw = 50_000
        node.sdo[0x607C].raw = offset
        node.TIMEOUT_HOMING_DEFAULT = 60
        assert node.homing(restore_op_mode=False)
        at = node.sdo[0x6064].raw
        if method == 34:
            assert at == expected and drive.true_zero == -30_000  # the pulse above reads 0, the true zero 3 below
        else:
            assert at == pytest.approx(expected, abs=2)
        assert node.statusword & 0x3400 == 0x1400  # homing attained, target reached
        if method == 35:
            assert drive.true_zero == start - 25_000 - before + offset  # the reference moved with the counts


def test_an_unsupported_homing_method_is_a_homing_error(cell, vcell):
    with _base_node_402(vcell(cell)) as (node, sim):
        node.sdo[0x6098].raw = 1  # negative limit switch and index pulse: not simulated
        assert not node.homing(timeout=30)
        assert node.statusword & 0x2000 and not sim.drive(1).homed
