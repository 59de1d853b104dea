"""The full-rate joint log: the cycle puts one row a cycle on its Tape (never waiting), the I/O thread
appends them to the run record's joints.bin, and ``ductpaint report`` takes the executed film from it."""

from __future__ import annotations

import numpy as np
import pytest

from ductpaint.plans.robot import load_robot
from ductpaint.service.recordread import executed_poses, load_record
from ductpaint.service.runrecord import read_joint_log
from ductpaint.streamer.mailbox import Tape
from tests.streamer.test_frames import run_scripted


def test_the_tape_hands_over_every_row_once_and_counts_what_a_stalled_reader_lost():
    tape = Tape(2, rows=8)
    for k in range(5):
        tape.put(k * 0.004, [k, -k], None if k == 0 else [k + 0.5, 0.0], k % 2 == 1, 0.17)
    rows, lost = tape.take()
    assert lost == 0 and rows["t"].tolist() == pytest.approx([0.0, 0.004, 0.008, 0.012, 0.016])
    assert np.isnan(rows["q_act"][0]).all() and rows["q_act"][3].tolist() == [3.5, 0.0]
    assert rows["gun"].tolist() == [False, True, False, True, False]
    assert tape.take() == (None, 0)
    for k in range(5, 25):  # 20 rows into a ring of 8 without a reader
        tape.put(k * 0.004, [k, -k], None, False, 0.0)
    rows, lost = tape.take()
    assert lost == 13 and rows["q_cmd"][:, 0].tolist() == list(range(18, 25))


@pytest.fixture(scope="module")
def run(cell, short_plan, tmp_path_factory):
    _, plan = short_plan
    summary, dec, st = run_scripted(cell, plan, tmp_path_factory.mktemp("jointlog"), script="")
    return plan, summary, dec, st


def test_a_demo_record_has_one_joint_sample_per_cycle(cell, run):
    _plan, summary, dec, st = run
    rows, meta = read_joint_log(st.record.folder)
    assert meta["n_joints"] == len(cell.joints) and meta["period_s"] == cell.period_s
    assert meta["rows_lost"] == 0
    assert rows.size == summary["cycle"]["cycles"]
    assert np.allclose(rows["t"], np.arange(rows.size) * cell.period_s)
    # the commanded positions are the setpoints the cycle wrote: the bus carries them (quantised), one a cycle
    n = min(rows.size, dec.q.shape[0])
    assert np.abs(rows["q_cmd"][-n:] - dec.q[-n:]).max() < 1e-3
    assert np.all(np.isfinite(rows["q_act"][-10:]))
    # the gun column is the valve the cycle commanded: open as long as the job says it sprayed
    assert rows["gun"].sum() * cell.period_s == pytest.approx(summary["gun_on_s"], abs=2 * cell.period_s)


def test_the_report_takes_the_executed_motion_from_the_joint_log(cell, run):
    _plan, summary, _, st = run
    rec = load_record(st.record.folder)
    robot = load_robot()
    poses, _notes = executed_poses(rec, robot, len(cell.joints))
    rows, _ = read_joint_log(st.record.folder)
    # every cycle the valve was open (shifted by the valve delays) is a pose, at the actual positions' FK
    assert poses.dt.sum() == pytest.approx(summary["gun_on_s"], abs=2 * cell.period_s)
    assert np.all(np.diff(poses.t) > 0) and np.allclose(np.diff(poses.t)[:50], cell.period_s)
    k = int(np.searchsorted(rows["t"], poses.t[len(poses.t) // 2]))
    m = robot.nozzle(rows["q_act"][k].astype(float))
    assert np.allclose(poses.origin[len(poses.t) // 2], m.translation, atol=1e-6)



def test_the_executed_flux_is_the_cycles_own_not_the_gun_events(cell):
    """A speed override mid-ring changes the commanded flux (it follows the nozzle's speed): the executed film
    takes each cycle's flux from the joint log, not the one the gun event gave when the valve opened."""
    from ductpaint.service.runrecord import joint_log_dtype

    n, dt = 400, cell.period_s
    rows = np.zeros(n, joint_log_dtype(len(cell.joints)))
    rows["t"] = np.arange(n) * dt
    rows["q_cmd"] = rows["q_act"] = 0.0
    rows["gun"] = 1
    rows["flux"] = np.where(np.arange(n) < n // 2, 0.12, 0.144)  # 120 % from the middle on
    rec = {"joint_log": (rows, {"period_s": dt}), "header": {"valve_delays_s": [0.0, 0.0]},
           "events": [{"kind": "gun", "t": 0.0, "on": True, "flux_l_min": 0.12},
                      {"kind": "gun", "t": float(rows["t"][-1]) + dt, "on": False, "flux_l_min": 0.0}]}
    poses, _ = executed_poses(rec, load_robot(), len(cell.joints))
    first, last = poses.flux_l_min[: n // 2 - 1], poses.flux_l_min[n // 2 + 1:]
    assert np.allclose(first, 0.12) and np.allclose(last, 0.144)
