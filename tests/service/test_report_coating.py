"""``ductpaint report``: the coating predicted from an executed run (Planner I's simulation of the actual
joint positions through the arm's FK and the valve record), from what ``ductpaint plan`` recorded."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from ductpaint.plans.errors import PlanError
from ductpaint.plans.process import Process, load_process
from ductpaint.plans.provenance import process_data, process_from_data, rebuild
from tests.plans.p1_ducts import straight_doc

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    return env


def _ductpaint(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([PY, "-m", "ductpaint.cli", *args], capture_output=True, text=True, timeout=timeout,
                          env=_env(), cwd=ROOT)


def test_process_parameters_round_trip_as_plain_data(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text(yaml.safe_dump({"rings": {"samples_per_ring": 120}, "coating": {"edge_band_m": 0.05},
                                 "transfer_efficiency": {"curvature_per_m": [0.0, 3.0], "efficiency": [0.6, 0.7]}}))
    p = load_process(f)
    data = process_data(p)
    assert yaml.safe_load(yaml.safe_dump(data)) == data  # plain data: survives the manifest
    assert process_from_data(data) == p
    assert process_from_data(process_data(Process())) == Process()


def test_a_plan_without_the_record_is_refused_with_the_reason():
    with pytest.raises(PlanError, match="does not record the duct and process"):
        rebuild({"planner": "synthetic"})
    with pytest.raises(PlanError, match="not on this machine and the plan carries no copy"):
        rebuild({"duct": {"path": "/nonexistent/duct.yaml"}, "process": {"parameters": {}}})


@pytest.mark.slow
def test_report_of_a_planned_run_predicts_the_coating(tmp_path):
    duct = tmp_path / "tiny.yaml"
    duct.write_text(yaml.safe_dump(straight_doc(0.3, 0.35)))
    proc = tmp_path / "process.yaml"
    proc.write_text(yaml.safe_dump({"rings": {"samples_per_ring": 120}, "coating": {"edge_band_m": 0.05}}))
    plan_dir = tmp_path / "plan"
    p = _ductpaint("plan", "--duct", str(duct), "--process", str(proc), "--cell", "config/cell.yaml",
                   "-o", str(plan_dir), "--json")
    assert p.returncode == 0, p.stderr
    planned = {r["region"]: r for r in json.loads(p.stdout)["coating"]}
    made_by = yaml.safe_load((plan_dir / "manifest.yaml").read_text())["made_by"]
    assert made_by["duct"]["yaml"] == duct.read_text() and len(made_by["duct"]["sha256"]) == 64
    assert made_by["process"]["parameters"]["samples_per_ring"] == 120
    assert made_by["robot"]["urdf"] == "ductpaint_arm.urdf" and made_by["robot"]["behind_m"] == 1.9
    duct.unlink()  # the report must not need the duct file: the plan carries it

    p = _ductpaint("demo", "--plan", str(plan_dir), "--run-dir", str(tmp_path / "runs"), "--no-zenoh", "--json")
    assert p.returncode == 0, p.stderr
    run = Path(json.loads(p.stdout)["run_dir"])
    p = _ductpaint("report", str(run), "--json")
    assert p.returncode == 0, p.stderr
    rep = json.loads(p.stdout)
    assert "coating.png" in [Path(f).name for f in rep["files"]]
    assert (run / "report" / "coating.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    c = rep["figures"]["coating"]
    assert "skipped" not in c, c
    assert c["resolution_s"] == pytest.approx(0.2) and "0.2 s" in c["resolution"]
    rows = {r["region"]: r for r in c["table"]}
    assert set(rows) == {"front_bottom", "front_top", "back", "whole"}
    # both passes run: the whole duct as planned (the ends taper), the painted band near the design
    assert abs(rows["whole"]["mean"] - planned["whole"]["mean"]) < 0.02
    assert c["planned"] == list(planned.values())  # the plan's own prediction, side by side
    painted = c["painted"]
    assert abs(painted["mean"] - 1.0) < 0.03 and painted["in_tolerance_pct"] > 95.0
    assert 0.9 < rows["whole"]["mean"] < 1.05 and rows["whole"]["min"] < rows["whole"]["mean"] < rows["whole"]["max"]
    assert json.loads((run / "report" / "report.json").read_text())["figures"]["coating"]["table"] == c["table"]
