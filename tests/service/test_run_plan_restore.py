"""``run --plan P`` when an interrupted job is restored instead: a bad P is refused in one line before anything
boots; a good P is not loaded, and the service says which plan it runs and why."""

from __future__ import annotations

import hashlib
import subprocess
import time

import pytest
from svc_harness import PY, Cell, ServiceProcess, env

from ductpaint.plans.planfile import MANIFEST
from ductpaint.service.runrecord import Journal


@pytest.fixture
def interrupted(tmp_path):
    """A cell whose run folder holds a service job that never ended (its journal has no end record)."""
    cell = Cell(tmp_path)
    folder = cell.folder / "runs" / "20260101T000000-short"
    folder.mkdir(parents=True)
    Journal(folder, {"service": True, "plan": "short", "plan_dir": str(cell.plan),
                     "plan_sha256": hashlib.sha256((cell.plan / MANIFEST).read_bytes()).hexdigest()})
    (folder / "state.jsonl").write_text("")
    return cell


def test_a_bad_plan_is_refused_even_when_a_job_would_be_restored(interrupted, tmp_path):
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / MANIFEST).write_text("format: ductpaint-plan\nversion: 1\n")
    p = subprocess.run([PY, "-m", "ductpaint.cli", "run", "--cell", str(interrupted.cell_file), "--sim", "--plan",
                        str(bad)], capture_output=True, text=True, timeout=120, env=env(), cwd=interrupted.folder)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and str(bad) in p.stderr, p.stderr
    assert "Traceback" not in p.stderr


def test_a_good_plan_is_not_loaded_over_a_restored_job_and_the_service_says_so(interrupted, tmp_path):
    svc = ServiceProcess(interrupted, extra=("--plan", str(interrupted.plan)))
    try:
        deadline = time.monotonic() + 120
        while "not loaded: the interrupted job" not in svc.output():
            assert svc.proc.poll() is None and time.monotonic() < deadline, svc.output()
            time.sleep(0.1)
        line = next(x for x in svc.output().splitlines() if "not loaded" in x)
        assert f"--plan {interrupted.plan} not loaded" in line and "20260101T000000-short" in line
    finally:
        svc.close()
