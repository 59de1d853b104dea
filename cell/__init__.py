"""The cell configuration shared by the planner, the drivers and the streamer (it imports none of them)."""

from ductpaint.cell.config import (
    BusConfig,
    CellConfig,
    GunConfig,
    HeartbeatConfig,
    Homing,
    Identity,
    JointConfig,
    ZenohConfig,
    load_cell,
    parse_cell,
)
from ductpaint.cell.errors import ConfigError

__all__ = [
    "BusConfig",
    "CellConfig",
    "ConfigError",
    "GunConfig",
    "HeartbeatConfig",
    "Homing",
    "Identity",
    "JointConfig",
    "ZenohConfig",
    "load_cell",
    "parse_cell",
]
