"""Duct documents for Planner I's tests: the reference duct file and a straight circular duct."""

from __future__ import annotations

import copy
from pathlib import Path

import yaml

from ductpaint.plans.duct import parse_duct

ROOT = Path(__file__).resolve().parents[2]
DUCT_YAML = ROOT / "config" / "duct-s.yaml"
PROCESS_YAML = ROOT / "config" / "process.yaml"


def reference_doc() -> dict:
    return yaml.safe_load(DUCT_YAML.read_text())


def straight_doc(radius: float = 0.4, length: float = 2.0) -> dict:
    """A straight duct of constant circular section (the outlet 'quadrangle' is a square of full fillets)."""
    doc = copy.deepcopy(reference_doc())
    doc["name"] = "straight"
    doc["centreline"] = {"inlet_straight_m": 0.0, "bend_length_m": length, "outlet_straight_m": 0.0,
                         "offset_m": 0.0}
    doc["inlet"]["diameter_m"] = 2 * radius
    doc["outlet"]["corners_m"] = [[radius, -radius], [radius, radius], [-radius, radius], [-radius, -radius]]
    doc["outlet"]["corner_radii_m"] = [radius] * 4
    doc["morph"] = {"start_m": 0.0, "end_m": length}
    return doc


def straight(radius: float = 0.4, length: float = 2.0):
    return parse_duct(straight_doc(radius, length), "straight.yaml")


def member(name: str) -> Path:
    """A named member of the duct family (ductpaint.plans.family.NAMED): a file of the repository, like the reference."""
    return ROOT / "config" / "family" / f"{name}.yaml"
