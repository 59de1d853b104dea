"""The task plan as Planner II and the files see it: structure, timing, saving and loading."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
import yaml

from ductpaint.plans import coating, interlacing
from ductpaint.plans.duct import load_duct
from ductpaint.plans.errors import PlanError
from ductpaint.plans.process import Process
from ductpaint.plans.tasks import ARRAYS, MANIFEST, RIPPLE_BUDGET, load_tasks, plan_tasks, save_tasks
from tests.killpoints import KILL_BEFORE_OS_CALL
from tests.plans.p1_ducts import ROOT, member, straight


@pytest.fixture(scope="module")
def plan():
    return plan_tasks(straight(0.4, 1.0), Process(samples_per_ring=120))


def test_segments_tile_the_time_line(plan):
    segs = plan.segments
    assert segs[0].kind == "entry" and segs[-1].kind == "exit"
    assert [s.kind for s in segs[1:-1]] == ["ring", "transition"] * (len(plan.rings) - 1) + ["ring"]
    assert segs[0].t_start == 0.0 and segs[-1].t_end == plan.duration_s
    for a, b in itertools.pairwise(segs):
        assert a.i_end == b.i_start and a.t_end == b.t_start
    assert np.all(np.diff(plan.t) > 0)
    for k, s in enumerate(segs):
        assert np.all(plan.segment[s.i_start:s.i_end] == k)
        assert np.all(plan.gun_on[s.i_start:s.i_end] == (s.kind == "ring"))


def test_entry_and_exit_run_along_the_centreline(plan):
    e, x = plan.segments[0], plan.segments[-1]
    assert plan.nozzle[0] == pytest.approx([-plan.process.entry_m, 0, 0])
    assert plan.nozzle[-1] == pytest.approx([-plan.process.entry_m, 0, 0])
    entry = plan.nozzle[e.i_start:e.i_end]
    along = entry[entry[:, 0] < plan.rings[0].plane_point[0] - 1e-9]
    assert len(along) > 50
    np.testing.assert_allclose(along[:, 1:], 0.0, atol=1e-12)  # on the axis until the first ring's station
    assert not plan.gun_on[e.i_start:e.i_end].any() and not plan.gun_on[x.i_start:].any()


def test_ring_speeds_and_resampling(plan):
    r = plan.rings[0]
    sl = slice(r.i_start, r.i_end + 1)
    dt = np.diff(plan.t[sl])
    ds = np.linalg.norm(np.diff(plan.spot[sl], axis=0), axis=1)
    np.testing.assert_allclose(ds / dt, plan.spot_speed[sl][1:], rtol=1e-6)
    res = plan.resample(0.01)
    assert res["t"][1] - res["t"][0] == pytest.approx(0.01)
    np.testing.assert_allclose(np.linalg.norm(res["axis"], axis=1), 1.0)
    assert res["gun_on"].sum() * 0.01 == pytest.approx(plan.gun_on_s(), rel=0.01)


def test_save_and_load_round_trip(plan, tmp_path):
    folder = save_tasks(plan, tmp_path / "t", {"tool": "test"})
    back = load_tasks(folder)
    for k in ("t", "nozzle", "axis", "pattern", "spot", "gun_on", "ring", "roll"):
        np.testing.assert_array_equal(getattr(back, k), getattr(plan, k))
    assert back.segments == plan.segments and back.gun_events == plan.gun_events
    assert back.process == plan.process and back.figures == plan.figures
    assert "sha256" in (folder / MANIFEST).read_text()


def test_tampered_arrays_are_refused(plan, tmp_path):
    folder = save_tasks(plan, tmp_path / "t")
    arrays = folder / yaml.safe_load((folder / MANIFEST).read_text())["arrays"]["file"]
    data = bytearray(arrays.read_bytes())
    data[len(data) // 2] ^= 0xFF
    arrays.write_bytes(bytes(data))
    with pytest.raises(PlanError, match="checksum mismatch"):
        load_tasks(folder)


def test_not_a_task_folder(tmp_path):
    with pytest.raises(PlanError, match="cannot read"):
        load_tasks(tmp_path)
    (tmp_path / MANIFEST).write_text("format: something-else\n")
    with pytest.raises(PlanError, match="not a task plan"):
        load_tasks(tmp_path)


@pytest.mark.parametrize(("edit", "match"), [
    (lambda m: m.pop("segments"), r"tasks\.yaml: segments: missing key"),
    (lambda m: m["gun_events"][0].pop("t"), r"gun_events\[0\]\.t: missing key"),
    (lambda m: m["process"].update(width_m="wide"), r"process\.width_m: expected a number"),
    (lambda m: m["process"].pop("entry_m"), r"process\.entry_m: missing key"),
    (lambda m: m["segments"][0].update(kind=3), r"segments\[0\]\.kind: expected a non-empty string"),
    (lambda m: m.update(interlacing=[1, 2]), r"interlacing: expected a mapping"),
    (lambda m: m["arrays"].update(sha256=None), r"arrays\.sha256: expected a non-empty string"),
])
def test_damaged_manifest_is_one_plan_error(plan, tmp_path, edit, match):
    """load_tasks once raised KeyError or TypeError on these."""
    folder = save_tasks(plan, tmp_path / "t")
    m = yaml.safe_load((folder / MANIFEST).read_text())
    edit(m)
    (folder / MANIFEST).write_text(yaml.safe_dump(m))
    with pytest.raises(PlanError, match=match):
        load_tasks(folder)


def test_rewriting_a_task_plan_leaves_one_arrays_file_and_reads_the_old_name(plan, tmp_path):
    folder = save_tasks(plan, tmp_path / "t")
    # a task plan written before the arrays were named by their content still loads
    m = yaml.safe_load((folder / MANIFEST).read_text())
    (folder / m["arrays"]["file"]).rename(folder / ARRAYS)
    m["arrays"]["file"] = ARRAYS
    (folder / MANIFEST).write_text(yaml.safe_dump(m, sort_keys=False))
    assert load_tasks(folder).segments == plan.segments
    (folder / f"{MANIFEST}.tmp").write_bytes(b"what a killed writer left")
    (folder / "notes.txt").write_text("the user's")
    save_tasks(plan, folder)
    names = sorted(p.name for p in folder.iterdir())
    assert [n for n in names if n.endswith((".npz", ".tmp"))] == [yaml.safe_load(
        (folder / MANIFEST).read_text())["arrays"]["file"]] and "notes.txt" in names


def test_a_task_plan_naming_a_file_outside_its_folder_is_refused(plan, tmp_path):
    folder = save_tasks(plan, tmp_path / "t")
    m = yaml.safe_load((folder / MANIFEST).read_text())
    m["arrays"]["file"] = "../elsewhere.npz"
    (folder / MANIFEST).write_text(yaml.safe_dump(m, sort_keys=False))
    with pytest.raises(PlanError, match="file name inside the task plan folder"):
        load_tasks(folder)


_CHILD = """
import sys
from ductpaint.plans.tasks import load_tasks, save_tasks

new = load_tasks(sys.argv[2])
kill_at = int(sys.argv[3])
""" + KILL_BEFORE_OS_CALL + """
save_tasks(new, sys.argv[1])
print("done", calls)
"""


def test_a_task_writer_killed_at_each_step_leaves_a_whole_task_plan(plan, tmp_path):
    """SIGKILL before each os call of save_tasks, one run per step, until a run completes: the folder always
    loads, as the old task plan or the new one (told apart by a warning only the old one carries)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    old = dataclasses.replace(plan, warnings=(*plan.warnings, "the old task plan"))
    new_dir = save_tasks(plan, tmp_path / "new")
    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": str(root)}
    seen = set()
    for k in range(1, 200):
        folder = save_tasks(old, tmp_path / f"k{k}")
        p = subprocess.run([sys.executable, "-c", _CHILD, str(folder), str(new_dir), str(k)], env=env,
                           capture_output=True, text=True, timeout=120)
        back = load_tasks(folder)
        assert back.segments == plan.segments and tuple(back.warnings) in (tuple(old.warnings),
                                                                           tuple(plan.warnings)), k
        seen.add(tuple(back.warnings) == tuple(old.warnings))
        if p.returncode == 0:
            assert p.stdout.startswith("done") and not any(n.name.endswith(".tmp") for n in folder.iterdir())
            break
        assert p.returncode == -9, p.stderr
    else:
        pytest.fail("the writer never completed")
    assert seen == {True, False} and k > 5  # killed before and after the swap


def test_a_steep_s_takes_the_overlap_whose_film_holds_its_wall_pitch_range_by_itself():
    """The steep S's ring planes keep the wall pitch only within −6/+7 %: even the default (evenest) pair ripples
    beyond the budget there. The task plan takes the least overlap whose best pair holds the ripple budget over
    that range, with no process-file setting, and its film holds; a pair set in the process file is used as
    set (the paper's, with fewer rings); the reference's pair needs nothing."""
    process = Process()
    duct = load_duct(member("steep"), standoff_m=process.standoff_m)
    tp = plan_tasks(duct, process)
    rob = tp.figures["interlacing_robustness"]
    lo, hi = rob["pitch_ratio"]
    c0, d0 = interlacing.choose_even()
    assert lo < 0.96 and hi > 1.05 and rob["ripple_pct"] == pytest.approx(
        100 * interlacing.worst_relative_std(c0, d0, lo, hi), abs=0.01) and rob["ripple_pct"] > 100 * RIPPLE_BUDGET
    taken = rob["taken"]
    assert (tp.c, tp.d) == pytest.approx((taken["interlacing_c"], taken["overlap_d"]), abs=1e-4) and tp.d > 0.4
    assert taken["ripple_pct"] <= 100 * RIPPLE_BUDGET
    assert interlacing.worst_relative_std(tp.c, tp.d, lo, hi) <= RIPPLE_BUDGET * 1.02
    whole = {r["region"]: r for r in coating.table(coating.simulate_tasks(duct, tp))}["whole"]
    assert max(whole["dev_pos_pct"], whole["dev_neg_pct"]) < 6.0
    # a pair set in the process file is used as set, ripple or not (and has fewer rings)
    cp, dp = interlacing.choose()
    tp2 = plan_tasks(duct, dataclasses.replace(process, overlap_d=dp, interlacing_c=cp))
    assert (tp2.c, tp2.d) == (cp, dp) and "interlacing_robustness" not in tp2.figures
    assert len(tp2.rings) < len(tp.rings)
    ref = plan_tasks(load_duct(ROOT / "config" / "duct-s.yaml", standoff_m=process.standoff_m), process)
    assert (ref.c, ref.d) == (c0, d0) and "taken" not in ref.figures["interlacing_robustness"]
    assert ref.figures["rings"] == 46
