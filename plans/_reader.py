"""Reading the planner's YAML files (duct, process): the project's reader with :class:`PlanError`.

The same checks as the cell configuration (``cell.yamlread``): unknown keys, missing keys, wrong types and
values out of range, each naming the file, the key and the reason.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cell import yamlread
from cell.yamlread import check_num, kind_of
from plans.errors import PlanError

__all__ = ["Reader", "check_num", "kind_of", "read_yaml"]


class Reader(yamlread.Reader):
    error = PlanError


def read_yaml(path: str | Path) -> Any:
    """Parse a YAML file; unreadable or malformed files raise :class:`PlanError` with the line."""
    return yamlread.read_yaml(path, PlanError)
