"""Reading the planner's files (duct, process, task plan, plan manifest): the project's reader with
:class:`PlanError`.

The same checks as the cell configuration (``ductpaint.cell.yamlread``): unknown keys, missing keys, wrong types and
values out of range, each naming the file, the key and the reason; files that cannot be read, are not
regular files, are too large, too deep or not YAML are refused in one line naming the file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ductpaint.cell import yamlread
from ductpaint.cell.yamlread import MAX_BYTES, check_num, kind_of, many
from ductpaint.plans.errors import PlanError

__all__ = ["Reader", "check_num", "kind_of", "many", "read_bytes", "read_yaml"]


class Reader(yamlread.Reader):
    error = PlanError


def read_yaml(path: str | Path, max_bytes: int = MAX_BYTES) -> Any:
    """Read and parse a YAML file; any fault raises :class:`PlanError` in one line naming the file."""
    return yamlread.read_yaml(path, PlanError, max_bytes)


def read_bytes(path: str | Path, what: str = "the file", max_bytes: int = MAX_BYTES) -> bytes:
    """The bytes of a regular file; any fault raises :class:`PlanError` in one line naming the file."""
    return yamlread.read_bytes(path, PlanError, what, max_bytes)
