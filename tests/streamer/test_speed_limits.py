"""The joint limits hold at every speed override: the rate along the path is bounded at each point by what the
limits allow there (a per-plan profile, looked ahead far enough to brake into a stretch where the plan uses its
limits fully), and the state says when the override is limited and by which joint."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ductpaint.plans.synthetic import synthetic_plan
from ductpaint.streamer.timescale import AHEAD_BLOCKS, SPEED_MAX, PathBounds, TimeScale, joint_motion
from tests.streamer.conftest import quantum
from tests.streamer.test_job import Harness

DT = 0.004


def _lim(cell):
    return [np.array([getattr(j, k) for j in cell.joints]) for k in ("velocity_max", "acceleration_max", "jerk_max")]


@pytest.fixture(scope="module")
def tight(cell):
    """A plan and a cell whose limits it uses as the reference plan does its own in the ring-to-ring
    transitions: 99 % of the jerk limit, 95 % of the acceleration, 90 % of the velocity limit at its peaks, so
    any rate above 1 there exceeds them."""
    import dataclasses

    plan = synthetic_plan(cell, duration_s=30.0, fraction=0.9)
    (vpk, _), (apk, _), (jpk, _) = plan.trajectory().peaks()
    joints = tuple(dataclasses.replace(j, velocity_max=float(v) / 0.90, acceleration_max=float(a) / 0.95,
                                       jerk_max=float(jk) / 0.99)
                   for j, v, a, jk in zip(cell.joints, vpk, apk, jpk, strict=True))
    return dataclasses.replace(cell, joints=joints), plan


def test_the_profile_is_the_plan_at_100_percent_and_brakes_ahead_of_a_binding_stretch(tight):
    cell, plan = tight
    b = PathBounds(plan, *_lim(cell))
    allowed = np.array(b._allowed)
    assert allowed.min() >= 1.0  # the plan is within the limits: 100 % is never limited
    caps = np.minimum(b._cap, SPEED_MAX)
    n = len(caps)
    for k in range(n):  # never above what this block and the next ones allow
        assert allowed[k] <= caps[k:k + AHEAD_BLOCKS + 1].min() + 1e-12
    assert allowed.min() < SPEED_MAX  # the plan's own use of its limits does bind


def test_at_120_percent_a_plan_near_its_limits_stays_within_them(tight):
    """The time scaling alone, analytic derivatives of q(s(t)) and finite differences of the setpoints."""
    cell, plan = tight
    lim = _lim(cell)
    ts = TimeScale(PathBounds(plan, *lim), DT)
    traj = plan.trajectory()
    ts.set_rate(1.2)
    qs, worst, limited = [], np.zeros(3), set()
    while ts.state.s < plan.duration_s:
        r = ts.step(1.2)
        q, v, a, j = joint_motion(traj.sample(r.s), r)
        worst = np.maximum(worst, [np.max(np.abs(x) / m) for x, m in zip((v, a, j), lim, strict=True)])
        qs.append(q)
        if ts.limited is not None:
            limited.add(ts.limited)
    assert (worst <= 1.0).all(), worst
    q = np.array(qs)
    for k in (1, 5, 10):
        qa = q[::k]
        ratios = [(np.abs(np.diff(qa, d, axis=0)) / (k * DT) ** d / m).max() for d, m in zip((1, 2, 3), lim,
                                                                                             strict=True)]
        assert max(ratios) <= 1.0, (k, ratios)
    assert limited  # the override was limited somewhere, by a named joint and kind


def test_the_state_says_when_and_by_which_joint_the_override_is_limited(tight):
    cell, plan = tight
    h = Harness(cell, plan)
    assert h.cmd("load").ok and h.cmd("enable").ok
    h.run_until("ready")
    assert h.cmd("speed", percent=120).ok and h.cmd("start").ok
    h.run_until("running")
    seen = []
    for _ in range(int(20.0 / DT)):
        h.step()
        seen.append(h.job.snapshot()["speed_limited"])
    limited = [x for x in seen if x is not None]
    assert limited  # limited where the plan needs it
    assert {x["joint"] for x in limited} <= set(cell.joint_names)
    assert {x["by"] for x in limited} <= {"velocity", "acceleration", "jerk"}
    assert all(x["allowed_percent"] < 120 for x in limited)
    assert h.job.limit_violations == 0
    assert h.cmd("speed", percent=100).ok
    h.step(n=int(12.0 / DT))
    assert h.job.snapshot()["speed_limited"] is None  # 100 % is within the limits everywhere


@pytest.fixture(scope="module")
def reference(cell, tmp_path_factory):
    from ductpaint.cli.demo import reference_plan
    from ductpaint.service.runner import virtual_cell

    return reference_plan(virtual_cell(cell), tmp_path_factory.mktemp("ref"))


@pytest.mark.slow
def test_the_reference_plan_at_120_percent_keeps_every_limit(cell, reference, tmp_path):
    """The issue's case: the reference plan at 120 % in lock-step through its first ring-to-ring transitions
    (where the plan uses its limits fully: j1 reached 1.28× its jerk limit at 122.9–123.1 s and 145.4–145.6 s
    of plan), decoded from the frames: v/a/j within the limits, 0 violations in the job's summary."""
    from tests.streamer.test_frames import run_scripted

    summary, dec, _ = run_scripted(cell, reference, tmp_path, script="0 speed 120\n", until=150.0,
                                  max_job_s=200.0)
    assert summary["state"] == "stopped" and summary["plan_time_s"] >= 150.0, summary
    assert not summary["faults"], summary["faults"]
    assert summary["limit_violations"] == 0, summary["peak_over_limit"]
    q = dec.q[dec.enabled]
    vmax, amax, jmax = _lim(cell)
    lsb = quantum(cell)
    v = np.abs(np.diff(q, axis=0)) / DT
    assert (v <= vmax + lsb / DT).all(), (v / vmax).max(axis=0)
    for k in (5, 10):
        qa = q[::k]
        a = np.abs(np.diff(qa, 2, axis=0)) / (k * DT) ** 2
        assert (a <= amax + 2 * lsb / (k * DT) ** 2).all(), (k, (a / amax).max(axis=0))
    for k in (10, 25):
        qj = q[::k]
        j = np.abs(np.diff(qj, 3, axis=0)) / (k * DT) ** 3
        assert (j <= jmax + 4 * lsb / (k * DT) ** 3).all(), (k, (j / jmax).max(axis=0))
    states = [json.loads(x) for x in (Path(summary["run_dir"]) / "state.jsonl").read_text().splitlines()]
    limited = [s["speed_limited"] for s in states if s.get("speed_limited")]
    assert limited and all(x["allowed_percent"] < 120 for x in limited)
    rates = [s["rate"] for s in states if s["state"] == "running" and s["rate"] is not None]
    assert max(rates) > 1.15  # and it did run faster than planned where the limits allow
