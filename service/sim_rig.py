"""The simulated cell on a virtual bus, booted and ready for a streamer (demo, tests, bench).

Boot needs the simulated devices running in real time (the master blocks on SDO); after it they switch to
lock-step for virtual-time runs, or keep running in their thread for real-time runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ductpaint.cell import CellConfig
from ductpaint.drivers import Drivers, open_bus
from ductpaint.drivers.sim import SimCell
from ductpaint.service.runner import virtual_cell


@dataclass
class SimRig:
    cell: CellConfig  # with the virtual bus
    sim: Any
    bus: Any
    drivers: Any
    boot: Any

    def close(self) -> None:
        try:
            self.drivers.close()
        finally:
            self.sim.close()
            self.bus.shutdown()


def boot_sim(cell: CellConfig, can_log: str | Path | None = None, realtime: bool = False,
             initial_positions: Any = None, timeout_s: float = 10.0,
             true_zero: dict[int, int] | None = None) -> SimRig:
    """``true_zero``: per drive node id, where its home reference lies in the counts it reports at power-on
    (``ductpaint.drivers.sim.SimCell``): until homed, its position is off by the difference."""
    vcell = virtual_cell(cell)
    sim = SimCell(vcell, vcell.bus.channel, initial_positions=initial_positions, true_zero=true_zero)
    sim.start()
    bus = open_bus(vcell.bus)
    try:
        drv = Drivers(vcell, bus, can_log=can_log)
        report = drv.boot(timeout_s=timeout_s)
    except BaseException:
        sim.close()
        bus.shutdown()
        raise
    if not realtime:
        sim.stop()  # lock-step from here on
    return SimRig(vcell, sim, bus, drv, report)
