"""The job summary counts a ring interrupted by a stop the same way as one interrupted by a pause."""

from __future__ import annotations

from tests.streamer.test_frames import run_scripted


def test_a_stop_mid_ring_counts_the_ring_as_incomplete_as_a_pause_does(cell, short_plan, tmp_path):
    _, plan = short_plan
    stopped, _, _ = run_scripted(cell, plan, tmp_path / "stop", script="5.2 stop\n")
    paused, _, _ = run_scripted(cell, plan, tmp_path / "pause", script="5.2 pause\n6.4 resume\n")
    assert stopped["state"] == "stopped" and paused["state"] == "done"
    assert stopped["rings_incomplete"] == paused["rings_incomplete"] == 1
    assert stopped["rings_painted"] == 0 and paused["rings_painted"] == len(plan.rings) - 1
