"""The CAN bus from the cell configuration, through python-can: ``socketcan``/``can0`` on the cell,
``virtual`` in tests and simulated runs, ``vcan0`` where a laptop has one. Switching is configuration, not
code.
"""

from __future__ import annotations

import can

from cell import BusConfig
from drivers.errors import DriveFault


def open_bus(bus: BusConfig, **overrides) -> can.BusABC:
    """A python-can bus for ``bus`` (interface, channel, bit rate); ``overrides`` go to ``can.Bus``
    (``interface=``, ``channel=``, ``receive_own_messages=``...)."""
    kwargs = {"interface": bus.interface, "channel": bus.channel, "bitrate": bus.bitrate} | overrides
    try:
        return can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as exc:
        hint = ""
        if kwargs["interface"] == "socketcan":
            hint = (
                f": is the interface up? (ip link set {kwargs['channel']} up type can bitrate "
                f"{kwargs['bitrate']}, or the systemd-networkd unit)"
            )
        raise DriveFault(f"bus {kwargs['interface']}/{kwargs['channel']}: cannot open: {exc}{hint}") from None
