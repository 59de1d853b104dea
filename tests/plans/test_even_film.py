"""The task plan evens its own film (plans/tasks.py, _even_film): where the chosen interlacing pair leaves the
film uneven where it is judged (more than FILM_BUDGET from its mean, by the 1-D model), the rings are planned
again with more overlap, and the least overlap within the budget (else the evenest) is taken."""

from __future__ import annotations

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ductpaint.plans import coating, family, interlacing, tasks
from ductpaint.plans.duct import load_duct
from ductpaint.plans.process import load_process, parse_process
from tests.plans.p1_ducts import DUCT_YAML

PROC = parse_process({"rings": {"samples_per_ring": 120}})


def _judged(duct, tp) -> float:
    c = coating.simulate_tasks(duct, tp)
    mask = coating.judged_mask(c.grid, duct.length_m, tp.process)
    stats = coating.statistics(c.film, c.grid.area, mask, tp.process.tolerance)
    return max(stats["dev_pos"], stats["dev_neg"])


@pytest.fixture(scope="module")
def drawn(tmp_path_factory):
    d = tmp_path_factory.mktemp("fam")
    family.sample(40, 0, d)
    return d


def test_a_duct_whose_last_rings_leave_the_outlet_end_thin_takes_more_overlap(drawn):
    # family-0-031: with the default pair its last rings end short of the outlet and the film at the judged
    # band's edge falls 5.8 % below the mean; with more overlap the rings end where the film holds
    duct = load_duct(drawn / "family-0-031.yaml", standoff_m=PROC.standoff_m)
    tp = tasks.plan_tasks(duct, PROC)
    f = tp.figures["interlacing_film"]
    first, *others = f["tried"]
    c0, d0 = interlacing.choose_even()
    assert (first["interlacing_c"], first["overlap_d"]) == (round(c0, 4), round(d0, 4))  # the pair chosen before
    assert first["deviation_pct"] > 100 * tasks.FILM_BUDGET and others
    assert f["taken"] == {"interlacing_c": round(tp.c, 4), "overlap_d": round(tp.d, 4)} and tp.d > first["overlap_d"]
    assert _judged(duct, tp) <= tasks.FILM_BUDGET
    assert 100 * _judged(duct, tp) == pytest.approx(others[-1]["deviation_pct"], abs=0.01)


def test_the_reference_keeps_its_pair_and_a_process_files_pair_is_used_as_set():
    proc = load_process(None)
    duct = load_duct(DUCT_YAML, standoff_m=proc.standoff_m)
    tp = tasks.plan_tasks(duct, parse_process({"rings": {"samples_per_ring": 120}}))
    assert len(tp.figures["interlacing_film"]["tried"]) == 1  # within the budget as chosen: nothing else tried
    set_pair = parse_process({"interlacing": {"overlap_d": 0.05, "interlacing_c": 0.3},
                              "rings": {"samples_per_ring": 60}})
    tp = tasks.plan_tasks(duct, set_pair)
    assert (tp.c, tp.d) == (0.3, 0.05) and "interlacing_film" not in tp.figures


@settings(max_examples=3, deadline=None, suppress_health_check=list(HealthCheck))
@given(seed=st.integers(0, 2**31 - 1))
def test_the_pair_taken_is_the_evenest_tried_and_within_the_budget_unless_none_is(tmp_path_factory, seed):
    d = tmp_path_factory.mktemp("draw")
    (doc,) = family.sample(1, seed, d)
    duct = load_duct(d / f"{doc['name']}.yaml", standoff_m=PROC.standoff_m)
    tp = tasks.plan_tasks(duct, PROC)
    f = tp.figures["interlacing_film"]
    devs = [t["deviation_pct"] for t in f["tried"]]
    taken = next(t for t in f["tried"] if (t["interlacing_c"], t["overlap_d"]) == tuple(f["taken"].values()))
    ok = [x for x in devs if x <= 100 * tasks.FILM_BUDGET]
    # the least overlap within the budget (the search stops there), else the evenest of all
    assert taken["deviation_pct"] == (ok[0] if ok else min(devs))
    assert [t["overlap_d"] for t in f["tried"]] == sorted(t["overlap_d"] for t in f["tried"])
    assert 100 * _judged(duct, tp) == pytest.approx(taken["deviation_pct"], abs=0.01)
    yaml.safe_dump(tp.figures["interlacing_film"])  # plain data for the plan's figures
