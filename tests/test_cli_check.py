"""``ductpaint check`` as a user runs it: a subprocess, exit codes, stdout JSON, one-line errors on stderr."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from plans.planwrite import arrays_path, save_plan
from plans.synthetic import synthetic_plan

ROOT = Path(__file__).resolve().parents[1]
CELL_YAML = ROOT / "config" / "cell.yaml"


def ductpaint(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    """Run the installed console script where there is one (CI), else the checkout's module."""
    script = Path(sys.executable).with_name("ductpaint")
    env = dict(os.environ)
    if script.exists():
        cmd = [str(script)]
    else:
        cmd = [sys.executable, "-m", "streamer"]
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    return subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT)


@pytest.fixture(scope="module")
def plan_dir(tmp_path_factory, cell) -> Path:
    return save_plan(synthetic_plan(cell, duration_s=20.0, rate_hz=50.0, rings=2),
                     tmp_path_factory.mktemp("plan") / "synthetic")


def test_check_cell_alone(cell):
    r = ductpaint("check", "--cell", str(CELL_YAML), "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["ok"] is True and out["cell"]["cell"] == "cell1"
    assert len(out["cell"]["joints"]) == 10


def test_check_plan_summary(plan_dir):
    r = ductpaint("check", str(plan_dir), "--cell", str(CELL_YAML), "--json")
    assert r.returncode == 0, r.stderr
    p = json.loads(r.stdout)["plan"]
    assert p["rings"] == 2
    assert p["duration_s"] == pytest.approx(20.0)
    assert p["gun_on_s"] > 0 and p["paint_l"] > 0
    assert all(j["peak_velocity"] <= j["velocity_max"] for j in p["joints"])


def test_check_plan_human_output(plan_dir):
    r = ductpaint("check", str(plan_dir), "--cell", str(CELL_YAML))
    assert r.returncode == 0, r.stderr
    assert "2 rings" in r.stdout and "valid" in r.stdout


def test_corrupted_plan_is_refused_in_one_line(tmp_path, plan_dir):
    bad = tmp_path / "bad"
    bad.mkdir()
    for f in plan_dir.iterdir():
        (bad / f.name).write_bytes(f.read_bytes())
    data = arrays_path(bad).read_bytes()
    arrays_path(bad).write_bytes(data[: len(data) // 2])
    r = ductpaint("check", str(bad), "--cell", str(CELL_YAML), "--json")
    assert r.returncode == 2
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "checksum mismatch" in lines[0], r.stderr
    assert "Traceback" not in r.stderr


def test_bad_cell_names_the_key(tmp_path):
    text = CELL_YAML.read_text().replace("period_s: 0.004", "period_s: fast")
    bad = tmp_path / "cell.yaml"
    bad.write_text(text)
    r = ductpaint("check", "--cell", str(bad))
    assert r.returncode == 2
    assert r.stderr.strip() == f"ductpaint: {bad}: period_s: expected a number, got a string ('fast')"


def test_plan_for_another_cell_is_refused(tmp_path, plan_dir):
    text = CELL_YAML.read_text().replace("velocity_max: 1.2", "velocity_max: 0.2")
    small = tmp_path / "cell.yaml"
    small.write_text(text)
    r = ductpaint("check", str(plan_dir), "--cell", str(small))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 7  # one line per revolute joint whose assumed limit is looser than the cell's
    assert all("the plan assumed velocity_max = 1.2 rad, the cell allows 0.2" in ln for ln in lines)


@pytest.mark.parametrize("args", [["check"], ["chekc"], ["check", "--cell"], []])
def test_usage_errors_exit_2_without_traceback(args):
    r = ductpaint(*args)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
