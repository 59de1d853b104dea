"""Shared fixtures: the reference cell configuration and a small synthetic plan."""

from __future__ import annotations

from pathlib import Path

import pytest

from ductpaint.cell import load_cell

ROOT = Path(__file__).resolve().parents[1]
CELL_YAML = ROOT / "config" / "cell.yaml"


@pytest.fixture(scope="session")
def cell():
    return load_cell(CELL_YAML)


@pytest.fixture(scope="session")
def cell_yaml_text() -> str:
    return CELL_YAML.read_text()
