"""A virtual-time job's candump log is in the virtual clock: the cadence reads off the log, and it stays in
causal order with the boot's wall-clock frames before it."""

from __future__ import annotations

import can
import numpy as np

from tests.drivers.test_can_log_order import check_causal
from tests.streamer.test_frames import run_scripted


def test_a_virtual_time_job_logs_the_virtual_clock_one_period_a_sync(cell, short_plan, tmp_path):
    _, plan = short_plan
    summary, _, _ = run_scripted(cell, plan, tmp_path, script="")
    msgs = list(can.CanutilsLogReader(str(summary["_drivers_log"])))
    check_causal(msgs)  # the boot and the whole job
    sync = np.array([m.timestamp for m in msgs if m.arbitration_id == 0x080])
    assert sync.size >= summary["cycle"]["cycles"] - 1
    # the cadence reads off the log: every SYNC one period after the last (the job ran far faster than that)
    assert np.allclose(np.diff(sync), cell.period_s, atol=1e-5)
