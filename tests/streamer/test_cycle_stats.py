"""The cycle's timing rings are read by other threads only through CycleStats.window: copies of the rows up to
the count read first, the oldest rows of the ring (which the cycle may be overwriting) left out."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ductpaint.streamer.cycle import STATS_GUARD, STATS_WINDOW, CycleStats, cycle_figures


@settings(max_examples=20, deadline=None)
@given(n=st.integers(0, STATS_WINDOW + 3 * STATS_GUARD), since=st.integers(0, STATS_WINDOW + 3 * STATS_GUARD))
def test_the_window_is_the_last_rows_from_since(n, since):
    s = CycleStats(0.004)
    for k in range(n) if n < 4096 else ():
        s.record(k * 1e-6, k * 1e-7, k * 1e-8)
    if n >= 4096:  # the same rows, written at once
        k = np.arange(n)
        s.compute_s[k % STATS_WINDOW], s.late_s[k % STATS_WINDOW] = k * 1e-6, k * 1e-7
        s.cycles = n
    w = s.window(since)
    rows = max(0, min(n - since, STATS_WINDOW - STATS_GUARD))
    assert w["cycles"] == n and len(w["compute_s"]) == rows
    np.testing.assert_allclose(w["compute_s"], np.arange(n - rows, n) * 1e-6)
    np.testing.assert_allclose(w["late_s"], np.arange(n - rows, n) * 1e-7)
    w["compute_s"][:] = -1.0  # a copy: the reader cannot disturb the ring
    assert (s.compute_s >= 0).all()


def test_figures_of_an_empty_window_are_zero():
    f = cycle_figures(0.004, CycleStats(0.004).window())
    assert f["cycles"] == 0 and f["compute_ms"] == {"p50": 0.0, "p99": 0.0, "max": 0.0}
