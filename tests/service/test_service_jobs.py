"""One service process (``ductpaint run --sim``) runs several short jobs, driven by ``ductpaint cmd`` processes:
a whole job end to end, pause and resume, stop and retract, and commands from identities that may not send
them. The tests run in file order on the same service (booting it takes seconds)."""

from __future__ import annotations

import json
import signal
import subprocess

import pytest
from svc_harness import PY, Cell, NotifySocket, ServiceProcess, Watcher, env


@pytest.fixture(scope="module")
def svc(tmp_path_factory):
    cell = Cell(tmp_path_factory.mktemp("cell"))
    notify = NotifySocket(cell.folder / "notify")
    proc = ServiceProcess(cell, notify)
    try:
        watch = Watcher(cell)
        watch.wait(lambda w: w.states, 60, "the first state")
    except BaseException:
        proc.close()
        notify.close()
        raise
    yield cell, proc, watch, notify
    watch.close()
    proc.close()
    notify.close()


def _ok(result):
    rc, reply, err = result
    assert rc == 0 and reply.get("ok"), (rc, reply, err)
    return reply


def _ready(cell: Cell, watch: Watcher) -> None:
    if watch.state.get("state") == "idle":
        _ok(cell.cmd("enable"))
    watch.wait_state("ready", "done")


def test_a_short_job_end_to_end(svc):
    cell, _proc, watch, notify = svc
    status = _ok(cell.cmd("status"))
    assert status["status"]["state"] == "idle" and status["status"]["interrupted"] is None
    assert "READY=1" in "\n".join(notify.messages)  # after the drives booted
    assert _ok(cell.cmd("load", str(cell.plan)))["state"] == "idle"
    _ok(cell.cmd("enable"))
    watch.wait_state("ready")
    mark = watch.mark()
    _ok(cell.cmd("start"))
    watch.wait_entered("running", mark, timeout=20)
    watch.wait_entered("done", mark, timeout=40)
    done = watch.wait_state("done", timeout=10)
    assert done["rings_done"] == 3 and done["progress"] == 1.0 and not done["faults"]
    rings = watch.events_of("ring_done")
    assert [r["ring"] for r in rings] == [0, 1, 2] and all(r["complete"] for r in rings)
    gun = watch.events_of("gun")
    assert [g["on"] for g in gun] == [True, False] * 3  # once on and off per ring
    # the job's run record: events, trace, journal with the three rings and an end record
    from ductpaint.service.runrecord import read_journal

    folder = watch.wait(lambda w: sorted(p for p in cell.runs.iterdir() if (p / "summary.json").exists()),
                        10, "the run record")[-1]
    journal = read_journal(folder / "journal.jsonl")
    assert journal[0]["kind"] == "job" and journal[0]["plan"] == "short"
    assert [r["ring"] for r in journal if r["kind"] == "ring"] == [0, 1, 2]
    assert journal[-1]["kind"] == "end" and journal[-1]["state"] == "done"
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["rings_painted"] == 3 and summary["state"] == "done"
    # the job's own cycle times (the cycle goes on after the job; the record holds a copy of the job's rows)
    import numpy as np

    with np.load(folder / "cycles.npz") as z:
        n = len(z["compute_s"])
        assert 0 < n < summary["cycle"]["cycles"] and (z["compute_s"] > 0).all() and float(z["period_s"]) > 0
    # systemd saw the job states and the watchdog while the cycle ran
    watch.wait(lambda w: any(s.startswith("done") for s in notify.fields("STATUS")), 5, "STATUS=done")
    assert any(s.startswith("running, plan short") for s in notify.fields("STATUS"))
    assert notify.fields("WATCHDOG").count("1") >= 2


def test_monitor_once_shows_the_state(svc):
    cell, _proc, _watch, _notify = svc
    base = [PY, "-m", "ductpaint.cli", "monitor", "--cell", str(cell.cell_file), "--once"]
    p = subprocess.run([*base, "--json", "--credentials", str(cell.cred["monitor"])], capture_output=True,
                       text=True, timeout=60, env=env())
    assert p.returncode == 0, p.stderr
    got = json.loads(p.stdout)
    assert got["ok"] and got["state"]["plan"] == "short" and "cycle" in got["state"]
    p = subprocess.run([*base, "--credentials", str(cell.cred["monitor"])], capture_output=True, text=True,
                       timeout=60, env=env())
    assert p.returncode == 0 and "ductpaint monitor" in p.stdout and "short" in p.stdout
    p = subprocess.run([*base, "--timeout", "2", "--credentials", str(cell.cred["wrong"])], capture_output=True,
                       text=True, timeout=60, env=env())
    assert p.returncode == 3 and "refused the session" in p.stderr


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_monitor_ends_on_ctrl_c_and_sigterm(svc, sig):
    """The live monitor, while it streams states, ends on the signal with 128 + its number; it does not wait on
    the Zenoh session (a monitor once did not end within 20 s of its SIGINT on a loaded machine)."""
    cell, _proc, _watch, _notify = svc
    p = subprocess.Popen([PY, "-m", "ductpaint.cli", "monitor", "--cell", str(cell.cell_file), "--json",
                          "--duration", "300", "--credentials", str(cell.cred["monitor"])],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env())
    try:
        assert "state" in json.loads(p.stdout.readline())  # streaming: in its loop, its signal handlers set
        p.send_signal(sig)
        _out, err = p.communicate(timeout=60)  # a deadline for a hang, not a figure: it takes a loop step
        assert p.returncode == 128 + sig, err
        assert "interrupted" in err and "Traceback" not in err
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(timeout=10)


def test_pause_and_resume_move_along_the_path(svc):
    cell, _proc, watch, _notify = svc
    _ready(cell, watch)
    _ok(cell.cmd("speed", "40"))  # a slower job: a command process takes a second or two to start here
    _ok(cell.cmd("start"))
    watch.wait(lambda w: w.state.get("state") == "running" and (w.state.get("plan_time_s") or 0) > 3.0, 30,
               "running past 3 s of plan time")
    _ok(cell.cmd("pause"))
    paused = watch.wait_state("paused", timeout=15)
    assert not paused["gun"]["on"]
    s_paused = paused["plan_time_s"]
    watch.wait(lambda w: len([x for x in w.states if x.get("state") == "paused"]) > 10, 10, "a while paused")
    assert watch.state["plan_time_s"] == s_paused  # the path stands still
    rc, reply, _ = cell.cmd("start")
    assert rc == 1 and not reply["ok"] and "not possible in state paused" in reply["error"]
    mark = watch.mark()
    _ok(cell.cmd("resume"))
    watch.wait_entered("done", mark, timeout=40)
    assert watch.wait_state("done", timeout=10)["rings_done"] == 3
    # ramped back up along the path, then ran to the end (the reliable …/event stream: none skipped); a pause
    # that closed the gun mid-ring first backs up to reopen it where it closed (docs/streamer.md, Gun)
    assert watch.entered(mark) in (["resuming", "running", "done"], ["rewinding", "resuming", "running", "done"])
    _ok(cell.cmd("speed", "100"))


def test_speed_override_and_bad_values(svc):
    cell, _proc, watch, _notify = svc
    rc, _reply, err = cell.cmd("speed", "500")
    assert rc == 2 and "outside 10-120" in err  # refused by the CLI: nothing sent
    rc, _reply, err = cell.cmd("speed", "fast")
    assert rc == 2 and "not a number" in err
    rc, _reply, err = cell.cmd("load", str(cell.folder / "no-such-plan"))
    assert rc == 2 and "not a plan folder" in err
    _ok(cell.cmd("speed", "80"))
    watch.wait(lambda w: w.state.get("speed_percent") == 80.0, 5, "speed 80 %")
    _ok(cell.cmd("speed", "100"))


def test_stop_and_retract(svc):
    cell, _proc, watch, _notify = svc
    _ready(cell, watch)
    _ok(cell.cmd("speed", "40"))
    mark = watch.mark()
    _ok(cell.cmd("start"))
    watch.wait(lambda w: any(e.get("kind") == "ring_start" for e in w.events[mark:]), 30, "a ring")
    _ok(cell.cmd("stop"))
    watch.wait_entered("stopped", mark, timeout=15)
    stopped = watch.wait_state("stopped", timeout=10)
    assert not stopped["gun"]["on"] and stopped["plan_time_s"] > 0
    # the ring the stop cut short is marked, never counted as painted. On a busy machine the `cmd` process
    # can start so late that the stop lands between rings: then no ring was cut, and none may be marked
    with watch._lock:
        job = watch.events[mark:]
    at_stop = next(i for i, e in enumerate(job) if e.get("kind") == "state" and e.get("state") == "stopping")
    cut = ({e["ring"] for e in job if e["kind"] == "ring_start"} - {e["ring"] for e in job if e["kind"] == "ring_done"})
    marked = {e["ring"] for e in job if e["kind"] == "ring_incomplete"}
    assert marked <= cut, (marked, cut)
    if [e["on"] for e in job[:at_stop] if e["kind"] == "gun"][-1:] == [True]:  # stopped while painting
        assert marked == cut and marked, (marked, cut)
    rc, reply, _ = cell.cmd("resume")
    assert rc == 1 and "not possible in state stopped" in reply["error"]
    mark = watch.mark()
    _ok(cell.cmd("retract"))
    watch.wait_entered("done", mark, timeout=30)
    assert watch.entered(mark) == ["retracting", "done"]
    done = watch.wait_state("done", timeout=10)
    assert done["plan_time_s"] == 0.0 and not done["gun"]["on"]
    assert watch.events_of("job")[-1]["action"] == "retracted"
    _ok(cell.cmd("speed", "100"))


def test_only_the_operator_may_send_commands(svc):
    cell, _proc, watch, _notify = svc
    _ready(cell, watch)
    before = watch.state["state"]
    n_states = len(watch.states)
    starts = len([e for e in watch.events_of("command") if e.get("verb") == "start"])
    # no credentials: the session is refused
    rc, _reply, err = cell.cmd("start", who=None)
    assert rc == 1 and "refused the session" in err
    # a wrong password, an unknown user: refused too
    for who in ("wrong", "intruder"):
        rc, _reply, err = cell.cmd("start", who=who)
        assert rc == 1 and "refused the session" in err, (who, err)
    # the monitor identity connects, sees the service alive, but its command gets no reply
    rc, _reply, err = cell.cmd("start", who="monitor", timeout=1.5)
    assert rc == 3 and "sent no reply" in err
    rc, _reply, err = cell.cmd("stop", who="monitor", timeout=1.5)
    assert rc == 3
    watch.wait(lambda w: len(w.states) > n_states + 10, 5, "more states")  # monitoring still works
    assert watch.state["state"] == before  # nothing moved
    assert len([e for e in watch.events_of("command") if e.get("verb") == "start"]) == starts  # never reached the job
    # and the operator still can
    assert _ok(cell.cmd("status"))["status"]["state"] == before


def test_no_service_is_reported_distinctly(tmp_path):
    cell = Cell(tmp_path)  # nothing listens on its port
    rc, reply, err = cell.cmd("status")
    assert rc == 3 and "no ductpaint service" in err and reply["exit"] == 3


def test_sigterm_stops_along_the_path_and_exits_cleanly(svc):
    cell, proc, watch, notify = svc
    _ready(cell, watch)
    mark = watch.mark()
    _ok(cell.cmd("start"))
    watch.wait(lambda w: any(e.get("kind") == "ring_start" for e in w.events[mark:]), 30, "a ring")
    proc.kill(signal.SIGTERM)
    assert proc.wait(timeout=30) == 0, proc.output()[-2000:]
    states = watch.wait(lambda w: (st := w.entered(mark)) and st[-1] == "stopped" and st, 10, "stopped (…/event)")
    assert "stopping" in states
    assert not watch.states[-1]["gun"]["on"]
    assert "STOPPING=1" in "\n".join(notify.messages)
    # the job did not end: its record has no end record, so the next start offers to resume it
    from ductpaint.service.service import find_interrupted

    it = find_interrupted(cell.runs)
    assert it is not None and it.header["plan"] == "short"
