"""Validated reading of YAML configuration files, with the file and the key path in every error.

One reader for every configuration file of the project (cell, duct, process): unknown keys, missing keys,
wrong types and values out of range are refused with ``<file>: <key path>: <reason>``. The error family is
the subclass's ``error`` (``ConfigError`` here; the planner reads its files with ``PlanError``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import yaml

from cell.errors import ConfigError


def kind_of(v: Any) -> str:
    """How a value reads in an error message."""
    if v is None:
        return "nothing"
    if isinstance(v, bool):
        return f"a boolean ({v})"
    if isinstance(v, (int, float)):
        return f"a number ({v})"
    if isinstance(v, str):
        return f"a string ({v!r})"
    if isinstance(v, list):
        return "a list"
    if isinstance(v, dict):
        return "a mapping"
    return type(v).__name__


def read_text(path: str | Path, error: type[Exception] = ConfigError, what: str = "the file") -> str:
    """The UTF-8 text of a file; an unreadable one raises ``error`` naming the file (``what`` it is)."""
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"{path}: cannot read {what}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise error(f"{path}: {what} is not UTF-8 text") from None


def read_yaml(path: str | Path, error: type[Exception] = ConfigError) -> Any:
    """Parse a YAML file; an unreadable or malformed file raises ``error`` with the line and column."""
    path = Path(path)
    text = read_text(path, error)
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        raise error(f"{path}: {where}not valid YAML ({getattr(exc, 'problem', exc)})") from None


class Reader:
    """Walks a parsed YAML mapping, recording the key path for error messages."""

    error: type[Exception] = ConfigError

    def __init__(self, file: str, data: Any, path: str = "") -> None:
        self.file = file
        self.data = data
        self.path = path

    def fail(self, reason: str, key: str | int | None = None) -> Exception:
        where = self._key(key) if key is not None else (self.path or "(top level)")
        return self.error(f"{self.file}: {where}: {reason}")

    def _key(self, key: str | int) -> str:
        if isinstance(key, int):
            return f"{self.path}[{key}]"
        return f"{self.path}.{key}" if self.path else key

    def mapping(self, allowed: set[str], required: set[str]) -> None:
        if not isinstance(self.data, dict):
            raise self.fail(f"expected a mapping, got {kind_of(self.data)}")
        for k in self.data:
            if not isinstance(k, str):
                raise self.fail(f"keys must be strings, got {k!r}")
            if k not in allowed:
                raise self.fail(f"unknown key (allowed: {', '.join(sorted(allowed))})", k)
        for k in sorted(required):
            if k not in self.data:
                raise self.fail("missing key", k)

    def sub(self, key: str | int) -> Reader:
        return type(self)(self.file, self.data[key], self._key(key))

    def sub_or_empty(self, key: str) -> Reader:
        """The mapping under ``key``, or an empty one (every key at its default) where it is absent."""
        return self.sub(key) if key in self.data else type(self)(self.file, {}, self._key(key))

    def has(self, key: str) -> bool:
        return key in self.data

    def str(self, key: str, default: str | None = None, choices: tuple[str, ...] | None = None) -> str:
        v = self.data.get(key, default)
        if not isinstance(v, str) or not v:
            raise self.fail(f"expected a non-empty string, got {kind_of(v)}", key)
        if choices is not None and v not in choices:
            raise self.fail(f"must be one of {', '.join(choices)}, got {v!r}", key)
        return v

    def num(self, key: str, default: float | None = None, lo: float | None = None, hi: float | None = None,
            lo_open: bool = False) -> float:
        return check_num(self, key, self.data.get(key, default), lo, hi, lo_open)

    def int(self, key: str, default: int | None = None, lo: int | None = None, hi: int | None = None) -> int:
        v = self.data.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(f"expected an integer, got {kind_of(v)}", key)
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise self.fail(f"must be in [{lo}, {hi}], got {v}", key)
        return v

    def bool(self, key: str, default: bool | None = None) -> bool:
        v = self.data.get(key, default)
        if not isinstance(v, bool):
            raise self.fail(f"expected true or false, got {kind_of(v)}", key)
        return v

    def str_list(self, key: str, default: list[str] | None = None) -> tuple[str, ...]:
        v = self.data.get(key, default)
        if not isinstance(v, list) or not all(isinstance(x, str) and x for x in v):
            raise self.fail(f"expected a list of strings, got {kind_of(v)}", key)
        return tuple(v)

    def num_list(self, key: str, length: int | None = None, default: list | None = None,
                 lo: float | None = None, lo_open: bool = False, min_length: int = 1) -> list[float]:
        v = self.data.get(key, default)
        if not isinstance(v, list):
            raise self.fail(f"expected a list of numbers, got {kind_of(v)}", key)
        if length is not None and len(v) != length:
            raise self.fail(f"expected {length} numbers, got {len(v)}", key)
        if len(v) < min_length:
            raise self.fail(f"expected at least {min_length} numbers, got {len(v)}", key)
        sub = type(self)(self.file, v, self._key(key))
        return [check_num(sub, i, x, lo, None, lo_open) for i, x in enumerate(v)]

    def path_or_none(self, key: str, base: Path) -> Path | None:
        """A file path, relative ones resolved against ``base`` (the folder of the file being read)."""
        v = self.data.get(key)
        if v is None:
            return None
        if not isinstance(v, str) or not v:
            raise self.fail(f"expected a file path, got {kind_of(v)}", key)
        p = Path(v)
        return p if p.is_absolute() else (base / p)


def check_num(r: Reader, key: str | int, v: Any, lo: float | None, hi: float | None, lo_open: bool) -> float:
    """A finite number within [lo, hi] (``lo_open``: strictly above lo), else ``r``'s error naming ``key``."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise r.fail(f"expected a number, got {kind_of(v)}", key)
    v = float(v)
    if not math.isfinite(v):
        raise r.fail(f"must be finite, got {v}", key)
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise r.fail(f"must be {'>' if lo_open else '>='} {lo:g}, got {v:g}", key)
    if hi is not None and v > hi:
        raise r.fail(f"must be <= {hi:g}, got {v:g}", key)
    return v
