"""Shared fixtures: the reference cell configuration and a small synthetic plan."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

from ductpaint.cell import load_cell

# CI (.ci/run) runs the property tests derandomised: the same examples every run, so a run's verdict is the
# code's, not the draw's; elsewhere they explore new examples every run (and print a failure's reproduction blob)
settings.register_profile("ci", derandomize=True, print_blob=True)
settings.register_profile("explore", print_blob=True)
settings.load_profile(os.environ.get("DUCTPAINT_HYPOTHESIS", "explore"))

ROOT = Path(__file__).resolve().parents[1]
CELL_YAML = ROOT / "config" / "cell.yaml"


@pytest.fixture(scope="session")
def cell():
    return load_cell(CELL_YAML)


@pytest.fixture(scope="session")
def cell_yaml_text() -> str:
    return CELL_YAML.read_text()
