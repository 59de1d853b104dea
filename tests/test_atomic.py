"""Nothing lost on disk: the one atomic writer (ductpaint.cell.atomic) and the plan writer (ductpaint.plans.planwrite). A writer
killed at each of its steps leaves the old plan or the new one, whole; a failing write leaves no .tmp."""

from __future__ import annotations

import errno
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ductpaint.cell import load_cell
from ductpaint.cell.atomic import write_atomic
from ductpaint.plans.planfile import MANIFEST, load_plan
from ductpaint.plans.planwrite import save_plan
from ductpaint.plans.synthetic import synthetic_plan
from tests.killpoints import KILL_BEFORE_OS_CALL

ROOT = Path(__file__).resolve().parents[1]
CELL = ROOT / "config" / "cell.yaml"


@pytest.fixture(scope="module")
def plans():
    cell = load_cell(CELL)
    return synthetic_plan(cell, duration_s=3.0, rings=1, name="old"), synthetic_plan(cell, duration_s=4.0,
                                                                                        rings=1, name="new")


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_a_failing_rename_keeps_the_old_file_and_no_tmp(tmp_path, monkeypatch):
    f = tmp_path / "x.json"
    write_atomic(f, b"old")

    def boom(*a):
        raise OSError(errno.EIO, "I/O error")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        write_atomic(f, b"new")
    assert f.read_bytes() == b"old" and _leftovers(tmp_path) == []


def test_a_full_disk_while_saving_a_plan_keeps_the_old_plan(tmp_path, monkeypatch, plans):
    old, new = plans
    folder = save_plan(old, tmp_path / "p")
    calls = {"n": 0}
    real_write = os.write

    def write(fd, data):
        calls["n"] += 1
        if calls["n"] > 1:  # the first chunk goes, then the disk is full
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_write(fd, data[: len(data) // 2])

    monkeypatch.setattr(os, "write", write)
    with pytest.raises(OSError, match="No space left"):
        save_plan(new, folder)
    monkeypatch.undo()
    assert load_plan(folder).name == "old" and _leftovers(folder) == []


def test_rewriting_leaves_one_arrays_file_and_no_leftovers(tmp_path, plans):
    old, new = plans
    folder = save_plan(old, tmp_path / "p")
    (folder / "arrays.npz").write_bytes(b"the arrays of a plan written before content-named arrays")
    (folder / f"{MANIFEST}.tmp").write_bytes(b"what a killed writer left")
    (folder / "notes.txt").write_text("the user's")
    save_plan(new, folder)
    names = sorted(p.name for p in folder.iterdir())
    assert len([n for n in names if n.startswith("arrays")]) == 1 and _leftovers(folder) == []
    assert "notes.txt" in names and load_plan(folder).name == "new"


_CHILD = """
import sys
from ductpaint.cell import load_cell
from ductpaint.plans.synthetic import synthetic_plan
from ductpaint.plans.planwrite import save_plan

kill_at = int(sys.argv[2])
plan = synthetic_plan(load_cell(sys.argv[3]), duration_s=4.0, rings=1, name="new")
""" + KILL_BEFORE_OS_CALL + """
save_plan(plan, sys.argv[1])
print("done", calls)
"""


def test_a_writer_killed_at_each_step_leaves_a_whole_plan(tmp_path, plans):
    """SIGKILL before each os call of save_plan (open, write, fsync, close, replace, unlink), one run per
    step, until a run completes: the folder always loads, as the old plan or the new one."""
    old, new = plans
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    seen = set()
    for k in range(1, 200):
        folder = tmp_path / f"k{k}"
        save_plan(old, folder)
        p = subprocess.run([sys.executable, "-c", _CHILD, str(folder), str(k), str(CELL)], env=env,
                           capture_output=True, text=True, timeout=120)
        plan = load_plan(folder)
        assert plan.name in ("old", "new"), k
        ref = old if plan.name == "old" else new
        assert np.array_equal(plan.q, ref.q) and np.array_equal(plan.t, ref.t)
        seen.add(plan.name)
        if p.returncode == 0:
            assert p.stdout.startswith("done") and _leftovers(folder) == []
            break
        assert p.returncode == -9, p.stderr
    else:
        pytest.fail("the writer never completed")
    assert seen == {"old", "new"} and k > 10  # killed before and after the swap, at many steps
