"""The hardware boundary: CANopen master for CiA 402 drives and the gun node, and simulated devices.

``open_bus(cell.bus)`` → ``Drivers(cell, bus).boot()`` → every cycle ``read`` → (streamer update) → ``write``
→ ``sync``. ``ductpaint.drivers.sim.SimCell`` puts simulated drives and a gun node on a virtual bus. See
docs/drivers.md.
"""

from ductpaint.drivers.bus import open_bus
from ductpaint.drivers.busload import BusLoad, bus_load, frame_bits
from ductpaint.drivers.errors import DriveFault
from ductpaint.drivers.master import BootReport, DriveEvent, Drivers, Feedback

__all__ = [
    "BootReport",
    "BusLoad",
    "DriveEvent",
    "DriveFault",
    "Drivers",
    "Feedback",
    "bus_load",
    "frame_bits",
    "open_bus",
]
