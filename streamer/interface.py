"""What crosses the real-time core's seams: the job's vocabulary and plain data, and what the cycle needs from
the drivers.

- Enums for the job's states, the operator's verbs, the requests the job makes of the drives and the kinds of
  event it reports. They are ``StrEnum``: each member *is* its string, so the JSON on Zenoh and in the run
  records is unchanged, and a client compares ``state == "running"`` as before.
- ``Command``/``Reply``/``Inputs``/``Outputs``: one cycle's input and output of :meth:`Job.update` (plain data
  in, plain data out, as Ruckig's ``update(input, output)``).
- ``Hardware``: the ``typing.Protocol`` for the drivers as the cycle uses them (read → update → write → sync,
  the requests, the lifecycle). ``ductpaint.drivers.Drivers`` satisfies it, on a real bus or on the simulated
  cell's virtual bus alike.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

if TYPE_CHECKING:  # annotations only: the CLI's `cmd` reads the verbs without loading numpy
    import numpy as np


class State(StrEnum):
    IDLE = "idle"
    ENABLING = "enabling"
    READY = "ready"
    APPROACH = "approach"
    RUNNING = "running"
    PAUSING = "pausing"
    PAUSED = "paused"
    RESUMING = "resuming"
    STOPPING = "stopping"
    STOPPED = "stopped"
    HOMING = "homing"
    JOGGING = "jogging"
    RETRACTING = "retracting"
    REWINDING = "rewinding"
    DONE = "done"
    FAULT = "fault"


# the states in which the job moves along the plan's path, and those a jog may begin in
PATH_STATES = (State.RUNNING, State.PAUSING, State.RESUMING, State.STOPPING, State.RETRACTING, State.REWINDING)
JOG_STATES = (State.IDLE, State.READY, State.STOPPED)


class Verb(StrEnum):
    ENABLE = "enable"
    DISABLE = "disable"
    LOAD = "load"
    START = "start"
    PAUSE = "pause"
    RESUME = "resume"
    STOP = "stop"
    RETRACT = "retract"
    SPEED = "speed"
    RESET = "reset"
    STATUS = "status"
    HOME = "home"
    JOG = "jog"


VERBS = tuple(Verb)
# the verbs that stop the arm: a lane of their own on the command path, never refused as busy
STOP_VERBS = (Verb.STOP, Verb.PAUSE, Verb.RETRACT)


class Request(StrEnum):
    """What the job asks of the drives this cycle (with the joints it concerns, or all)."""

    ENABLE = "enable"
    DISABLE = "disable"
    QUICK_STOP = "quick_stop"
    FAULT_RESET = "fault_reset"
    HOME = "home"  # enable and start the drive's homing (the drive already in homing mode)


class EventKind(StrEnum):
    """The ``kind`` of every event the job reports (…/event and events.jsonl)."""

    STATE = "state"
    COMMAND = "command"
    PLAN = "plan"
    JOB = "job"
    REWIND = "rewind"
    REJOIN = "rejoin"
    SPEED = "speed"
    FAULT = "fault"
    DRIVE = "drive"
    GUN = "gun"
    RING_START = "ring_start"
    RING_DONE = "ring_done"
    RING_INCOMPLETE = "ring_incomplete"
    LIMIT = "limit"
    HOMING = "homing"
    JOG = "jog"


@dataclass(frozen=True)
class Command:
    verb: str  # a Verb; any other string is refused by the job with the list of verbs
    args: dict[str, Any] = field(default_factory=dict)
    token: int = 0  # routes the reply back to whoever asked


@dataclass(frozen=True)
class Reply:
    token: int
    ok: bool
    state: State
    error: str | None
    extra: dict[str, Any] | None = None


class DriveEventLike(Protocol):
    """A drive event as the job reads it (``ductpaint.drivers.DriveEvent``)."""

    node: int | None
    joint: str | None
    kind: str
    text: str


@dataclass
class Inputs:
    """One cycle's input: time [s], feedback from the drives, commands, the cycle's own health."""

    t: float
    positions: np.ndarray | None = None  # actual joint positions (SI); None before the first feedback
    following_error: np.ndarray | None = None
    enabled: bool = False
    faulted: bool = False
    drive_events: Sequence[DriveEventLike] = ()
    commands: Sequence[Command] = ()
    cycle_fault: str | None = None  # overrun streak, bus error: set by the cycle
    job_error: str | None = None  # an earlier update raised (the cycle held the last setpoints): set by the cycle
    homing: Sequence[str] = ()  # per joint "", "homing", "homed" or "error" while the drives home (else empty)


@dataclass
class Outputs:
    positions: np.ndarray
    gun_on: bool
    flux_l_min: float
    requests: list[tuple[Request, tuple[str, ...] | None]]  # (Request.ENABLE, None), (QUICK_STOP, ("j4",)), …
    replies: list[Reply]
    events: list[dict[str, Any]]


class Refused(Exception):
    """A command that does not fit: the reason goes back in the reply."""


class FeedbackLike(Protocol):
    """What :meth:`Hardware.read` returns (``ductpaint.drivers.Feedback``)."""

    positions: np.ndarray
    following_error: np.ndarray
    enabled: bool
    faulted: bool
    events: Sequence[DriveEventLike]
    homing: Sequence[str]


@runtime_checkable
class Hardware(Protocol):
    """The drivers as the cycle needs them: ros2_control's hardware interface, in CANopen terms.

    Lifecycle (ros2_control's): ``configure`` boots every node (NMT reset, SDO configuration read back, PDO
    mapping; the nodes stay pre-operational); ``activate`` starts them (NMT start) and the cycle's traffic;
    ``deactivate`` ends it (NMT pre-operational); ``boot`` is configure and activate in one call. ``enable`` and
    ``disable`` switch the axes' power stages (CiA 402 operation enabled / switched on); ``close`` deactivates
    and releases the bus. Each cycle: ``read`` the feedback that arrived since the last SYNC, the job updates,
    ``write`` the setpoints and the gun output, ``sync``. ``quick_stop``, ``fault_reset`` and ``home`` (start the
    homing of drives already in homing mode) are the job's other requests.
    """

    def configure(self, timeout_s: float = ...) -> Any: ...

    def activate(self, timeout_s: float = ...) -> None: ...

    def deactivate(self) -> None: ...

    def boot(self, timeout_s: float = ...) -> Any: ...

    def read(self, now_s: float) -> FeedbackLike: ...

    def write(self, positions: np.ndarray, gun_on: bool, flux_l_min: float) -> None: ...

    def sync(self, now_s: float) -> None: ...

    def enable(self, joints: Sequence[str] | None = None) -> None: ...

    def disable(self, joints: Sequence[str] | None = None) -> None: ...

    def quick_stop(self, joints: Sequence[str] | None = None) -> None: ...

    def home(self, joints: Sequence[str] | None = None) -> None: ...

    def fault_reset(self, joints: Sequence[str] | None = None) -> None: ...

    @property
    def positions(self) -> np.ndarray: ...

    def close(self) -> None: ...


def send_request(hw: Hardware, request: Request, joints: tuple[str, ...] | None) -> None:
    """One of the job's requests to the drives: a method of the Protocol each, no dispatch by name."""
    request = Request(request)  # ValueError for a request the drives do not have
    named = list(joints) if joints else None  # None: every axis
    if request is Request.ENABLE:
        hw.enable(joints=named)
    elif request is Request.DISABLE:
        hw.disable(joints=named)
    elif request is Request.QUICK_STOP:
        hw.quick_stop(joints=named)
    elif request is Request.FAULT_RESET:
        hw.fault_reset(joints=named)
    elif request is Request.HOME:
        hw.home(joints=named)
    else:  # a member added to Request without a branch here
        raise ValueError(f"no branch for request {request!r}")
