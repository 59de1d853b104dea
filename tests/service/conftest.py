"""Fixtures of the service tests (the harness is in svc_harness.py)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import pytest

# the harness is a sibling module: importable in every import mode, installed package or not
sys.path.insert(0, str(Path(__file__).resolve().parent))

from svc_harness import Cell, NotifySocket, ServiceProcess, Watcher


@pytest.fixture
def cell_dir(tmp_path):
    return Cell(tmp_path)


@pytest.fixture
def start_service():
    made: list[Any] = []

    def start(cell: Cell, notify: NotifySocket | None = None, watch: bool = True, extra: tuple[str, ...] = ()):
        svc = ServiceProcess(cell, notify, extra)
        made.append(svc)
        w = None
        if watch:
            w = Watcher(cell)
            made.append(w)
            try:
                w.wait(lambda w: w.states, 60, "the first state")
            except AssertionError:
                raise AssertionError(f"the service did not come up:\n{svc.output()[-3000:]}") from None
        return svc, w

    yield start
    for m in reversed(made):
        m.close()


@pytest.fixture(scope="session")
def tiny_plan(tmp_path_factory):
    """A plan made by ``ductpaint plan`` (so it records its duct, process and arm): a straight duct Ø 0.6 m ×
    0.35 m, 6 rings, about 115 s of plan (some 15 s to plan)."""
    import json
    import subprocess

    import yaml
    from svc_harness import PY, ROOT, env

    from tests.plans.p1_ducts import straight_doc

    d = tmp_path_factory.mktemp("tiny-plan")
    (d / "tiny.yaml").write_text(yaml.safe_dump(straight_doc(0.3, 0.35)))
    (d / "process.yaml").write_text(yaml.safe_dump({"rings": {"samples_per_ring": 120},
                                                    "coating": {"edge_band_m": 0.05}}))
    p = subprocess.run([PY, "-m", "ductpaint.cli", "plan", "--duct", str(d / "tiny.yaml"), "--process",
                        str(d / "process.yaml"), "--cell", "config/cell.yaml", "-o", str(d / "plan"), "--json"],
                       capture_output=True, text=True, timeout=600, env=env(), cwd=ROOT)
    assert p.returncode == 0, p.stderr
    json.loads(p.stdout)
    return d / "plan"
