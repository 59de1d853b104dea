"""The streamer put together: drivers, job, cycle, clock, Zenoh, run record and the I/O thread.

Order matters for real time (DESIGN.md §3): the Zenoh session and the I/O thread are created first, from
the normal thread; only then does the control thread start and raise itself to SCHED_FIFO. In virtual
time the cycle runs in the caller's thread, in lock-step with the simulated devices.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

from ductpaint.cell import CellConfig
from ductpaint.service.runrecord import RunRecord
from ductpaint.streamer.clock import RealClock, VirtualClock
from ductpaint.streamer.cycle import SNAPSHOT_PERIOD_S, Cycle, snapshot_dict
from ductpaint.streamer.job import Job
from ductpaint.streamer.mailbox import CommandPort, Mailbox, Outbox, Tape
from ductpaint.streamer.rt import GcPaused, make_realtime, undo_realtime

log = logging.getLogger("ductpaint.streamer")
END_STATES = ("done", "stopped", "fault", "idle")
STATE_PERIOD_S = SNAPSHOT_PERIOD_S
STATE_SLACK_S = 0.01  # a snapshot this much early is still published (wake-up jitter of the I/O thread)
IO_IDLE_WAKE_S = 0.05  # the I/O thread's wake-up when no cycle rings (the cycle rings at least at 25 Hz)
_channels = itertools.count(1)


def virtual_cell(cell: CellConfig, channel: str | None = None) -> CellConfig:
    """The cell with its bus swapped for python-can's virtual interface (a channel of its own)."""
    ch = channel or f"ductpaint-sim-{id(cell):x}-{next(_channels)}"
    return dataclasses.replace(cell, bus=dataclasses.replace(cell.bus, interface="virtual", channel=ch))


class IoThread:
    """Outside the cycle: events to the run record and …/event, the latest state to …/state at 25 Hz.

    It wakes when the cycle rings the outbox after its hand-over (so its work, and the GIL it holds, falls
    in the cycle's idle time), or every ``IO_IDLE_WAKE_S`` when no cycle runs. In real time every snapshot
    the cycle hands over goes out (one per 40 ms: 25 Hz); in virtual time, where the cycle hands them over
    many times faster, at most one per ``STATE_PERIOD_S - STATE_SLACK_S`` of wall time.
    """

    def __init__(self, outbox: Outbox, mailbox: Mailbox, record: RunRecord | None = None, zio: Any = None,
                 on_event: Callable[[dict[str, Any]], None] | None = None, tape: Tape | None = None,
                 period_s: float | None = None, names: list[str] | None = None) -> None:
        self.outbox, self.mailbox, self.record, self.zio, self.on_event = outbox, mailbox, record, zio, on_event
        self.tape, self._tape_info = tape, (period_s, names)
        self.events: list[dict[str, Any]] = []
        self.last_state: dict[str, Any] | None = None
        self.job_info: dict[str, Any] = {}  # the cycle's latest "_job" hand-over: summary, plan rings, job time
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="ductpaint-io", daemon=True)
        self._seen = 0
        self.beat_at = time.monotonic()  # the last round of the loop (the service's supervisor watches it)
        self._thread.start()

    def _loop(self) -> None:
        last = -1.0
        while not self._stop.is_set():
            self.beat_at = time.monotonic()
            self.flush()
            now = time.monotonic()
            if now - last >= STATE_PERIOD_S - STATE_SLACK_S and self._publish_state():
                last = now
            self.outbox.wait(IO_IDLE_WAKE_S)

    def _publish_state(self) -> bool:
        sample, self._seen = self.mailbox.take(self._seen)
        if sample is None:
            return False
        self.last_state = snap = snapshot_dict(sample)
        if self.zio is not None:
            self.zio.publish_state(snap)
        return True

    def flush(self) -> None:
        if self.tape is not None and self.record is not None:
            rows, lost = self.tape.take()
            self.record.joints(rows, lost, *self._tape_info)
        for ev in self.outbox.drain():
            if ev.get("kind") == "_trace":
                if self.record is not None:
                    self.record.trace(snapshot_dict(ev["sample"]))
                continue
            if ev.get("kind") == "_job":
                self.job_info = ev
                continue
            self.events.append(ev)
            if self.record is not None:
                self.record.event(ev)
            if self.zio is not None:
                self.zio.publish_event(ev)
            if self.on_event is not None:
                self.on_event(ev)

    def close(self) -> None:
        self._stop.set()
        self.outbox.ring()
        self._thread.join(timeout=5.0)
        self.flush()
        self._publish_state()


class Streamer:
    """One streamer instance on booted drivers. ``run`` blocks until the job ends (or ``until`` says so)."""

    def __init__(self, cell: CellConfig, drivers: Any, *, sim: Any = None, realtime: bool = False,
                 pace: float = 0.0, zenoh: bool = True, listen: list[str] | None = None,
                 connect: list[str] | None = None, record: RunRecord | None = None,
                 script: Callable[[Job, float], list] | None = None,
                 on_event: Callable[[dict[str, Any]], None] | None = None, overrun_limit: int = 5) -> None:
        self.cell, self.realtime = cell, realtime
        self.port, self.mailbox, self.outbox = CommandPort(), Mailbox(), Outbox()
        self.zio = None
        if zenoh:
            from ductpaint.service.zenoh_io import ZenohIO  # the session before any real-time thread

            self.zio = ZenohIO(cell, self.port, listen, connect, drivers=drivers)
        self.record = record
        # the full-rate joint log only when there is a record to keep it
        tape = Tape(len(cell.joints)) if record is not None else None
        self.io = IoThread(self.outbox, self.mailbox, record, self.zio, on_event, tape, cell.period_s,
                           list(cell.joint_names))
        self.job = Job(cell)
        clock = RealClock() if realtime else VirtualClock(pace=pace)
        self.cycle = Cycle(cell, drivers, self.job, clock, self.port, self.mailbox, self.outbox,
                           sim=None if realtime else sim, overrun_limit=overrun_limit, script=script, tape=tape)
        self.rt_report: str | None = None
        self.error: BaseException | None = None

    def run(self, until: Callable[[Job], bool], max_job_s: float,
            on_cycle: Callable[[Cycle], None] | None = None, every: int = 50) -> None:
        if not self.realtime:
            with GcPaused():
                self.cycle.run(until, max_job_s, on_cycle, every)
            return
        done = threading.Event()

        def control() -> None:
            rep = make_realtime()
            self.rt_report = rep.line()
            log.info(self.rt_report)
            self.outbox.post({"t": 0.0, "kind": "realtime", "granted": rep.granted, "refused": rep.refused})
            try:
                with GcPaused():
                    self.cycle.run(until, max_job_s)
            except BaseException as exc:  # reported by the caller's thread
                self.error = exc
            finally:
                undo_realtime()
                done.set()

        th = threading.Thread(target=control, name="ductpaint-cycle", daemon=True)
        th.start()
        while not done.wait(0.1):
            if on_cycle is not None:
                on_cycle(self.cycle)
        th.join()
        if self.error is not None:
            raise self.error

    def close(self) -> dict[str, Any]:
        """Stop the threads, close Zenoh and the record; returns the job summary with cycle figures."""
        self.io.close()
        summary = self.job.summary()
        summary["cycle"] = self.cycle.stats.figures()
        if self.rt_report:
            summary["realtime"] = self.rt_report
        if self.record is not None:
            summary["run_dir"] = str(self.record.folder)
            self.record.close(summary)
        if self.zio is not None:
            self.zio.close()
        return summary
