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
