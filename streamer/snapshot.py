"""The job's state at one cycle (:class:`Sample`, taken in the cycle in a microsecond or two) and the state as
plain JSON-able data (:func:`state_dict`, made by the I/O thread, outside the cycle)."""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from ductpaint.streamer.interface import State
from ductpaint.streamer.timescale import LIMIT_KINDS

if TYPE_CHECKING:
    from ductpaint.streamer.prepared import PreparedPlan


def index_of_max(a: list[float]) -> int:
    """The index of the largest of ``a`` (the first NaN if any): ``np.argmax`` without releasing the GIL.
    ``np.argmax`` releases it, and a waiting thread (the I/O thread publishing on Zenoh) would then run inside
    the control cycle until it blocks or the interpreter's switch interval (5 ms) takes the GIL back."""
    total = sum(a)  # NaN if any is (the values are absolute: no inf - inf)
    if total != total:
        return next(i for i, x in enumerate(a) if x != x)
    return a.index(max(a))


class Sample(NamedTuple):
    """The job's state at one cycle, as handed over to the I/O thread (see :meth:`Job.sample`)."""

    t: float
    state: State
    prepared: PreparedPlan | None
    s: float | None
    sd: float | None
    speed: float
    q_cmd: np.ndarray
    q_act: np.ndarray | None
    fe: np.ndarray
    fe_max_job: float
    gun_on: bool
    flux_l_min: float
    rings_done: int
    faults: tuple[dict[str, Any], ...]
    interrupted: dict[str, Any] | None
    names: Sequence[str]  # the cell's joint names
    limited: tuple[int, int, float] | None = None  # the override limited: (joint, LIMIT_KINDS index, allowed rate)
    at_rest: bool = True  # no motion under way (path at rest and no free move): what the service waits for
    homing: tuple[str, ...] = ()  # per joint: unhomed, homing, homed, absolute or failed
    jog: tuple[str, int, float] | None = None  # the jog under way: (joint or nozzle axis, direction, speed %)


def segment_of(prepared: PreparedPlan | None, s: float | None) -> dict[str, Any] | None:
    if prepared is None or s is None:
        return None
    k = bisect.bisect_right(prepared.seg_starts, s) - 1
    if k < 0:
        return None
    seg = prepared.plan.segments[k]
    return {"kind": seg.kind, "ring": seg.ring, "pass": seg.pass_}


def state_dict(x: Sample) -> dict[str, Any]:
    """The state as plain JSON-able data (the …/state payload, without the cycle figures)."""
    fe_abs = np.abs(x.fe).tolist()
    k = index_of_max(fe_abs) if fe_abs else 0
    plan = x.prepared.plan if x.prepared else None
    seg = segment_of(x.prepared, x.s)
    return {
        "t": round(x.t, 6),
        "state": x.state,
        "plan": plan.name if plan else None,
        "plan_time_s": round(x.s, 6) if x.s is not None else None,
        "rate": round(x.sd, 6) if x.sd is not None else None,
        "progress": round(x.s / plan.duration_s, 6) if (x.s is not None and plan) else None,
        "segment": seg["kind"] if seg else None,
        "ring": seg["ring"] if seg else None,
        "pass": seg["pass"] if seg else None,
        "speed_percent": round(x.speed * 100, 3),
        "q_cmd": x.q_cmd.tolist(),
        "q_act": x.q_act.tolist() if x.q_act is not None else None,
        "following_error_max": {"value": fe_abs[k] if fe_abs else 0.0,
                                "joint": x.names[k], "job_max": x.fe_max_job},
        "gun": {"on": x.gun_on, "flux_l_min": round(x.flux_l_min, 6)},
        "rings_done": x.rings_done,
        "faults": list(x.faults),
        "interrupted": x.interrupted,
        "homing": dict(zip(x.names, x.homing, strict=True)) if x.homing else None,
        "jog": None if x.jog is None else {("joint" if x.jog[0] in x.names else "axis"): x.jog[0],
                                           "direction": x.jog[1], "speed_percent": x.jog[2]},
        "speed_limited": None if x.limited is None else {
            "joint": x.names[x.limited[0]], "by": LIMIT_KINDS[x.limited[1]],
            "allowed_percent": round(x.limited[2] * 100, 3)},
    }
