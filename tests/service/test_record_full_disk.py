"""A run record the service cannot write (a full disk) stops the job along the path with the gun closed, says so
in one log line and in STATUS=, and the service goes on answering (a job whose journal cannot grow could not be
resumed after a crash). The service runs in this process, so the record's file can be made to fail."""

from __future__ import annotations

import errno
import logging
import threading

from svc_harness import Cell, NotifySocket, Watcher

from ductpaint.service.operator import Credentials, open_session, send_command
from ductpaint.service.sdnotify import Notifier
from ductpaint.service.service import Service


class _FullDisk:
    """The record's open file, on a disk with no space left: every write and flush fails."""

    def __init__(self, real) -> None:
        self._real = real

    def write(self, text: str) -> int:
        raise OSError(errno.ENOSPC, "No space left on device")

    def flush(self) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    def __getattr__(self, name: str):
        return getattr(self._real, name)


def test_a_full_disk_under_the_service_stops_the_job_along_the_path(tmp_path, monkeypatch, caplog):
    cell = Cell(tmp_path, plan_s=30.0, rings=3)
    notify = NotifySocket(tmp_path / "notify")
    monkeypatch.delenv("WATCHDOG_USEC", raising=False)
    svc = Service(cell.cell, sim=True, plan=None, run_dir=cell.runs, notifier=Notifier(notify.path))
    result: dict = {}
    th = threading.Thread(target=lambda: result.setdefault("rc", svc.run()), daemon=True)
    th.start()
    watch = op = None
    caplog.set_level(logging.ERROR, logger="ductpaint.service")
    try:
        watch = Watcher(cell)
        watch.wait(lambda w: w.states, 60, "the first state")
        op = open_session([cell.endpoint], Credentials("operator", cell.passwords["operator"],
                                                       cell.cred["operator"]))
        for verb, args in (("load", {"plan": str(cell.plan)}), ("enable", {})):
            assert send_command(op, cell.prefix, verb, args, 10.0)["ok"], verb
        watch.wait(lambda w: any(e.get("state") == "ready" for e in w.events_of("state")), 30, "ready")
        assert send_command(op, cell.prefix, "start", {}, 10.0)["ok"]
        watch.wait(lambda w: any(e["on"] for e in w.events_of("gun")), 60, "the gun open in ring 0")
        rec = svc.records.current
        monkeypatch.setattr(rec, "_events", _FullDisk(rec._events))
        monkeypatch.setattr(rec, "_trace", _FullDisk(rec._trace))
        watch.wait(lambda w: any(e.get("state") == "stopped" for e in w.events_of("state")), 60,
                   "the job stopped along the path")
        assert [g["on"] for g in watch.events_of("gun")][-1] is False
        states = [e["state"] for e in watch.events_of("state")]
        assert "stopping" in states and "fault" not in states  # along the path, not a quick stop
        lines = [r.getMessage() for r in caplog.records if "cannot write the run record" in r.getMessage()]
        assert len(lines) == 1 and "No space left on device" in lines[0] and "\n" not in lines[0]
        watch.wait(lambda w: [s for s in notify.fields("STATUS") if "cannot write the run record" in s], 30,
                   "STATUS= naming the record's error")
        assert send_command(op, cell.prefix, "status", {}, 10.0)["ok"]  # the service still answers
    finally:
        svc.exit_now = True
        th.join(60)
        for x in (op, watch):
            if x is not None:
                x.close()
        notify.close()
    assert not th.is_alive()
