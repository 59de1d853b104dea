"""Curvature compensation (ductpaint.plans.flux_follow): the film under each stroke is read off the 3-D film, the
task planner takes per-sample speed factors, and a thin band slows the strokes that cover it."""

import dataclasses

import numpy as np
import pytest

from ductpaint.plans import spray3d
from ductpaint.plans.errors import PlanError
from ductpaint.plans.flux_follow import plan_tasks_followed, stroke_film
from ductpaint.plans.process import load_process, parse_process
from ductpaint.plans.tasks import plan_tasks
from tests.plans.p1_ducts import PROCESS_YAML, straight


@pytest.fixture(scope="module")
def short():
    duct = straight(length=0.6)
    proc = load_process(PROCESS_YAML)
    return duct, proc, plan_tasks(duct, proc), spray3d.Wall.for_duct(duct, proc)


def test_speed_factors_re_time_the_rings(short):
    duct, proc, tp, _ = short
    f = [np.ones(r.i_end - r.i_start + 1) for r in tp.rings]
    f[0] = np.full_like(f[0], 0.8)
    slow = plan_tasks(duct, proc, speed_factor=f)
    r0, r1 = tp.rings[0], slow.rings[0]
    assert (slow.t[r1.i_end] - slow.t[r1.i_start]) == pytest.approx((tp.t[r0.i_end] - tp.t[r0.i_start]) / 0.8)
    assert np.allclose(slow.spot_speed[r1.i_start + 1:r1.i_end], 0.8 * tp.spot_speed[r0.i_start + 1:r0.i_end])
    # the other rings as before
    a, b = tp.rings[3], slow.rings[3]
    assert slow.t[b.i_end] - slow.t[b.i_start] == pytest.approx(tp.t[a.i_end] - tp.t[a.i_start])


def test_the_film_under_a_stroke_sees_a_thin_band(short):
    duct, _, tp, wall = short
    g = wall.grid
    film = np.ones((g.s.size, g.theta.size))
    band = (np.degrees(g.theta) > 80) & (np.degrees(g.theta) < 100)
    film[:, band] = 0.9
    under = stroke_film(tp, duct, film, g)
    assert len(under) == len(tp.rings)
    th = np.degrees(np.mod(np.arctan2(*(tp.spot[tp.rings[2].i_start:tp.rings[2].i_end + 1][:, [2, 1]].T)), 2 * np.pi))
    inside = (th > 82) & (th < 98)
    assert np.allclose(under[2][inside], 0.9) and np.allclose(under[2][(th < 70) | (th > 110)], 1.0)


def test_compensation_keeps_the_best_round_by_the_3d_film(short):
    duct, proc, tp, wall = short
    assert plan_tasks_followed(duct, proc).t.tolist() == tp.t.tolist()  # 0 rounds: the plain task plan
    best = plan_tasks_followed(duct, dataclasses.replace(proc, flux_following_rounds=1))
    hist = best.figures["flux_following"]
    assert len(hist) == 2 and all(h["dev_neg"] > 0 for h in hist)
    film = spray3d.simulate(wall, spray3d.poses_from_tasks(best), proc, best.design_thickness_m()).stats["whole"]
    assert min(max(h.values()) for h in hist) == pytest.approx(max(film["dev_pos"], film["dev_neg"]), abs=1e-5)


def test_the_process_file_sets_the_rounds():
    assert parse_process({"speed": {"flux_following_rounds": 2}}).flux_following_rounds == 2
    with pytest.raises(PlanError, match=r"speed.flux_following_rounds: must be in \[0, 5\]"):
        parse_process({"speed": {"flux_following_rounds": 9}})
