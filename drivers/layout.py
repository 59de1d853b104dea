"""The CANopen layout the master speaks (DESIGN.md section 2): NMT codes, COB-IDs, PDO codecs, the data the
master hands out (feedback, events, the boot report) and what it keeps per axis."""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import canopen
import numpy as np

from ductpaint.cell import JointConfig
from ductpaint.drivers import cia402
from ductpaint.drivers.scaling import Scaling

NMT_START, NMT_ENTER_PREOPERATIONAL, NMT_RESET_COMM = 0x01, 0x80, 0x82
NMT_OPERATIONAL, NMT_BOOTUP = 0x05, 0x00
NMT_STATE_NAMES = {0x00: "boot-up", 0x04: "stopped", 0x05: "operational", 0x7F: "pre-operational"}
SYNC_ID = 0x080
ABORT_QUICK_STOP = 3  # 0x6007: on master heartbeat loss, quick stop
SYNCHRONOUS = 1  # PDO transmission type: every SYNC
EVENT_DRIVEN = 0xFF
PDO_DISABLED = 0x80000000
DUMMY_U32 = 0x00070020
SDO_TIMEOUT_S = 1.0  # per attempt (canopen retries once); drives answer in ms, a loaded PC may take longer
MAX_FRAMES_PER_READ = 1000  # a 1 Mbit/s bus carries under 100 frames per 4 ms: the bound only stops a flood
MODES = {cia402.MODE_CSP: "csp", cia402.MODE_IP: "ip"}

_AXIS = struct.Struct("<iH")  # target / actual position INTEGER32 + controlword / statusword UNSIGNED16
_SHARED = struct.Struct("<ii")  # two targets in one RPDO (dummy mapping)
_CW = struct.Struct("<H")
_SW_ALERT = cia402.SW_FAULT | cia402.SW_FOLLOWING_ERROR


@dataclass(frozen=True)
class DriveEvent:
    """Something a node did or failed to do. ``kind``: bootup, heartbeat_lost, nmt_state, emcy, emcy_reset, fault,
    following_error, feedback_missing, bus_error, bad_frame."""

    node: int
    joint: str | None  # joint name, "gun", or None for the bus
    kind: str
    text: str
    time_s: float


@dataclass
class Feedback:
    """What ``read`` returns each cycle (SI units)."""

    positions: np.ndarray  # (n,) m or rad, from the TPDOs of the last SYNC
    axis_states: tuple[str, ...]  # CiA 402 state names (ductpaint.drivers.cia402)
    enabled: bool  # every axis in operation enabled
    faulted: bool  # a drive fault or a fault the master detected, latched until fault_reset()
    following_error: np.ndarray  # (n,) target followed until the last SYNC minus actual, SI (0: not enabled)
    events: list[DriveEvent]
    counters: dict[str, int]
    # per axis: "" (not homing), "homing", "homed" or "error" (ductpaint.drivers.cia402.Axis.homing_status)
    homing: tuple[str, ...] = ()


@dataclass
class BootReport:
    warnings: list[str]
    modes: dict[str, str]  # joint -> "csp" | "ip"
    duration_s: float
    sdo_transfers: int = 0


@dataclass
class _Axis:
    joint: JointConfig
    scaling: Scaling
    od: canopen.ObjectDictionary | None = None
    sm: cia402.Axis = field(default_factory=cia402.Axis)
    actual: int = 0  # counts, last TPDO
    statusword: int | None = None
    target: int = 0  # counts, last sent
    target_in_effect: int = 0  # sent before the last SYNC (the drive took it at that SYNC)
    target_followed: int = 0  # sent before the SYNC before: what the drive followed until the last SYNC
    controlword: int = 0
    seen_s: float | None = None
    fault_reported: bool = False
    fe_reported: bool = False
    missing_reported: bool = False
