"""A full disk under ``demo --run-dir``: the job faults safely (the CAN log it cannot write is a latched
fault), the command ends with one line on stderr (exit 2), no traceback, no .tmp left, the journal whole.
Needs a tiny tmpfs (root, mount allowed); skipped where it cannot be mounted."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from ductpaint.cell import load_cell
from ductpaint.cli import main
from ductpaint.plans.planwrite import save_plan
from ductpaint.plans.synthetic import synthetic_plan
from ductpaint.service.runrecord import JOURNAL, read_journal

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def tiny_disk(tmp_path):
    mnt = tmp_path / "disk"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=600k", "tmpfs", str(mnt)], capture_output=True,
                       text=True, timeout=30, check=False)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], check=False, timeout=30)


def test_a_full_disk_ends_the_demo_in_one_line(tmp_path, tiny_disk, capsys):
    plan = save_plan(synthetic_plan(load_cell(ROOT / "config" / "cell.yaml"), duration_s=6.0, rings=1),
                     tmp_path / "plan")
    rc = main(["demo", "--json", "--no-zenoh", "--plan", str(plan), "--run-dir", str(tiny_disk)])
    out, err = capsys.readouterr()
    lines = [x for x in err.splitlines() if x.startswith("ductpaint:")]
    assert rc == 2 and json.loads(out)["ok"] is False and len(lines) == 1 and "Traceback" not in err, err
    assert "No space left on device" in lines[0] and "the job ended in state fault" in lines[0]
    (folder,) = tiny_disk.iterdir()
    assert not [p for p in folder.iterdir() if p.name.endswith(".tmp")]
    journal = read_journal(folder / JOURNAL)
    assert journal and journal[0]["kind"] == "job"
