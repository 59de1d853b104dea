"""The one reader of every input file: bounded, one-line errors naming the file, the key path and the reason.

Every file the project reads (cell, duct, process, task plan, plan manifest and arrays, demo scripts) goes
through here:

- :func:`read_bytes` / :func:`read_text` open the file without blocking (a FIFO or a device is refused, not
  waited on), refuse folders, non-regular and oversized files, and turn every OS error (no such file, name
  too long, permission, ...) into the caller's error family naming the file.
- :func:`parse_yaml` folds the YAML parser's several-line messages into one (``file:line:column: ...``),
  and refuses documents nested deeper than :data:`MAX_DEPTH` or expanding (through aliases) to more than
  :data:`MAX_NODES` values, before any validator walks them.
- :class:`Reader` walks the parsed document: unknown keys (with a "did you mean"), missing keys, wrong types
  and numbers that are not finite or outside their range are refused with ``<file>: <key path>: <reason>``.
  A number declared without a range is still held to ``|v| <= MAGNITUDE_MAX``.

Several faults found at once make one error, its message the first fault plus "(and N more)";
:func:`problems_of` gives them all (``--json`` lists them). The error family is the reader's ``error``
(``ConfigError`` here; the planner reads with ``PlanError``, the script loader with ``StreamerError``).
"""

from __future__ import annotations

import errno
import math
import os
import stat
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from ductpaint.cell.errors import ConfigError

MAX_BYTES = 1 << 20  # a configuration file or a script (the plan manifest and arrays pass their own limits)
MAX_DEPTH = 32  # nesting of mappings and lists in any document
MAX_NODES = 2_000_000  # values in a document, aliases expanded (a long plan's manifest has ~100 000)
MAGNITUDE_MAX = 1e9  # no number in these files is larger, whatever its unit (counts per metre included)
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml where built: fast, and its own depth limit


def many(error: type[Exception], problems: Sequence[str]) -> Exception:
    """One error for several faults: its message is the first plus "(and N more)", ``.problems`` all."""
    first = problems[0] if len(problems) == 1 else f"{problems[0]} (and {len(problems) - 1} more)"
    exc = error(first)
    exc.problems = list(problems)  # type: ignore[attr-defined]
    return exc


def problems_of(exc: BaseException) -> list[str]:
    """Every fault an error stands for (one, unless made by :func:`many`)."""
    return list(getattr(exc, "problems", None) or [str(exc)])


def kind_of(v: Any) -> str:
    """How a value reads in an error message."""
    if v is None:
        return "nothing"
    if isinstance(v, bool):
        return f"a boolean ({v})"
    if isinstance(v, float):
        return f"a number ({v:.6g})"
    if isinstance(v, int):
        return f"a number ({_int_text(v)})"
    if isinstance(v, str):
        return f"a string ({v[:40]!r})" if len(v) <= 40 else f"a string ({v[:40]!r}…)"
    if isinstance(v, list):
        return "a list"
    if isinstance(v, dict):
        return "a mapping"
    return type(v).__name__


def _int_text(v: int) -> str:
    """An integer as a message shows it (one of thousands of digits by its size: str() refuses those)."""
    return str(v) if abs(v) < 10**15 else f"an integer of about {int(v.bit_length() * 0.30103) + 1} digits"


def short_path(path: str | Path) -> str:
    """A path as an error names it (a 3 000-character one shortened, so the line stays readable)."""
    s = str(path)
    return s if len(s) <= 200 else f"{s[:80]}…{s[-80:]} ({len(s)} characters)"


def os_reason(exc: OSError) -> str:
    """An OS error in words (``ENAMETOOLONG`` reads better than its errno)."""
    if exc.errno == errno.ENAMETOOLONG:
        return "the path is too long"
    return exc.strerror or str(exc)


def read_bytes(path: str | Path, error: type[Exception] = ConfigError, what: str = "the file",
               max_bytes: int = MAX_BYTES) -> bytes:
    """The bytes of a regular file of at most ``max_bytes``; anything else raises ``error`` naming the file."""
    path = Path(path)
    try:
        # O_NONBLOCK: opening a FIFO for reading would wait for a writer; with it, fstat says what it is
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        if exc.errno == errno.EISDIR:
            raise error(f"{short_path(path)}: {what} is a folder, not a file") from None
        raise error(f"{short_path(path)}: cannot read {what}: {os_reason(exc)}") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise error(f"{short_path(path)}: {what} is a folder, not a file")
        if not stat.S_ISREG(st.st_mode):
            raise error(f"{short_path(path)}: {what} is not a regular file (a pipe, socket or device)")
        if st.st_size > max_bytes:
            raise error(f"{short_path(path)}: {what} is {st.st_size} bytes, more than the {max_bytes} this reads")
        chunks, size = [], 0
        while chunk := os.read(fd, 1 << 20):
            chunks.append(chunk)
            size += len(chunk)
            if size > max_bytes:  # grew while being read
                raise error(f"{short_path(path)}: {what} is more than the {max_bytes} bytes this reads")
        return b"".join(chunks)
    except OSError as exc:
        raise error(f"{short_path(path)}: cannot read {what}: {os_reason(exc)}") from None
    finally:
        os.close(fd)


def read_text(path: str | Path, error: type[Exception] = ConfigError, what: str = "the file",
              max_bytes: int = MAX_BYTES) -> str:
    """The UTF-8 text of a file (see :func:`read_bytes`); other bytes raise ``error`` naming the file."""
    data = read_bytes(path, error, what, max_bytes)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{short_path(path)}: {what} is not UTF-8 text (byte {exc.start})") from None


def parse_yaml(text: str, where: str, error: type[Exception] = ConfigError) -> Any:
    """Parse YAML text; a malformed, too deep or too large document raises ``error`` in one line."""
    try:
        data = yaml.load(text, Loader=_LOADER)  # a safe loader (CSafeLoader or SafeLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        at = f"{where}:{mark.line + 1}:{mark.column + 1}" if mark else where
        reason = " ".join(str(exc.problem or exc.context or "malformed").split())
        if exc.context and exc.problem:
            reason = f"{' '.join(exc.context.split())}: {reason}"
        raise error(f"{at}: not valid YAML: {reason}") from None
    except yaml.reader.ReaderError as exc:  # a character YAML does not allow (a control character, say)
        line = text.count("\n", 0, exc.position) + 1
        column = exc.position - (text.rfind("\n", 0, exc.position) + 1) + 1
        ch = exc.character if isinstance(exc.character, int) else ord(exc.character)
        raise error(f"{where}:{line}:{column}: not valid YAML: {exc.reason} (character #x{ch:04x})") from None
    except yaml.YAMLError as exc:
        raise error(f"{where}: not valid YAML: {' '.join(str(exc).split())}") from None
    except (ValueError, OverflowError) as exc:  # a value its tag cannot hold: 2020-13-45, a 5 000-digit integer
        raise error(f"{where}: not valid YAML: a value that cannot be read ({' '.join(str(exc).split())})") from None
    except RecursionError:  # the pure-Python loader composes nested collections recursively
        raise error(f"{where}: nested more than {MAX_DEPTH} levels deep") from None
    check_shape(data, where, error)
    return data


def check_shape(data: Any, where: str, error: type[Exception] = ConfigError) -> None:
    """Refuse a document nested deeper than MAX_DEPTH or with more than MAX_NODES values (aliases expanded,
    so a self-referring or exponentially aliased document is refused too). Iterative: no recursion."""
    stack: list[tuple[Any, int]] = [(data, 0)]
    nodes = 0
    while stack:
        v, depth = stack.pop()
        nodes += 1
        if nodes > MAX_NODES:
            raise error(f"{where}: more than {MAX_NODES} values (aliases expanded)")
        if isinstance(v, (dict, list)):
            if depth >= MAX_DEPTH:
                raise error(f"{where}: nested more than {MAX_DEPTH} levels deep")
            items = v.values() if isinstance(v, dict) else v
            stack.extend((x, depth + 1) for x in items)


def read_yaml(path: str | Path, error: type[Exception] = ConfigError, max_bytes: int = MAX_BYTES) -> Any:
    """Read and parse a YAML file (:func:`read_text`, :func:`parse_yaml`); every fault one line."""
    return parse_yaml(read_text(path, error, max_bytes=max_bytes), short_path(path), error)


class Reader:
    """Walks a parsed YAML mapping, recording the key path for error messages.

    Declaring a field is one call: ``r.num("standoff_m", 0.16, lo=0.02, hi=0.5)``, ``r.int(...)``,
    ``r.str(..., choices=...)``, ``r.bool(...)``, ``r.str_list(...)``, ``r.num_list(...)``,
    ``r.path_or_none(...)``; a section is ``r.sub("key")`` (or ``r.sub_or_empty``) and its keys are declared
    with ``r.mapping(allowed, required)``. See docs/internals.md.
    """

    error: type[Exception] = ConfigError

    def __init__(self, file: str, data: Any, path: str = "") -> None:
        self.file = file
        self.data = data
        self.path = path

    def fail(self, reason: str, key: str | int | None = None) -> Exception:
        return self.error(self.message(reason, key))

    def message(self, reason: str, key: str | int | None = None) -> str:
        where = self._key(key) if key is not None else (self.path or "(top level)")
        return f"{self.file}: {where}: {reason}"

    def _key(self, key: str | int) -> str:
        if isinstance(key, int):
            return f"{self.path}[{key}]"
        return f"{self.path}.{key}" if self.path else key

    def mapping(self, allowed: set[str], required: set[str]) -> None:
        """The data is a mapping with only ``allowed`` keys and every ``required`` one (all faults at once)."""
        if not isinstance(self.data, dict):
            raise self.fail(f"expected a mapping, got {kind_of(self.data)}")
        problems = []
        for k in self.data:
            if not isinstance(k, str):
                problems.append(self.message(f"keys must be strings, got {kind_of(k)}"))
            elif k not in allowed:
                import difflib  # only for a refusal: keeps it off the start-up of every command

                close = difflib.get_close_matches(k, sorted(allowed), n=1)
                hint = f"did you mean {close[0]!r}?" if close else f"allowed: {', '.join(sorted(allowed))}"
                problems.append(self.message(f"unknown key ({hint})", k))
        problems += [self.message("missing key", k) for k in sorted(required) if k not in self.data]
        if problems:
            raise many(self.error, problems)

    def sub(self, key: str | int) -> Reader:
        if isinstance(key, str) and key not in self.data:
            raise self.fail("missing key", key)
        return type(self)(self.file, self.data[key], self._key(key))

    def sub_or_empty(self, key: str) -> Reader:
        """The mapping under ``key``, or an empty one (every key at its default) where it is absent."""
        return self.sub(key) if key in self.data else type(self)(self.file, {}, self._key(key))

    def items(self, key: str, min_length: int = 0) -> list[Reader]:
        """The list under ``key`` as one reader per item (each expected to be a mapping)."""
        v = self.data.get(key)
        if not isinstance(v, list):
            raise self.fail(f"expected a list, got {kind_of(v)}", key)
        if len(v) < min_length:
            raise self.fail(f"expected at least {min_length} item{'s' * (min_length > 1)}, got {len(v)}", key)
        lst = type(self)(self.file, v, self._key(key))
        out = [lst.sub(i) for i in range(len(v))]
        for it in out:
            if not isinstance(it.data, dict):
                raise it.fail(f"expected a mapping, got {kind_of(it.data)}")
        return out

    def has(self, key: str) -> bool:
        return key in self.data

    def str(self, key: str, default: str | None = None, choices: tuple[str, ...] | None = None,
            max_length: int = 200) -> str:
        v = self.data.get(key, default)
        if not isinstance(v, str) or not v:
            raise self.fail(f"expected a non-empty string, got {kind_of(v)}", key)
        if choices is not None and v not in choices:
            raise self.fail(f"must be one of {', '.join(choices)}, got {v[:40]!r}", key)
        if len(v) > max_length:
            raise self.fail(f"at most {max_length} characters, got {len(v)}", key)
        return v

    def num(self, key: str, default: float | None = None, lo: float | None = None, hi: float | None = None,
            lo_open: bool = False) -> float:
        return check_num(self, key, self.data.get(key, default), lo, hi, lo_open)

    def opt_num(self, key: str, lo: float | None = None, hi: float | None = None,
                lo_open: bool = False) -> float | None:
        """A number, or None where the key is absent or null."""
        return None if self.data.get(key) is None else self.num(key, lo=lo, hi=hi, lo_open=lo_open)

    def int(self, key: str, default: int | None = None, lo: int | None = None, hi: int | None = None) -> int:
        v = self.data.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(f"expected an integer, got {kind_of(v)}", key)
        lo = -int(MAGNITUDE_MAX) if lo is None else lo
        hi = int(MAGNITUDE_MAX) if hi is None else hi
        if not lo <= v <= hi:
            raise self.fail(f"must be in [{lo}, {hi}], got {_int_text(v)}", key)
        return v

    def opt_int(self, key: str, lo: int | None = None, hi: int | None = None) -> int | None:
        """An integer, or None where the key is absent or null."""
        return None if self.data.get(key) is None else self.int(key, lo=lo, hi=hi)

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
                 lo: float | None = None, lo_open: bool = False, min_length: int = 1,
                 hi: float | None = None) -> list[float]:
        v = self.data.get(key, default)
        if not isinstance(v, list):
            raise self.fail(f"expected a list of numbers, got {kind_of(v)}", key)
        if length is not None and len(v) != length:
            raise self.fail(f"expected {length} numbers, got {len(v)}", key)
        if len(v) < min_length:
            raise self.fail(f"expected at least {min_length} numbers, got {len(v)}", key)
        sub = type(self)(self.file, v, self._key(key))
        return [check_num(sub, i, x, lo, hi, lo_open) for i, x in enumerate(v)]

    def plain(self, key: str, default: dict | None = None) -> dict:
        """A free-form mapping (a plan's figures, what made it): any keys and values, but string keys and
        finite numbers throughout, so that it prints as JSON."""
        v = self.data.get(key, default)
        if not isinstance(v, dict):
            raise self.fail(f"expected a mapping, got {kind_of(v)}", key)
        stack: list[tuple[Any, str]] = [(v, self._key(key))]
        while stack:
            x, at = stack.pop()
            if isinstance(x, dict):
                for k, y in x.items():
                    if not isinstance(k, str):
                        raise self.error(f"{self.file}: {at}: keys must be strings, got {kind_of(k)}")
                    stack.append((y, f"{at}.{k}"))
            elif isinstance(x, list):
                stack.extend((y, f"{at}[{i}]") for i, y in enumerate(x))
            elif isinstance(x, float) and not math.isfinite(x):
                raise self.error(f"{self.file}: {at}: must be finite, got {x}")
            elif not isinstance(x, (str, int, float, type(None))):  # bool is an int
                raise self.error(f"{self.file}: {at}: expected plain data, got {kind_of(x)}")
        return v

    def path_or_none(self, key: str, base: Path) -> Path | None:
        """A file path, relative ones resolved against ``base`` (the folder of the file being read)."""
        v = self.data.get(key)
        if v is None:
            return None
        if not isinstance(v, str) or not v or "\0" in v:
            raise self.fail(f"expected a file path, got {kind_of(v)}", key)
        p = Path(v)
        return p if p.is_absolute() else (base / p)


def check_num(r: Reader, key: str | int, v: Any, lo: float | None, hi: float | None, lo_open: bool) -> float:
    """A finite number within [lo, hi] (``lo_open``: strictly above lo), else ``r``'s error naming ``key``.

    Without ``lo`` or ``hi`` the number is still held within ±MAGNITUDE_MAX: no quantity in these files is
    larger, and 1e308 would overflow the geometry built from it."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise r.fail(f"expected a number, got {kind_of(v)}", key)
    try:
        v = float(v)
    except OverflowError:  # an integer beyond any float
        raise r.fail(f"must be within ±{MAGNITUDE_MAX:g}, got {_int_text(v)}", key) from None
    if not math.isfinite(v):
        raise r.fail(f"must be finite, got {v}", key)
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise r.fail(f"must be {'>' if lo_open else '>='} {lo:g}, got {v:g}", key)
    if hi is not None and v > hi:
        raise r.fail(f"must be <= {hi:g}, got {v:g}", key)
    if abs(v) > MAGNITUDE_MAX:
        raise r.fail(f"must be within ±{MAGNITUDE_MAX:g}, got {v:g}", key)
    return v
