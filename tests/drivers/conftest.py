"""Hardware in the loop on a virtual bus: the real master against simulated devices, frame by frame.

Every rig gets its own channel name, so tests never hear each other. The ``bus_kind`` parameter runs the same
test on python-can's ``virtual`` interface and, where ``/sys/class/net/vcan0`` exists, on SocketCAN vcan0.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
import uuid
from pathlib import Path

import numpy as np
import pytest

from ductpaint.drivers import Drivers, open_bus
from ductpaint.drivers.sim import SimCell

DATA = Path(__file__).resolve().parents[1] / "data" / "eds"
CIA402_SLAVE = DATA / "cia402_slave.eds"
PRBT = DATA / "prbt_0_1.dcf"
HAS_VCAN = os.path.exists("/sys/class/net/vcan0")

_counter = itertools.count()


def virtual_cell(cell, interface: str = "virtual", **changes):
    """The reference cell on a bus of its own (unique channel) with ``changes`` applied to the bus config."""
    channel = "vcan0" if interface == "socketcan" else f"drv-{uuid.uuid4().hex[:8]}-{next(_counter)}"
    bus = dataclasses.replace(cell.bus, interface=interface, channel=channel, **changes)
    return dataclasses.replace(cell, bus=bus)


class Rig:
    """A master and a simulated cell on one bus, driven in lock-step: cycle k at t = k * period."""

    def __init__(self, cell, can_log=None, **sim_kwargs) -> None:
        self.cell = cell
        self.sim = SimCell(cell, channel=cell.bus.channel, interface=cell.bus.interface, **sim_kwargs)
        self.bus = open_bus(cell.bus)
        self.drv = Drivers(cell, self.bus, can_log=can_log)
        self.k = 0
        self.events = []
        self.fb = None
        self.sent = []  # (cycle, positions) written
        self.states = []  # axis states the master reported in each cycle

    @property
    def t(self) -> float:
        return self.k * self.cell.period_s

    def boot(self, timeout_s: float = 5.0):
        self.sim.start()
        try:
            return self.drv.boot(timeout_s=timeout_s)
        finally:
            self.sim.stop()

    def cycle(self, positions=None, gun_on: bool = False, flux: float = 0.0, sync: bool = True):
        t = self.t
        fb = self.drv.read(t)
        self.events += fb.events
        self.fb = fb
        q = fb.positions if positions is None else positions(t, fb) if callable(positions) else positions
        self.drv.write(q, gun_on, flux)
        self.sent.append((self.k, np.array(q, dtype=float)))
        self.states.append(fb.axis_states)
        if sync:
            self.drv.sync(t)
        self.sim.step(t)
        self.k += 1
        return fb

    def run(self, n: int, **kw):
        for _ in range(n):
            fb = self.cycle(**kw)
        return fb

    def until(self, pred, max_cycles: int = 200, **kw):
        for _ in range(max_cycles):
            fb = self.cycle(**kw)
            if pred(fb):
                return fb
        raise AssertionError(
            f"condition not reached in {max_cycles} cycles; states {self.fb.axis_states}, "
            f"events {self.events}"
        )

    def enable(self):
        self.drv.enable()
        return self.until(lambda fb: fb.enabled, 20)

    def kinds(self, node=None) -> list[str]:
        return [e.kind for e in self.events if node is None or e.node == node]

    def close(self) -> None:
        self.drv.close()
        self.sim.close()
        self.bus.shutdown()


BUS_KINDS = [
    pytest.param("virtual", id="virtual"),
    pytest.param(
        "socketcan",
        id="vcan0",
        marks=[
            pytest.mark.vcan,
            pytest.mark.skipif(not HAS_VCAN, reason="no /sys/class/net/vcan0 on this machine"),
        ],
    ),
]


@pytest.fixture
def vcell():
    """``virtual_cell(cell, interface="virtual", **bus_changes)``: a cell on a bus of its own."""
    return virtual_cell


@pytest.fixture
def rig_cls():
    return Rig


@pytest.fixture(params=BUS_KINDS)
def bus_kind(request) -> str:
    return request.param


@pytest.fixture
def make_rig(cell, bus_kind):
    rigs = []

    def make(cell_=None, can_log=None, **kw):
        rig = Rig(cell_ or virtual_cell(cell, bus_kind), can_log=can_log, **kw)
        rigs.append(rig)
        return rig

    yield make
    for r in rigs:
        r.close()


@pytest.fixture
def rig(make_rig):
    r = make_rig()
    r.boot()
    return r
