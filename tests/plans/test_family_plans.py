"""Family members planned end to end as a user runs them: ``ductpaint plan`` → ``ductpaint check`` →
``ductpaint demo --plan`` to done (virtual time, the whole plan), and the property that any duct the envelope
accepts either plans within the bounds or is refused with exit 2 and one line.

To keep the time modest on a shared machine the plans use 120 task samples per ring (a process file, as a
user may write one) instead of 400; the bench (bench/bench_family.py) plans the default process."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ductpaint.plans import family
from tests.plans.p1_ducts import ROOT, member
from tests.test_cli_check import ductpaint

CELL_YAML = ROOT / "config" / "cell.yaml"
CLEARANCE_BOUND = 0.025


@pytest.fixture(scope="module")
def process_file(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("proc") / "process.yaml"
    p.write_text(yaml.safe_dump({"rings": {"samples_per_ring": 120}}))
    return p


def _plan(duct: Path, out: Path, process: Path):
    return ductpaint("plan", "--duct", str(duct), "--cell", str(CELL_YAML), "--process", str(process), "-o",
                     str(out), "--json", timeout=1800)


def _meets_bounds(out: Path, res: dict) -> None:
    f = res["plan"]["figures"]
    assert f["min_clearance_m"] >= CLEARANCE_BOUND
    # the film from the plan's own joints: all of the wall between the edge bands within the process tolerance
    # (the test's process keeps the 0.12 m bands, ≥ W/2: the wall the planner judges)
    assert f["film_from_joints"]["in_tolerance"] == 1.0, f["film_from_joints"]
    assert f["fk_pos_err_max_m"] <= 5e-4 and f["fk_axis_err_max_deg"] <= 0.5
    tw = f["hose_twist_deg"]
    assert -f["hose_limit_deg"] / 2 <= tw[0] <= tw[1] <= f["hose_limit_deg"] / 2
    lo, hi = f["ring_flux_l_min"]
    assert 0.05 <= lo <= hi <= 0.30  # the cell's gun range
    c = ductpaint("check", str(out), "--cell", str(CELL_YAML), "--json", timeout=300)
    assert c.returncode == 0, c.stderr
    assert json.loads(c.stdout)["ok"]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["down", "narrow"])
def test_a_family_member_plans_checks_and_runs_to_done(tmp_path, process_file, name):
    # down: refused before issue 13 (j7 at 4.97× its jerk limit); narrow: j10 at 1.29× its acceleration
    out = tmp_path / "plan"
    r = _plan(member(name), out, process_file)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    _meets_bounds(out, res)
    f = res["plan"]["figures"]
    assert f["slowed_rings"] and f["slowed_extra_s"] > 0.0  # adapted by slowing, and says what it cost
    manifest = yaml.safe_load((out / "manifest.yaml").read_text())
    assert manifest["made_by"]["settings"]["boom_behind_inlet_m"] == f["placement"]["behind_m"]
    d = ductpaint("demo", "--plan", str(out), "--run-dir", str(tmp_path / "runs"), "--no-zenoh", "--json",
                  timeout=1800)
    assert d.returncode == 0, d.stderr
    s = json.loads(d.stdout)
    assert s["state"] == "done" and s["faults"] == [] and s["limit_violations"] == 0
    assert s["plan_time_s"] == pytest.approx(res["plan"]["duration_s"], abs=0.1)


@pytest.mark.slow
@settings(max_examples=2, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(seed=st.integers(0, 2**31 - 1))
def test_any_duct_in_the_envelope_plans_within_the_bounds_or_is_refused_cleanly(tmp_path_factory, seed):
    tmp = tmp_path_factory.mktemp("prop")
    (doc,) = family.sample(1, seed, tmp)
    duct = tmp / f"{doc['name']}.yaml"
    proc = tmp / "process.yaml"
    proc.write_text(yaml.safe_dump({"rings": {"samples_per_ring": 120}}))
    out = tmp / "plan"
    r = _plan(duct, out, proc)
    assert "Traceback" not in r.stderr
    if r.returncode == 0:
        _meets_bounds(out, json.loads(r.stdout))
    else:
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert not (out / "manifest.yaml").exists()  # no joint plan written
