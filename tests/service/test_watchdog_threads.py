"""A watchdog that means "all of me works": when a thread of the service dies or stalls, the job stops along the
path with the gun closed, the state names the thread, and WATCHDOG=1 stops once the arm is at rest (systemd
then restarts the service; the job stays resumable). The service runs in this process (so a thread can be
broken from the test), against a real datagram socket standing in for systemd's."""

from __future__ import annotations

import threading
import time

import pytest
from svc_harness import Cell, NotifySocket, Watcher

from ductpaint.service import supervisor
from ductpaint.service.operator import Credentials, NoService, open_session, send_command
from ductpaint.service.sdnotify import Notifier
from ductpaint.service.service import Service, find_interrupted
from ductpaint.service.supervisor import Supervisor


class _Die(BaseException):
    """What a bug that escapes every handler looks like to a thread: it ends it."""


def _op(cell: Cell):
    return open_session([cell.endpoint], Credentials("operator", cell.passwords["operator"], cell.cred["operator"]))


def _ok(session, cell, verb, args=None):
    r = send_command(session, cell.prefix, verb, args or {}, 10.0)
    assert r["ok"], (verb, r)
    return r


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
@pytest.mark.parametrize("how", ["dies", "stalls"])
def test_a_broken_command_thread_stops_the_job_and_the_watchdog(tmp_path, monkeypatch, how):
    cell = Cell(tmp_path, plan_s=30.0, rings=3)
    notify = NotifySocket(tmp_path / "notify")
    monkeypatch.setenv("WATCHDOG_USEC", "600000")  # a ping every 0.3 s while all is well
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    monkeypatch.setitem(supervisor.STALL_S, "ductpaint-cmd", 1.0)
    svc = Service(cell.cell, sim=True, plan=None, run_dir=cell.runs, notifier=Notifier(notify.path))
    result: dict = {}
    th = threading.Thread(target=lambda: result.setdefault("rc", svc.run()), daemon=True)
    th.start()
    watch = op = None
    release = threading.Event()
    try:
        watch = Watcher(cell)
        watch.wait(lambda w: w.states, 60, "the first state")
        op = _op(cell)
        _ok(op, cell, "load", {"plan": str(cell.plan)})
        _ok(op, cell, "enable")
        watch.wait(lambda w: any(e.get("state") == "ready" for e in w.events_of("state")), 30, "ready")
        _ok(op, cell, "start")
        watch.wait(lambda w: any(e["on"] for e in w.events_of("gun")), 60, "the gun open in ring 0")
        assert notify.fields("WATCHDOG")  # pings while all is well

        zio = svc.streamer.zio

        def broken(verb, payload):
            if how == "dies":
                raise _Die("injected")
            release.wait(60)
            return "{}"

        monkeypatch.setattr(zio, "_answer", broken)
        with pytest.raises(NoService):  # the thread that would answer is gone (or stuck)
            send_command(op, cell.prefix, "status", {}, 1.0)
        fault = watch.wait(lambda w: [f for f in w.events_of("fault") if "ductpaint-cmd" in f["text"]], 30,
                           "a fault naming the command thread")[0]
        assert fault["text"] == f"service thread ductpaint-cmd {'died' if how == 'dies' else 'stalled'}: " \
                                "the service restarts"
        watch.wait(lambda w: w.state.get("faults") and "ductpaint-cmd" in w.state["faults"][0]["text"], 10,
                   "the state naming the thread")
        status = watch.wait(lambda w: [s for s in notify.fields("STATUS") if "watchdog stopped" in s], 60,
                            "STATUS= saying the watchdog stopped")[0]
        assert "ductpaint-cmd" in status and ("died (_Die: injected)" in status if how == "dies" else
                                              "stalled" in status)
        pings = len(notify.fields("WATCHDOG"))
        # the arm stopped along the path with the gun closed, in the job's fault state
        assert svc.streamer.job.state == "fault" and svc.streamer.job.ts.at_rest
        assert [g["on"] for g in watch.events_of("gun")][-1] is False
        states = [e["state"] for e in watch.events_of("state")]
        assert states[-1] == "fault" and "running" in states
        time.sleep(1.0)  # three ping intervals: none may come any more
        assert len(notify.fields("WATCHDOG")) == pings
        # the interrupted job is resumable (no end record): the restarted service offers it
        it = find_interrupted(cell.runs)
        assert it is not None and it.header["plan"] == "short"
    finally:
        release.set()
        svc.exit_now = True
        th.join(60)
        for x in (op, watch):
            if x is not None:
                x.close()
        notify.close()
    assert result.get("rc") == 1
    it = find_interrupted(cell.runs)
    assert it is not None and it.header["plan"] == "short"


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_the_supervisor_names_a_dead_or_stalled_thread():
    now = [0.0]
    sup = Supervisor(clock=lambda: now[0])
    sup.install()
    stop = threading.Event()
    try:
        k, beat = [0], [0.0]
        alive = threading.Thread(target=stop.wait, name="t-alive", daemon=True)
        alive.start()
        sup.watch("cycle", None, lambda: k[0], counter=True, bound_s=2.0)
        sup.watch("t-alive", alive, lambda: beat[0], bound_s=5.0)
        assert sup.check() is None
        now[0], k[0] = 1.5, 1
        assert sup.check() is None
        now[0] = 3.0
        assert sup.check() is None  # the count moved at 1.5 s
        now[0] = 4.0
        p = sup.check()
        assert (p.thread, p.kind) == ("cycle", "stalled") and "no progress for 2.5 s" in p.text
        k[0] = 2
        assert sup.check() is None  # moving again; t-alive's last round was 4 s ago (bound 5 s)
        now[0], k[0] = 6.0, 3
        p = sup.check()
        assert (p.thread, p.kind) == ("t-alive", "stalled") and "(bound 5 s)" in p.text
        beat[0] = 6.0
        assert sup.check() is None

        def dies():
            raise ValueError("disk full")

        dead = threading.Thread(target=dies, name="t-dead")
        sup.watch("t-dead", dead, lambda: now[0])
        dead.start()
        dead.join()
        p = sup.check()
        assert (p.thread, p.kind, p.text) == ("t-dead", "died", "thread t-dead died (ValueError: disk full)")
    finally:
        stop.set()
        sup.uninstall()
