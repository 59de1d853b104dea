"""The hardware boundary: CANopen master for CiA 402 drives and the gun node, and simulated devices.

``open_bus(cell.bus)`` → ``Drivers(cell, bus).boot()`` → every cycle ``read`` → (streamer update) → ``write``
→ ``sync``. ``ductpaint.drivers.sim.SimCell`` puts simulated drives and a gun node on a virtual bus. See
docs/drivers.md.
"""

import importlib
from typing import TYPE_CHECKING

# Lazy re-exports (PEP 562): importing one small module (drivers.errors for the CLI) must not load canopen.
_WHERE = {
    "open_bus": "bus",
    "BusLoad": "busload",
    "bus_load": "busload",
    "frame_bits": "busload",
    "DriveFault": "errors",
    "BootReport": "layout",
    "DriveEvent": "layout",
    "Drivers": "master",
    "Feedback": "layout",
}
__all__ = ["BootReport", "BusLoad", "DriveEvent", "DriveFault", "Drivers", "Feedback", "bus_load", "frame_bits",
           "open_bus"]

if TYPE_CHECKING:
    from ductpaint.drivers.bus import open_bus
    from ductpaint.drivers.busload import BusLoad, bus_load, frame_bits
    from ductpaint.drivers.errors import DriveFault
    from ductpaint.drivers.layout import BootReport, DriveEvent, Feedback
    from ductpaint.drivers.master import Drivers


def __getattr__(name: str) -> object:
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
