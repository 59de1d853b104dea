"""``ductpaint plan`` and ``ductpaint interlacing`` as a user runs them (subprocess, exit codes, JSON)."""

from __future__ import annotations

import json
import re

import pytest
import yaml

from tests.plans.p1_ducts import DUCT_YAML, ROOT, reference_doc
from tests.test_cli_check import ductpaint

CELL_YAML = ROOT / "config" / "cell.yaml"


def test_plan_tasks_only_writes_the_task_plan_and_figures(tmp_path):
    out = tmp_path / "out"
    r = ductpaint("plan", "--duct", str(DUCT_YAML), "--cell", str(CELL_YAML), "-o", str(out), "--tasks-only",
                  "--process", str(ROOT / "config" / "process.yaml"), "--json", timeout=120)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["ok"] and res["tasks"]["rings"] == 46
    manifest = yaml.safe_load((out / "tasks" / "tasks.yaml").read_text())
    assert set(res["files"]) == {"coating.png", "interlacing.png", f"tasks/{manifest['arrays']['file']}",
                                 "tasks/tasks.yaml"}
    assert re.fullmatch(r"tasks-[0-9a-f]{16}\.npz", manifest["arrays"]["file"])  # named by its content
    whole = next(row for row in res["coating"] if row["region"] == "whole")
    assert max(whole["dev_pos_pct"], whole["dev_neg_pct"]) <= 6.0
    assert manifest["format"] == "ductpaint-tasks" and len(manifest["gun_events"]) == 2 * 46


def test_a_bad_duct_file_is_one_line_and_nothing_is_written(tmp_path):
    doc = reference_doc()
    doc["outlet"]["corner_radii_m"] = [0.05, 0.2, 0.2, 0.2]
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(doc))
    out = tmp_path / "out"
    r = ductpaint("plan", "--duct", str(bad), "--cell", str(CELL_YAML), "-o", str(out), "--tasks-only")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.yaml" in lines[0] and "standoff" in lines[0]
    assert "Traceback" not in r.stderr and not out.exists()


def test_a_bad_process_file_is_refused(tmp_path):
    bad = tmp_path / "p.yaml"
    bad.write_text("speed:\n  base_m_s: fast\n")
    r = ductpaint("plan", "--duct", str(DUCT_YAML), "--cell", str(CELL_YAML), "-o", str(tmp_path / "o"),
                  "--tasks-only", "--process", str(bad))
    assert r.returncode == 2 and "p.yaml: speed.base_m_s: expected a number" in r.stderr


def test_interlacing_regions_and_point(tmp_path):
    r = ductpaint("interlacing", "--json", "--figure", str(tmp_path / "f.png"))
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert len(res["regions"]) == 4 and 0.29 <= res["paper"]["d"] <= 0.31
    # the planner's default pair leaves a film evener than the paper's least-variance pair
    assert res["planner"]["max_deviation"] < 0.6 * res["paper"]["max_deviation"]
    assert res["planner"]["c"] == pytest.approx((1 - res["planner"]["d"]) / 2)
    assert (tmp_path / "f.png").stat().st_size > 10_000
    r = ductpaint("interlacing", "--c", "0.1715", "--d", "0.3", "--json")
    res = json.loads(r.stdout)
    assert 0.0007 <= res["v"] <= 0.0009 and res["in_region"] is not None


@pytest.mark.parametrize(("args", "match"), [
    (("--c", "0.2"), "give both --c and --d"),
    (("--c", "0.9", "--d", "0.3"), "outside [0, 1 - d]"),
    (("--c", "x", "--d", "0.3"), "invalid float value"),
])
def test_interlacing_bad_arguments(args, match):
    r = ductpaint("interlacing", *args)
    assert r.returncode == 2 and match in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_a_flux_the_gun_cannot_give_is_refused(tmp_path):
    proc = tmp_path / "p.yaml"
    proc.write_text("spray:\n  flux_l_min: 4.5\n")
    r = ductpaint("plan", "--duct", str(DUCT_YAML), "--cell", str(CELL_YAML), "-o", str(tmp_path / "o"),
                  "--tasks-only", "--process", str(proc))
    assert r.returncode == 2 and "spray.flux_l_min: 4.5 L/min is outside the gun's range" in r.stderr
    assert not (tmp_path / "o").exists()


def test_rings_whose_own_film_leaves_the_tolerance_are_refused_in_one_line_with_no_joint_plan(tmp_path):
    # a process file's overlap far too small for even paint: the task plan and its figures are written (to see
    # why), the joint plan is not
    proc = tmp_path / "p.yaml"
    proc.write_text("interlacing:\n  overlap_d: 0.05\n  interlacing_c: 0.3\nrings:\n  samples_per_ring: 60\n")
    out = tmp_path / "o"
    r = ductpaint("plan", "--duct", str(DUCT_YAML), "--cell", str(CELL_YAML), "-o", str(out), "--process", str(proc))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "the task plan's own film" in r.stderr, r.stderr
    assert (out / "coating.png").exists() and not (out / "manifest.yaml").exists()
