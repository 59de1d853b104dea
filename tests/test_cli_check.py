"""``ductpaint check`` as a user runs it: a subprocess, exit codes, stdout JSON, one-line errors on stderr."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from ductpaint.cli.credentials import TEMPLATE
from ductpaint.plans.planwrite import arrays_path, save_plan
from ductpaint.plans.synthetic import synthetic_plan

ROOT = Path(__file__).resolve().parents[1]
CELL_YAML = ROOT / "config" / "cell.yaml"


def ductpaint(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    """Run the installed console script where there is one (CI), else the checkout's module."""
    script = Path(sys.executable).with_name("ductpaint")
    env = dict(os.environ)
    if script.exists():
        cmd = [str(script)]
    else:
        cmd = [sys.executable, "-m", "ductpaint.cli"]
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
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "checksum mismatch" in lines[0], r.stderr
    assert "Traceback" not in r.stderr
    out = json.loads(r.stdout)  # --json: the refusal as one object too
    assert out["ok"] is False and lines[0] == f"ductpaint: {out['error']}" and out["problems"] == [out["error"]]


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
    r = ductpaint("check", str(plan_dir), "--cell", str(small), "--json")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].endswith(" (and 6 more)"), r.stderr
    problems = json.loads(r.stdout)["problems"]
    assert len(problems) == 7  # one per revolute joint whose assumed limit is looser than the cell's
    assert all("the plan assumed velocity_max = 1.2 rad, the cell allows 0.2" in p for p in problems)


def test_debug_shows_the_traceback(tmp_path):
    bad = tmp_path / "cell.yaml"
    bad.write_text("name: [")
    for args in (["--debug", "check", "--cell", str(bad)], ["check", "--cell", str(bad), "--debug"]):
        r = ductpaint(*args)
        assert r.returncode == 2 and "Traceback" in r.stderr, r.stderr
        assert r.stderr.strip().splitlines()[-1].startswith(f"ductpaint: {bad}:2:1: not valid YAML"), r.stderr


@pytest.mark.parametrize("args", [["check"], ["chekc"], ["check", "--cell"], []])
def test_usage_errors_exit_2_without_traceback(args):
    r = ductpaint(*args)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def _cell_with(tmp_path: Path, *edits: tuple[str, str]) -> Path:
    text = CELL_YAML.read_text().replace("run_dir: ../runs", f"run_dir: {ROOT / 'runs'}")
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    p = tmp_path / "cell.yaml"
    p.write_text(text)
    return p


def test_check_cell_checks_what_run_needs(tmp_path):
    """Device files present and parsed, a bus interface python-can knows, a Zenoh config file Zenoh reads:
    a cell that run would refuse is refused by check, every fault listed."""
    (tmp_path / "text.eds").write_text("root:x:0:0:root:/root:/bin/bash\n")
    (tmp_path / "z.json5").write_text("{ bogus")
    cell = _cell_with(tmp_path, ("  - name: j1\n", "  - name: j1\n    eds: missing.eds\n"),
                      ("  - name: j2\n", "  - name: j2\n    eds: text.eds\n"),
                      ("interface: socketcan", "interface: bogus"),
                      ("prefix: ductpaint/cell1", "prefix: ductpaint/cell1\n  config_file: z.json5"))
    r = ductpaint("check", "--cell", str(cell), "--json")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].endswith("(and 3 more)"), r.stderr
    problems = json.loads(r.stdout)["problems"]
    assert [p.split(": ")[1] for p in problems] == ["joints[0].eds", "joints[1].eds", "bus.interface",
                                                    "zenoh.config_file"], problems
    assert "missing.eds: cannot read the device file" in problems[0]
    assert "python-can knows no interface 'bogus'" in problems[2]
    assert "Zenoh cannot read it" in problems[3] and "\n" not in problems[3]


def test_check_cell_refuses_a_device_file_without_the_objects_the_boot_maps(tmp_path):
    gun_eds = ROOT / "drivers" / "eds" / "ductpaint_gun.eds"
    cell = _cell_with(tmp_path, ("  - name: j3\n", f"  - name: j3\n    eds: {gun_eds}\n"))
    r = ductpaint("check", "--cell", str(cell))
    assert r.returncode == 2
    assert r.stderr.strip() == (f"ductpaint: {cell}: joints[2].eds: {gun_eds} lacks 0x6040, 0x6041, 0x6064, "
                                "0x607A: not a device file for this drive"), r.stderr


def test_check_cell_does_not_wait_on_a_fifo(tmp_path):
    os.mkfifo(tmp_path / "fifo.eds")
    cell = _cell_with(tmp_path, ("  - name: j1\n", "  - name: j1\n    eds: fifo.eds\n"))
    r = ductpaint("check", "--cell", str(cell))
    assert r.returncode == 2
    assert r.stderr.strip().endswith("fifo.eds: the device file is not a regular file (a pipe, socket or device)")


def test_check_cell_reads_a_good_zenoh_config_file(tmp_path):
    cell = _cell_with(tmp_path, ("prefix: ductpaint/cell1",
                                 f"prefix: ductpaint/cell1\n  config_file: {TEMPLATE}"))
    r = ductpaint("check", "--cell", str(cell), "--json")
    assert r.returncode == 0, r.stderr


@pytest.mark.parametrize(("edit", "reason"), [
    (lambda m: m.update(segments=[]), "segments: expected at least 1 item, got 0"),
    (lambda m: m["joints"][0].update(unit="mm"),
     "joints[0].unit: a prismatic joint is in m, got a string ('mm'): plans are in SI units (m, rad)"),
])
def test_check_refuses_a_plan_that_paints_nothing_or_is_in_other_units(tmp_path, plan_dir, edit, reason):
    """Both passed check once (and demo ran the empty plan for 26 s with the gun spraying)."""
    bad = tmp_path / "bad"
    bad.mkdir()
    for f in plan_dir.iterdir():
        (bad / f.name).write_bytes(f.read_bytes())
    m = yaml.safe_load((bad / "manifest.yaml").read_text())
    edit(m)
    (bad / "manifest.yaml").write_text(yaml.safe_dump(m, sort_keys=False))
    r = ductpaint("check", str(bad), "--cell", str(CELL_YAML))
    assert r.returncode == 2
    assert r.stderr.strip() == f"ductpaint: {bad / 'manifest.yaml'}: {reason}", r.stderr
