"""The spray-gun I/O node, CiA 401 style: digital output 0x6200:01 bit 0 = gun on, analog output 0x6411:01 =
flux setpoint (INTEGER16, 32767 = the cell's flux_max_l_min).

Both travel in the gun node's RPDO1 (0x200 + node id, transmission type 1 = synchronous), so the gun switches
on the same SYNC as the motion setpoints of that cycle. The valve's own on/off delays (``GunConfig``) are for
the streamer to compensate by commanding early; the drivers switch exactly when told.
"""

from __future__ import annotations

import math
import struct

from ductpaint.cell import GunConfig
from ductpaint.drivers.errors import DriveFault

GUN_ON_BIT = 0x01
FLUX_FULL_SCALE = 32767
RPDO_MAPPING = (0x62000108, 0x64110110)  # 0x6200:01 UNSIGNED8, 0x6411:01 INTEGER16
RPDO_STRUCT = struct.Struct("<Bh")


def flux_to_raw(gun: GunConfig, flux_l_min: float) -> int:
    if not math.isfinite(flux_l_min) or not 0.0 <= flux_l_min <= gun.flux_max_l_min:
        raise DriveFault(
            f"gun node {gun.node_id}: flux {flux_l_min} L/min outside 0..{gun.flux_max_l_min:g} L/min"
        )
    return round(flux_l_min / gun.flux_max_l_min * FLUX_FULL_SCALE)


def flux_from_raw(gun: GunConfig, raw: int) -> float:
    return raw / FLUX_FULL_SCALE * gun.flux_max_l_min


def pack(gun: GunConfig, on: bool, flux_l_min: float) -> bytes:
    """The gun RPDO's 3 data bytes."""
    return RPDO_STRUCT.pack(GUN_ON_BIT if on else 0, flux_to_raw(gun, flux_l_min))


def unpack(gun: GunConfig, data: bytes) -> tuple[bool, float]:
    do, ao = RPDO_STRUCT.unpack_from(data)
    return bool(do & GUN_ON_BIT), flux_from_raw(gun, ao)
