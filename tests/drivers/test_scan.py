"""Bus scan against the simulated cell and its fault injection: identity, NMT state, device-file agreement."""

from __future__ import annotations

import dataclasses

import pytest

from ductpaint.cell import Identity
from ductpaint.drivers import open_bus
from ductpaint.drivers.scan import scan_bus
from ductpaint.drivers.sim import SimCell
from tests.drivers.conftest import PRBT


def _scan(scan_cell, sim_cell=None, prepare=None):
    sim = SimCell(sim_cell or scan_cell)
    if prepare:
        prepare(sim)
    sim.start()
    bus = open_bus(scan_cell.bus)
    try:
        return scan_bus(scan_cell, bus, listen_s=0.05)
    finally:
        bus.shutdown()
        sim.close()


def test_the_simulated_cell_scans_clean(cell, vcell):
    c = vcell(cell)
    report = _scan(c)
    assert report.ok and report.unknown == []
    j1 = report.nodes[0].as_dict()
    assert j1["name"] == "j1" and j1["nmt"] == "pre-operational"  # node guarding: no heartbeat producer yet
    assert j1["device_type"] == 0x00020192
    assert j1["identity"] == {"vendor_id": 0xDC7, "product_code": 0x402, "revision": 0x10000, "serial": 0}
    assert j1["names"]["device_name"] == "ductpaint servo"
    assert report.nodes[-1].name == "gun" and report.nodes[-1].identity["product_code"] == 0x401


def test_identity_expectations_from_cell_yaml(cell, vcell):
    c = vcell(cell)
    joints = list(c.joints)
    joints[0] = dataclasses.replace(joints[0], identity=Identity(vendor_id=0xDC7, product_code=0x402,
                                                                 revision_min=0x10000))
    joints[2] = dataclasses.replace(joints[2], identity=Identity(vendor_id=0x1234, revision_min=0x20000))
    report = _scan(dataclasses.replace(c, joints=tuple(joints)))
    assert not report.ok
    assert report.nodes[0].ok
    assert report.nodes[2].problems == ["vendor id 0x00000DC7, cell.yaml expects 0x00001234",
                                        "revision 0x00010000 below the minimum 0x00020000 in cell.yaml"]
    assert [n.ok for n in report.nodes].count(False) == 1


def test_a_device_that_is_not_what_its_device_file_says(cell, vcell):
    c = vcell(cell)
    joints = list(c.joints)
    joints[2] = dataclasses.replace(joints[2], eds=PRBT)  # the bus has a PRBT where cell.yaml has our drive
    report = _scan(c, dataclasses.replace(c, joints=tuple(joints)))
    node3 = report.nodes[2]
    assert "0x6502:00 (Supported drive modes) is 0x40 on the device, ductpaint_drive.eds says 0xE0" in node3.problems
    assert ("0x605A:00 (Quick stop option code) is in ductpaint_drive.eds but not on the device"
            in node3.problems)
    assert [n.node_id for n in report.nodes if not n.ok] == [3]


def test_silent_and_unknown_nodes(cell, vcell):
    c = vcell(cell)
    extra = dataclasses.replace(c.joints[0], name="extra", node_id=12)
    report = _scan(c, dataclasses.replace(c, joints=(*c.joints, extra)), prepare=lambda sim: sim.silence(4))
    node4 = report.nodes[3]
    assert node4.nmt is None
    assert node4.problems == ["no SDO answer and no heartbeat: check power, wiring, node id and the bit rate"]
    assert report.unknown == [12]
    assert [n.node_id for n in report.nodes if not n.ok] == [4]


def test_a_node_that_goes_silent_mid_scan_is_a_problem_not_a_traceback(cell, vcell, monkeypatch):
    from ductpaint.drivers import scan

    sims = []
    real_read = scan._Reader.read

    def read(self, index, sub=0, string=False):
        if self.node.id == 5 and index == 0x1018 and sub == 2:
            sims[0].silence(5)  # node 5 answered 0x1000 and 0x1018:01, and then nothing
        return real_read(self, index, sub, string)

    monkeypatch.setattr(scan._Reader, "read", read)
    report = _scan(vcell(cell), prepare=sims.append)
    (node5,) = [n for n in report.nodes if not n.ok]
    assert node5.node_id == 5 and node5.identity == {"vendor_id": 0xDC7}
    assert len(node5.problems) == 1 and node5.problems[0].startswith("stopped answering SDO during the scan")
    assert report.nodes[5].ok and report.nodes[-1].name == "gun"  # the scan went on to the next nodes


@pytest.mark.parametrize("stored", [100])
def test_heartbeats_give_the_nmt_state(cell, vcell, stored):
    c = vcell(cell)
    sim = SimCell(c, stored_heartbeat_ms=stored)
    sim.start()
    bus = open_bus(c.bus)
    try:
        report = scan_bus(c, bus, listen_s=0.3)
    finally:
        bus.shutdown()
        sim.close()
    assert report.ok and {n.nmt for n in report.nodes} == {"pre-operational"}
