"""Damaged inputs for every loader, and the verdict on how each was handled (shared by tests/fuzz and
bench/bench_fuzz.py).

A *kind* is one input the product reads: ``cell``, ``duct``, ``process``, ``tasks`` (a task-plan folder),
``manifest`` and ``arrays`` (a plan folder's two files) and ``script`` (a demo command script). :func:`damage`
takes a valid input of that kind and a random generator and returns a :class:`Case`: the damaged files, the
damage done, and whether the damage makes the input invalid for certain (``must_refuse``: an unknown key, a
wrong type, a non-finite or absurd number, non-UTF-8 bytes, deep nesting, changed arrays...) or only perhaps
(a truncation, a flipped byte, a dropped key, a zero: the result may still be a valid input).

:func:`verdict` loads a case in this process and classes the outcome:

- ``refused``: the kind's error family, with a one-line message (every listed fault one line too);
- ``accepted``: loaded (wrongly, if the case ``must_refuse``);
- ``multi-line``: refused, but the message spans lines;
- ``traceback``: any other exception (a bug);
- ``hang``: the loader ran past the time limit (SIGALRM; main thread only).
"""

from __future__ import annotations

import copy
import io
import random
import signal
import time
import zipfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[2]
KINDS = ("cell", "duct", "process", "tasks", "manifest", "arrays", "script")
FREE_FORM = ("figures", "made_by")  # sections of the manifests that hold any plain data
HANG_S = 30.0

_SCRIPT_YAML = "- {t: 1, cmd: pause}\n- {t: 2.5, cmd: resume}\n- {t: 4, cmd: speed, percent: 50}\n- {t: 9, cmd: stop}\n"
_SCRIPT_TEXT = "# a run\n1 pause\n2.5 resume\n4 speed 50\n9 stop\n"


@dataclass
class Case:
    kind: str
    files: dict[str, bytes]  # file name (inside the case folder) -> content
    op: str
    must_refuse: bool


@dataclass
class Bases:
    """The valid inputs every case starts from: file name -> bytes, per kind."""

    files: dict[str, dict[str, bytes]]

    @classmethod
    def build(cls, folder: Path) -> Bases:
        """Valid inputs of every kind (the task and joint plans are small ones made here, once)."""
        from ductpaint.cell import load_cell
        from ductpaint.plans.planwrite import save_plan
        from ductpaint.plans.process import Process
        from ductpaint.plans.synthetic import synthetic_plan
        from ductpaint.plans.tasks import plan_tasks, save_tasks
        from tests.plans.p1_ducts import straight

        cell = load_cell(ROOT / "config" / "cell.yaml")
        plan_dir = save_plan(synthetic_plan(cell, duration_s=12.0, rate_hz=10.0, rings=2), folder / "plan")
        tasks_dir = save_tasks(plan_tasks(straight(0.4, 0.6), Process(samples_per_ring=60)), folder / "tasks")
        plan = {p.name: p.read_bytes() for p in plan_dir.iterdir() if p.is_file()}
        return cls({
            "cell": {"cell.yaml": (ROOT / "config" / "cell.yaml").read_bytes()},
            "duct": {"duct.yaml": (ROOT / "config" / "duct-s.yaml").read_bytes()},
            "process": {"process.yaml": (ROOT / "config" / "process.yaml").read_bytes()},
            "tasks": {p.name: p.read_bytes() for p in tasks_dir.iterdir()},
            "manifest": plan,
            "arrays": plan,
            "script": {"script.yaml": _SCRIPT_YAML.encode(), "script.txt": _SCRIPT_TEXT.encode()},
        })


# --- damage ----------------------------------------------------------------------------------------------------


def _target(kind: str, files: dict[str, bytes]) -> str:
    if kind == "arrays":
        return _arrays_name(files)
    return {"cell": "cell.yaml", "duct": "duct.yaml", "process": "process.yaml", "tasks": "tasks.yaml",
            "manifest": "manifest.yaml", "script": "script.yaml"}[kind]


def _arrays_name(files: dict[str, bytes]) -> str:
    """The plan's arrays file, as its manifest names it (content-addressed: arrays-<sha>.npz)."""
    return yaml.safe_load(files["manifest.yaml"])["arrays"]["file"]


def _paths(doc: Any, prefix: tuple = ()) -> Iterator[tuple]:
    if prefix:
        yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _paths(v, (*prefix, i))


def _parent(doc: Any, path: tuple) -> Any:
    for k in path[:-1]:
        doc = doc[k]
    return doc


def _free(path: tuple) -> bool:
    return bool(path) and path[0] in FREE_FORM


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _dump(doc: Any) -> bytes:
    return yaml.safe_dump(doc, sort_keys=False, width=110, allow_unicode=True).encode()


_DEEP = "__deep__"


def _structural(doc: Any, rng: random.Random) -> tuple[Any, str, bool, str | None]:
    """One change to the parsed document: (document, op, must_refuse, text to put in place of _DEEP)."""
    doc = copy.deepcopy(doc)
    paths = list(_paths(doc))
    leaves = [p for p in paths if not isinstance(_parent(doc, p)[p[-1]], (dict, list))]
    op = rng.choice(["wrong_type", "wrong_type", "drop_key", "extra_key", "extra_key", "nan_inf", "nan_inf",
                     "huge", "zero_negative", "deep", "oddity", "top_level"])
    if op == "wrong_type":
        p = rng.choice(leaves)
        parent = _parent(doc, p)
        v = parent[p[-1]]
        if isinstance(v, bool):
            new: Any = rng.choice([1, "yes please", 0.5])
        elif _is_num(v) or v is None:
            new = rng.choice(["x1", [1], {"a": 1}, True, "12 m"])
        else:  # a string
            new = rng.choice([7, [v], {"a": v}, True, 3.5])
        parent[p[-1]] = new
        return doc, f"wrong_type {_show(p)}={new!r}", not _free(p), None
    if op == "drop_key":
        maps = [p for p in paths if isinstance(_parent(doc, p), dict)]
        p = rng.choice(maps)
        del _parent(doc, p)[p[-1]]
        return doc, f"drop_key {_show(p)}", False, None
    if op == "extra_key":
        maps = [()] * isinstance(doc, dict) + [p for p in paths if isinstance(_parent(doc, p)[p[-1]], dict)]
        if not maps:
            return _structural(doc, rng)
        p = rng.choice(maps)
        target = _parent(doc, p)[p[-1]] if p else doc
        keys = [k for k in target if isinstance(k, str)] or ["key"]
        k = rng.choice(keys)
        new_key = rng.choice([k + "s", k[:-1] or k + "x", k.upper(), "colour", 1])
        if new_key in target:
            new_key = f"{k}_extra"
        target[new_key] = rng.choice([1, "x", 0.5, None])
        return doc, f"extra_key {_show((*p, new_key))}", not _free(p), None
    if op in ("nan_inf", "huge", "zero_negative"):
        nums = [p for p in leaves if _is_num(_parent(doc, p)[p[-1]])]
        if not nums:
            return _structural(doc, rng)
        p = rng.choice(nums)
        parent = _parent(doc, p)
        v = parent[p[-1]]
        if op == "nan_inf":
            parent[p[-1]] = rng.choice([float("nan"), float("inf"), -float("inf")])
            return doc, f"{op} {_show(p)}={parent[p[-1]]}", True, None
        if op == "huge":
            parent[p[-1]] = rng.choice([1e308, -1e308, 10**400, 1e12])
            return doc, f"{op} {_show(p)}", not _free(p), None
        parent[p[-1]] = rng.choice([0, 0.0, -abs(v), -1, -(abs(v) * 1e3)])
        return doc, f"{op} {_show(p)}={parent[p[-1]]}", False, None
    if op == "deep":
        p = rng.choice(paths) if paths else ()
        depth = rng.choice([40, 200, 1000, 20000])
        text = rng.choice(["[" * depth + "]" * depth, "[" * depth, "{a: " * depth + "1" + "}" * depth])
        if p:
            _parent(doc, p)[p[-1]] = _DEEP
            return doc, f"deep {_show(p)} x{depth}", True, text
        return _DEEP, f"deep document x{depth}", True, text
    if op == "oddity":  # YAML that parses into what no input holds, or fails in a value's constructor
        p = rng.choice(paths) if paths else ()
        text = rng.choice(["2020-13-45", "9" * 5000, "!!set {1, 2}", "!!binary aGVsbG8=", "2020-01-01",
                           "&x [*x]", "!!python/object:os.system x", "!!float nan", ".inf", "0x" + "f" * 4400])
        if p:
            _parent(doc, p)[p[-1]] = _DEEP
            return doc, f"oddity {_show(p)}: {text[:20]}", True, text
        return _DEEP, f"oddity document: {text[:20]}", True, text
    choice = rng.choice([[1, 2], "just a string", 42, None])
    return choice, f"top_level {choice!r}", choice is not None, None


def _show(path: tuple) -> str:
    return ".".join(str(k) for k in path)


def _bytes_op(data: bytes, rng: random.Random, text: bool) -> tuple[bytes, str, bool]:
    op = rng.choice(["truncate", "flip", "non_utf8", "control"] if text else ["truncate", "flip"])
    n = len(data)
    if op == "truncate":
        cut = rng.randrange(0, n)
        return data[:cut], f"truncate at {cut}/{n}", not text
    if op == "flip":
        i = rng.randrange(n)
        b = bytearray(data)
        b[i] ^= rng.choice([1, 2, 4, 8, 16, 32, 64, 128, 255])
        return bytes(b), f"flip byte {i}", not text
    i = rng.randrange(n + 1)
    ins = rng.choice([b"\xff", b"\xc3\x28", b"\xfe\xff", b"\x80"]) if op == "non_utf8" else \
        rng.choice([b"\x00", b"\x07", b"\x1b"])
    return data[:i] + ins + data[i:], f"{op} at {i}", True


def _npz(arrays: dict[str, np.ndarray], allow_pickle: bool = False) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, arr in arrays.items():
            member = io.BytesIO()
            np.lib.format.write_array(member, arr, allow_pickle=allow_pickle)
            zf.writestr(f"{name}.npy", member.getvalue())
    return buf.getvalue()


def _arrays_op(files: dict[str, bytes], rng: random.Random) -> tuple[dict[str, bytes], str, bool]:
    """Arrays changed in content, the manifest's checksum (and sample count) made to match: the loader's
    checks of shapes, types, finiteness, times and limits must refuse it."""
    import hashlib

    arrays_name = _arrays_name(files)
    with np.load(io.BytesIO(files[arrays_name])) as z:
        arrays = {k: np.array(z[k]) for k in z.files}
    op = rng.choice(["nan", "inf", "huge", "shape", "dtype", "missing", "extra_dims", "times", "pickle", "empty"])
    name = rng.choice(["t", "q", "qd"])
    a = arrays[name]
    pickle = False
    if op in ("nan", "inf", "huge"):
        a.flat[rng.randrange(a.size)] = {"nan": np.nan, "inf": -np.inf, "huge": 1e308}[op]
    elif op == "shape":
        arrays[name] = a[: rng.randrange(0, len(a))]
    elif op == "dtype":
        arrays[name] = a.astype(rng.choice(["U8", "complex128", "bool"]))
    elif op == "missing":
        del arrays[name]
    elif op == "extra_dims":
        arrays[name] = a[..., None]
    elif op == "times":
        t = arrays["t"]
        i = rng.randrange(1, len(t))
        t[i] = t[i - 1] - rng.choice([0.0, 0.5])
    elif op == "pickle":
        arrays[name] = np.array([{"a": 1}] * len(a), dtype=object)
        pickle = True
    else:
        arrays = {}
    data = _npz(arrays, allow_pickle=pickle)
    manifest = yaml.safe_load(files["manifest.yaml"])
    manifest["arrays"]["sha256"] = hashlib.sha256(data).hexdigest()
    out = dict(files, **{arrays_name: data, "manifest.yaml": _dump(manifest)})
    return out, f"arrays {op} {name}", op != "huge" or name != "t"  # a huge last time is caught by duration_s


def damage(kind: str, bases: Bases, rng: random.Random) -> Case:
    """One damaged input of ``kind``."""
    files = dict(bases.files[kind])
    if kind == "script":
        use_text = rng.random() < 0.3
        name = "script.txt" if use_text else "script.yaml"
        files = {name: files[name]}
    else:
        name = _target(kind, files)
    if kind == "arrays":
        if rng.random() < 0.5:
            data, op, must = _bytes_op(files[name], rng, text=False)
            return Case(kind, dict(files, **{name: data}), op, must)
        new, op, must = _arrays_op(files, rng)
        return Case(kind, new, op, must)
    if name.endswith(".txt") or rng.random() < 0.4:
        data, op, must = _bytes_op(files[name], rng, text=True)
        return Case(kind, dict(files, **{name: data}), op, must)
    doc, op, must, deep = _structural(yaml.safe_load(files[name]), rng)
    try:
        data = _dump(doc)
    except (yaml.YAMLError, RecursionError, OverflowError):
        return damage(kind, bases, rng)
    if deep is not None:
        data = data.replace(f"'{_DEEP}'".encode(), deep.encode()).replace(_DEEP.encode(), deep.encode())
    return Case(kind, dict(files, **{name: data}), op, must)


# --- loading and the verdict ---------------------------------------------------------------------------------------


def write_case(case: Case, folder: Path) -> Path:
    """The case's files in ``folder``; returns what the loader is given (a file, or the folder)."""
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.iterdir():
        old.unlink()
    for name, data in case.files.items():
        (folder / name).write_bytes(data)
    if case.kind in ("tasks", "manifest", "arrays"):
        return folder
    return folder / next(iter(case.files))


def loaders() -> dict[str, tuple[Callable[[Path], Any], type[Exception]]]:
    from ductpaint.cell import ConfigError, load_cell
    from ductpaint.plans.duct import load_duct
    from ductpaint.plans.errors import PlanError
    from ductpaint.plans.planfile import load_plan
    from ductpaint.plans.process import load_process
    from ductpaint.plans.tasks import load_tasks
    from ductpaint.service.script import load_script
    from ductpaint.streamer.errors import StreamerError

    cell = load_cell(ROOT / "config" / "cell.yaml")
    return {
        "cell": (load_cell, ConfigError),
        "duct": (load_duct, PlanError),
        "process": (load_process, PlanError),
        "tasks": (load_tasks, PlanError),
        "manifest": (lambda p: load_plan(p, cell), PlanError),
        "arrays": (lambda p: load_plan(p, cell), PlanError),
        "script": (load_script, StreamerError),
    }


class _Hang(BaseException):
    pass


def _alarm(signum, frame):
    raise _Hang


@dataclass
class Verdict:
    outcome: str  # refused | accepted | wrongly accepted | multi-line | traceback | hang
    message: str
    seconds: float


def verdict(case: Case, path: Path, loader: Callable[[Path], Any], family: type[Exception],
            hang_s: float = HANG_S) -> Verdict:
    from ductpaint.cell.yamlread import problems_of

    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, hang_s)
    t0 = time.perf_counter()
    try:
        loader(path)
    except _Hang:
        return Verdict("hang", f"still loading after {hang_s:g} s", time.perf_counter() - t0)
    except family as exc:
        msgs = [str(exc), *problems_of(exc)]
        outcome = "multi-line" if any("\n" in m or not m.strip() for m in msgs) else "refused"
        return Verdict(outcome, str(exc), time.perf_counter() - t0)
    except Exception as exc:
        import traceback

        return Verdict("traceback", "".join(traceback.format_exception(exc))[-2000:], time.perf_counter() - t0)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    return Verdict("wrongly accepted" if case.must_refuse else "accepted", "", time.perf_counter() - t0)


def cli_args(kind: str, path: Path, out: Path) -> list[str]:
    """The command a user would run on this input (reading it is the first thing each does)."""
    cell = str(ROOT / "config" / "cell.yaml")
    if kind == "cell":
        return ["check", "--cell", str(path)]
    if kind in ("manifest", "arrays"):
        return ["check", str(path), "--cell", cell]
    if kind == "duct":
        return ["plan", "--duct", str(path), "--cell", cell, "-o", str(out), "--tasks-only"]
    if kind == "process":
        return ["plan", "--duct", str(ROOT / "config" / "duct-s.yaml"), "--process", str(path), "--cell", cell,
                "-o", str(out), "--tasks-only"]
    if kind == "script":
        return ["demo", "--script", str(path), "--no-zenoh", "--until", "1", "--run-dir", str(out)]
    raise ValueError(f"no command reads a {kind} input on its own")


CLI_KINDS = ("cell", "duct", "process", "manifest", "arrays", "script")
