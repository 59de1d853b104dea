"""Resume after a crash: the service is killed with SIGKILL in the middle of a ring; after a restart ``status``
reports the interrupted job, and ``resume`` rewinds along the path and paints on from the start of the
interrupted ring; no ring completed before the crash is painted again. The journal survives being cut at
any byte."""

from __future__ import annotations

import itertools
import json
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from svc_harness import PY, Cell, _die_with_parent, env

from ductpaint.plans.planfile import load_plan
from ductpaint.service.runrecord import Journal, read_journal
from ductpaint.service.service import find_interrupted


def _ok(result):
    rc, reply, err = result
    assert rc == 0 and reply.get("ok"), (rc, reply, err)
    return reply


@pytest.mark.slow
def test_sigkill_mid_ring_then_resume_from_the_interrupted_ring(tmp_path, start_service):
    cell = Cell(tmp_path, plan_s=24.0)
    svc, watch = start_service(cell, extra=("--can-log",))  # rings of about 4 s: time to kill inside ring 1
    # a monitor that must survive the service's death and restart
    mon_out = tmp_path / "monitor.jsonl"
    with open(mon_out, "w") as f:
        monitor = subprocess.Popen([PY, "-m", "ductpaint.cli", "monitor", "--cell", str(cell.cell_file), "--json",
                                    "--duration", "120", "--credentials", str(cell.cred["monitor"])],
                                   stdout=f, stderr=subprocess.STDOUT, env=env(), preexec_fn=_die_with_parent)
    try:
        # the restored job shows as interrupted until the resume's rewind ends: the monitor must have shown it
        # (after its own reconnect, however slow the machine) before the job is resumed
        _run_kill_resume(cell, svc, watch, start_service, tmp_path,
                         before_resume=lambda: _wait_for_line(mon_out, _shows_interrupted, monitor, 60.0))
        # the monitor saw both lives of the service: job time starts again after the restart
        monitor.send_signal(signal.SIGINT)
        monitor.wait(timeout=20)
    finally:
        if monitor.poll() is None:
            monitor.kill()
            monitor.wait(timeout=10)
    lines = [json.loads(x) for x in mon_out.read_text().splitlines() if x.startswith("{")]
    ts = [x["state"]["t"] for x in lines if "state" in x]
    assert any(b < a for a, b in itertools.pairwise(ts)), "no restart seen by the monitor"
    assert any(x["state"].get("interrupted") for x in lines if "state" in x)  # and the restored job


def _shows_interrupted(line: str) -> bool:
    return line.startswith("{") and bool(json.loads(line).get("state", {}).get("interrupted"))


def _wait_for_line(path: Path, pred, proc: subprocess.Popen, timeout: float) -> None:
    """Until a complete line of the file ``proc`` writes meets ``pred`` (a condition that holds until the test
    acts, so reading it again is no sampling race); fails if ``proc`` ends or ``timeout`` passes."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        lines = path.read_text().split("\n")[:-1]  # the last, unterminated piece may be half written
        if any(pred(x) for x in lines):
            return
        assert proc.poll() is None, f"the monitor ended ({proc.returncode}): {path.read_text()[-2000:]}"
        time.sleep(0.1)
    raise AssertionError(f"no matching line from the monitor within {timeout:g} s")


def _run_kill_resume(cell, svc, watch, start_service, tmp_path, before_resume=None):
    _ok(cell.cmd("load", str(cell.plan)))
    _ok(cell.cmd("enable"))
    watch.wait_state("ready")
    _ok(cell.cmd("start"))
    # ring 0 painted, ring 1 under way: kill the service there (on its reliable ring_start event; the ring
    # lasts seconds, the 25 Hz state stream could skip past a condition on its samples)
    watch.wait(lambda w: any(e["ring"] == 1 for e in w.events_of("ring_start")), 40, "ring 1 started")
    svc.kill(signal.SIGKILL)
    assert svc.wait(timeout=10) == -signal.SIGKILL
    painted_before = [e["ring"] for e in watch.events_of("ring_done") if e["complete"]]
    assert painted_before == [0]
    watch.wait(lambda w: "SampleKind.DELETE" in w.alive, 5, "the …/alive token to vanish")

    it = find_interrupted(cell.runs)
    assert it is not None and it.rings_done == [0] and it.plan_time_s is not None
    # --can-log: every frame of that service run, in candump format, up to the kill
    frames = list(can.CanutilsLogReader(it.header["can_log"]))
    assert sum(1 for m in frames if m.arbitration_id == 0x080) > 100  # SYNCs from the cycle
    assert it.header["plan_dir"] == str(cell.plan.resolve()) or it.header["plan_dir"] == str(cell.plan)

    _svc2, watch2 = start_service(cell)
    status = _ok(cell.cmd("status"))["status"]
    assert status["state"] == "idle"
    assert status["interrupted"]["rings_done"] == [0] and status["interrupted"]["plan"] == "short"
    assert status["plan"] == "short" and status["rings_done"] == 1
    rc, reply, _ = cell.cmd("start")  # not from the beginning: the job is restored, not ready
    assert rc == 1 and not reply["ok"]
    _ok(cell.cmd("enable"))
    watch2.wait_entered("stopped", timeout=30)  # on the path, where the crash left the arm
    if before_resume is not None:
        before_resume()
    mark = watch2.mark()
    _ok(cell.cmd("resume"))
    watch2.wait_entered("done", mark, timeout=60)
    assert watch2.entered(mark) == ["rewinding", "resuming", "running", "done"]  # from …/event: none skipped
    done = watch2.wait_state("done", timeout=10)
    assert not done["faults"], done["faults"]

    rewind = watch2.events_of("rewind")
    assert len(rewind) == 1 and rewind[0]["ring"] == 1
    ring1 = next(s for s in load_plan(cell.plan).segments if s.ring == 1)
    assert rewind[0]["to_plan_time"] < ring1.t_start  # from before the interrupted ring's start
    started = [e["ring"] for e in watch2.events_of("ring_start")]
    assert started == [1, 2]  # ring 0 is never painted again
    assert [e["on"] for e in watch2.events_of("gun")] == [True, False, True, False]
    assert [e["ring"] for e in watch2.events_of("ring_done") if e["complete"]] == [1, 2]
    # the resumed job's record: rings carried over from the interrupted one, then the new ones, then the end
    folders = sorted(p for p in cell.runs.iterdir() if (p / "journal.jsonl").exists())
    journal = read_journal(folders[-1] / "journal.jsonl")
    assert journal[0]["resumes"] == str(it.folder)
    rings = [(r["ring"], bool(r.get("carried"))) for r in journal if r["kind"] == "ring"]
    assert rings == [(0, True), (1, False), (2, False)]
    assert journal[-1]["kind"] == "end" and journal[-1]["state"] == "done"
    assert find_interrupted(cell.runs) is None

    # the report of that run
    p = subprocess.run([PY, "-m", "ductpaint.cli", "report", str(folders[-1]), "--json"], capture_output=True,
                       text=True, timeout=120, env=env())
    assert p.returncode == 0, p.stderr
    rep = json.loads(p.stdout)
    names = sorted(Path(f).name for f in rep["files"])
    assert names == ["cycle_times.png", "following_error.png", "gun.png", "joints.png", "speed.png"]
    assert "synthetic plan" in rep["figures"]["coating"]["skipped"]  # one line: why there is no coating
    for f in rep["files"]:
        assert Path(f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert rep["figures"]["rings_done"] == [1, 2]
    assert rep["figures"]["gun_intervals"] == {"executed": 2, "planned": 3}
    assert rep["figures"]["cycle_ms"]["compute"]["p50"] > 0


def test_report_of_a_folder_that_is_no_run_record(tmp_path):
    p = subprocess.run([PY, "-m", "ductpaint.cli", "report", str(tmp_path)], capture_output=True, text=True,
                       timeout=60, env=env())
    assert p.returncode == 2 and "not a run folder (no state.jsonl)" in p.stderr and "Traceback" not in p.stderr


RECORDS = [{"cell": "cell1", "plan": "short", "plan_dir": "/x/plan", "service": True},
           {"kind": "plan", "rings": [0, 1, 2], "duration_s": 9.0},
           *[{"kind": "ring", "ring": k, "pass": "AB"[k % 2], "complete": True, "t_start": 2.4 + 1.5 * k,
              "t_end": 3.6 + 1.5 * k} for k in range(3)]]


def _journal_bytes() -> bytes:
    # what Journal writes (whole-file rewrite, fsync, rename), made once: the fsyncs would dominate the test
    with tempfile.TemporaryDirectory() as d:
        j = Journal(Path(d), RECORDS[0])
        for r in RECORDS[1:]:
            j.append(r)
        return (Path(d) / "journal.jsonl").read_bytes()


JOURNAL_BYTES = _journal_bytes()


@settings(max_examples=200, deadline=None)
@given(cut=st.integers(min_value=0, max_value=10_000), flip=st.booleans())
def test_a_journal_cut_at_any_byte_gives_a_prefix_of_the_finished_rings(cut, flip):
    with tempfile.TemporaryDirectory() as d:
        _check_cut(Path(d), cut, flip)


def _check_cut(root: Path, cut: int, flip: bool) -> None:
    folder = root / "20260101T000000-short"
    folder.mkdir()
    data = JOURNAL_BYTES
    cut %= len(data) + 1
    damaged = bytearray(data[:cut])
    if flip and damaged:  # a torn write: the last byte is garbage
        damaged[-1] ^= 0x5A
    (folder / "journal.jsonl").write_bytes(bytes(damaged))
    records = read_journal(folder / "journal.jsonl")
    full = read_journal_from(data)
    assert records == full[:len(records)]  # never a record that was not written, never one out of order
    it = find_interrupted(root)
    if records:
        assert it is not None and it.folder == folder
        assert it.rings_done == [r["ring"] for r in records if r.get("kind") == "ring"]
        assert it.rings_done == list(range(len(it.rings_done)))
    else:
        assert it is None  # no header: nothing to resume


def read_journal_from(data: bytes):
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "j"
        p.write_bytes(data)
        return read_journal(p)
