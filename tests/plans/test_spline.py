"""The one spline module (ductpaint.plans.spline): the peaks per interval are those of the sampled spline."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ductpaint.plans import spline
from ductpaint.plans.planfile import Trajectory


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 12))
def test_interval_peaks_bound_the_sampled_spline_and_are_reached(seed, n):
    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.05, 1.0, n - 1))])
    q, qd = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    pk = spline.interval_peaks(t, qd, spline.coefficients(t, q, qd))
    traj = Trajectory(t, q, qd)
    for k in range(n - 1):
        ts = np.linspace(t[k], t[k + 1], 4001)[:-1]  # t_k+1 itself belongs to the next interval
        _, v, a = traj.sample_many(ts)
        jerk = np.array([traj.sample(x)[3] for x in ts[::400]])
        scale = 1.0 + np.abs(v).max()
        assert np.all(np.abs(v).max(axis=0) <= pk.velocity[k] + 1e-9 * scale)
        assert np.allclose(np.abs(v).max(axis=0), pk.velocity[k], rtol=2e-3, atol=1e-6 * scale)
        assert np.allclose(np.abs(a).max(axis=0), pk.acceleration[k], rtol=2e-3, atol=1e-6)
        assert np.allclose(np.abs(jerk).max(axis=0), pk.jerk[k])


def test_trajectory_peaks_are_the_largest_interval_peaks_and_their_times():
    t = np.array([0.0, 1.0, 2.0])
    q = np.array([[0.0], [1.0], [0.0]])
    qd = np.array([[0.0], [0.0], [0.0]])
    (v, tv), (a, _), (j, _) = Trajectory(t, q, qd).peaks()
    assert np.isclose(v[0], 1.5) and np.isclose(tv[0], 0.5)  # 3Δq/(2h) at the middle of the first interval
    assert np.isclose(a[0], 6.0) and np.isclose(j[0], 12.0)
