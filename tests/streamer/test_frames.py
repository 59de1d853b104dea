"""What went on the bus, decoded from the candump log without the streamer's code (python-can + struct):
limits, path fidelity, gun timing and determinism of a scripted job in virtual time."""

from __future__ import annotations

import can
import numpy as np
import pytest

from ductpaint.service.runner import END_STATES, Streamer
from ductpaint.service.runrecord import RunRecord
from ductpaint.service.script import ScriptFeed, parse_script
from ductpaint.service.sim_rig import boot_sim
from ductpaint.streamer.prepared import prepare_plan
from tests.streamer.conftest import check_log, decode_log, quantum

# pause in ring 0, resume, slow to 50 %, speed up to 120 %, stop, retract to the entry
SCRIPT = "5.2 pause\n6.4 resume\n8.5 speed 50\n11 speed 120\n13.5 stop\n14.5 retract\n"


def start_away(cell, plan):
    """Where the arm is before the job: away from the plan's start, so the approach is a real free move."""
    off = np.array([0.05 if j.kind == "prismatic" else 0.2 for j in cell.joints]) * np.array([1, -1] * 5)
    lo = np.array([j.position_min for j in cell.joints])
    hi = np.array([j.position_max for j in cell.joints])
    return np.clip(plan.q[0] + off, lo, hi)


def run_scripted(cell, plan, tmp_path, script=SCRIPT, inject=None, until=None, max_job_s=120.0):
    """A scripted job in lock-step. Every frame after the boot is also taken off the bus by a listener of our
    own (a third virtual-bus node) and written with python-can's candump writer: that log is what we decode."""
    record = RunRecord(tmp_path / "runs", plan.name, {"plan": plan.name})
    rig = boot_sim(cell, can_log=record.can_log, initial_positions=start_away(cell, plan))
    tap = can.Bus(interface="virtual", channel=rig.cell.bus.channel)
    tapped: list[can.Message] = []
    try:
        feed = ScriptFeed(parse_script(script), prepare_plan(plan, rig.cell), until_s=until)

        def script_fn(job, t):
            while (msg := tap.recv(0.0)) is not None:
                tapped.append(msg)
            if inject is not None:
                inject(rig, job, t)
            return feed(job, t)

        st = Streamer(rig.cell, rig.drivers, sim=rig.sim, zenoh=False, record=record, script=script_fn)
        st.run(lambda job: feed.finished and job.state in END_STATES and (job.ts is None or job.ts.at_rest),
               max_job_s=max_job_s)
        summary = st.close()
        summary["_t0"] = st.cycle.t0
        summary["_gun"] = list(rig.sim.gun.records)
        while (msg := tap.recv(0.0)) is not None:
            tapped.append(msg)
    finally:
        tap.shutdown()
        rig.close()
    check_log(record.can_log)  # the drivers' own log, boot included: every line a candump line
    summary["_drivers_log"] = record.can_log
    log = tmp_path / "tap.log"
    with can.CanutilsLogWriter(str(log)) as w:
        for m in tapped:
            w.on_message_received(m)
    return summary, decode_log(log, rig.cell), st


@pytest.fixture(scope="module")
def scripted(cell, short_plan, tmp_path_factory):
    _, plan = short_plan
    return run_scripted(cell, plan, tmp_path_factory.mktemp("scripted"))


def test_the_approach_is_one_time_synchronised_move(cell, short_plan, scripted):
    """From where the arm stood to the plan's start, every joint starts and ends its move together."""
    _, plan = short_plan
    _, dec, _ = scripted
    lsb = quantum(cell)
    q = dec.q[dec.enabled]
    arrive = int(np.flatnonzero((np.abs(q - plan.q[0]) / lsb).max(axis=1) <= 0.5 + 1e-6)[0])
    moving = np.abs(np.diff(q[: arrive + 1], axis=0)) > lsb  # (cycles, joints): the setpoint changed
    assert arrive > 50 and np.abs(q[0] - plan.q[0]).min() > 0.04  # a real move
    first = moving.argmax(axis=0)
    last = moving.shape[0] - 1 - moving[::-1].argmax(axis=0)
    assert first.max() - first.min() <= 2 and last.max() - last.min() <= 2, (first, last)


def _limits(cell):
    return (np.array([j.velocity_max for j in cell.joints]), np.array([j.acceleration_max for j in cell.joints]),
            np.array([j.jerk_max for j in cell.joints]))


def test_the_script_ran_as_written(scripted):
    summary, dec, st = scripted
    assert summary["state"] == "done" and not summary["faults"]
    assert len(dec.q) == st.cycle.k  # every cycle's SYNC is in the log
    with can.CanutilsLogReader(str(summary["_drivers_log"])) as reader:  # and in the drivers' own log
        assert sum(m.arbitration_id == 0x080 for m in reader) == st.cycle.k
    states = [e["state"] for e in st.io.events if e["kind"] == "state"]
    for s in ("approach", "running", "pausing", "paused", "resuming", "stopping", "stopped", "retracting", "done"):
        assert s in states
    assert summary["rings_incomplete"] >= 1  # the pause was in ring 0


def test_setpoints_within_velocity_acceleration_and_jerk_limits(cell, scripted):
    """Divided differences bound the mean derivative over their span, so |Δ^k q| / (h^k) <= max |q^(k)|;
    strides keep the encoder quantisation (≤ 1, 2, 4 counts) small against the limits."""
    _, dec, _ = scripted
    q = dec.q[dec.enabled]  # the drives follow their targets only in operation enabled
    assert len(q) > 1000 and dec.enabled[np.flatnonzero(dec.enabled)[0]:].all()  # enabled once, then always
    dt = cell.period_s
    vmax, amax, jmax = _limits(cell)
    lsb = quantum(cell)
    v = np.abs(np.diff(q, axis=0)) / dt
    assert (v <= vmax * 1.01 + lsb / dt).all(), (v / vmax).max(axis=0)
    k = 10
    qa = q[::k]
    a = np.abs(np.diff(qa, 2, axis=0)) / (k * dt) ** 2
    assert (a <= amax * 1.01 + 2 * lsb / (k * dt) ** 2).all(), (a / amax).max(axis=0)
    k = 25
    qj = q[::k]
    j = np.abs(np.diff(qj, 3, axis=0)) / (k * dt) ** 3
    assert (j <= jmax * 1.01 + 4 * lsb / (k * dt) ** 3).all(), (j / jmax).max(axis=0)
    # and the motion is not trivial: the run used a real share of the limits
    assert (v / vmax).max() > 0.2


def _path_parameter(traj, q, dur, scale):
    """For each setpoint, the plan time whose q(s) is nearest in encoder counts (``scale`` = SI per count):
    a dense grid, then three rounds of local refinement. Returns (s, error in counts, max over joints)."""
    grid = np.linspace(0.0, dur, int(dur * 1000) + 1)
    qg = traj.sample_many(grid)[0] / scale
    s_out = np.empty(len(q))
    err = np.empty(len(q))
    m = 0
    for i, x in enumerate(q / scale):
        lo_i, hi_i = max(m - 100, 0), min(m + 101, len(grid))  # the path moves < 0.1 s of plan per cycle
        d = np.abs(qg[lo_i:hi_i] - x).max(axis=1)
        m = lo_i + int(np.argmin(d))
        if d.min() > 2.0:  # not near the last match (a jump would fail the test anyway): search everything
            m = int(np.argmin(np.abs(qg - x).max(axis=1)))
        lo, hi = grid[max(m - 1, 0)], grid[min(m + 1, len(grid) - 1)]
        for _ in range(3):
            ss = np.linspace(lo, hi, 21)
            dd = np.abs(traj.sample_many(ss)[0] / scale - x).max(axis=1)
            k = int(np.argmin(dd))
            lo, hi = ss[max(k - 1, 0)], ss[min(k + 1, 20)]
        s_out[i], err[i] = ss[k], dd[k]
    return s_out, err


def test_setpoints_stay_on_the_planned_path(cell, short_plan, scripted):
    """From the first SYNC after the approach to the end: every setpoint is q(s) for some plan time s,
    within encoder quantisation, through pause, resume, speed changes, stop and retract."""
    _, plan = short_plan
    _, dec, _ = scripted
    q0 = plan.q[0]
    lsb = quantum(cell)
    on_path_from = int(np.flatnonzero((np.abs(dec.q - q0) / lsb).max(axis=1) <= 0.5 + 1e-6)[0])
    q = dec.q[on_path_from:]
    s, err = _path_parameter(plan.trajectory(), q, plan.duration_s, lsb)
    assert (err <= 0.75).all(), err.max()  # rounding to counts: 0.5, plus the search's resolution
    assert s.max() > plan.duration_s * 0.5 and s[-1] < 0.01  # it went far along and came back (retract)


def test_gun_switches_ahead_by_the_valve_delays(cell, short_plan, scripted):
    """The simulated gun records when each valve change happened; the path position then (from the
    decoded setpoints) is within one cycle of path of the planned event, at any steady speed."""
    _, plan = short_plan
    summary, dec, _ = scripted
    dt = cell.period_s
    s, _ = _path_parameter(plan.trajectory(), dec.q, plan.duration_s, quantum(cell))
    t0 = summary["_t0"]
    planned = [(e.t, e.on) for e in plan.gun_events]
    checked = 0
    for rec in summary["_gun"]:
        if rec.reason != "command":
            continue
        k = (rec.valve_s - t0) / dt  # the valve change in cycles since the first SYNC
        k0 = int(np.floor(k))
        if k0 + 1 >= len(s):
            continue
        s_valve = s[k0] + (k - k0) * (s[k0 + 1] - s[k0])
        rate = abs(s[k0 + 1] - s[k0]) / dt
        kc = round((rec.time_s - t0) / dt)  # the SYNC that carried the command
        rate_cmd = abs(s[kc + 1] - s[kc]) / dt
        steady = rate > 0.2 and abs(rate - rate_cmd) <= 0.01 * rate  # same speed over the valve delay
        nearest = min(planned, key=lambda p: abs(p[0] - s_valve) if p[1] == rec.on else np.inf)
        if steady and abs(nearest[0] - s_valve) < 0.5:  # a planned switch at a steady speed
            assert abs(nearest[0] - s_valve) <= rate * dt + 1e-6, (rec, s_valve, nearest)
            checked += 1
    assert checked >= 3


@pytest.mark.slow
def test_same_inputs_same_frames(cell, short_plan, scripted, tmp_path):
    """Same plan, configuration and script in virtual time: a bit-identical stream of CAN frames."""
    _, plan = short_plan
    _, dec1, _ = scripted
    _, dec2, _ = run_scripted(cell, plan, tmp_path)
    assert len(dec1.frames) == len(dec2.frames) and dec1.frames == dec2.frames


def _first_difference(a, b):
    for i, (x, y) in enumerate(zip(a, b, strict=False)):
        if x != y:
            return i, a[max(i - 3, 0):i + 3], b[max(i - 3, 0):i + 3]
    return None


def test_nozzle_and_key_points_stay_on_the_path(cell, short_plan, scripted):
    """Forward kinematics (ductpaint.plans.robot, pinocchio) of the decoded setpoints against the plan's own pose at the
    nearest plan time: the nozzle within 0.5 mm and every link key point within 1 mm of the path, through
    pause, resume, speed changes, stop and retract."""
    from ductpaint.plans.robot import load_robot

    _, plan = short_plan
    _, dec, _ = scripted
    robot = load_robot(None)
    lsb = quantum(cell)
    start = int(np.flatnonzero((np.abs(dec.q - plan.q[0]) / lsb).max(axis=1) <= 0.5 + 1e-6)[0])
    q = dec.q[start::5]  # every 5th cycle: 20 ms of the run
    traj = plan.trajectory()
    s, _ = _path_parameter(traj, q, plan.duration_s, lsb)
    nozzle_err, key_err = 0.0, 0.0
    for x, si in zip(q, s, strict=True):
        ref = traj.position(si)
        n_ref, k_ref = robot.nozzle(ref).translation.copy(), robot.keypoints(ref).copy()
        n_act, k_act = robot.nozzle(x).translation, robot.keypoints(x)
        nozzle_err = max(nozzle_err, float(np.linalg.norm(n_act - n_ref)))
        key_err = max(key_err, float(np.linalg.norm(k_act - k_ref, axis=1).max()))
    assert nozzle_err <= 0.5e-3 and key_err <= 1e-3, (nozzle_err, key_err)
