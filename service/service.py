"""The cell service: the streamer running for good, under systemd, with job records and resume after a crash.

What ``ductpaint run`` does, in order:

1. load the cell; look in its run folder for a job that did not end (the newest job folder whose journal has
   no ``end`` record: the service was killed, the PC lost power, or SIGTERM stopped it along the path);
2. boot the drives on the bus (or, with ``--sim``, the simulated drives and gun node in this process; they
   start where the interrupted job's last state record saw the arm);
3. open the Zenoh session and start the control cycle (real time); restore the interrupted job into it, so
   that ``status`` reports it and ``enable`` + ``resume`` paint on from the first ring not completed;
4. READY=1 to systemd; then every 0.1 s: WATCHDOG=1 if the cycle count moved and every thread of the service
   works, STATUS= when the job state changes;
5. on SIGTERM/SIGINT: stop along the path (the gun closes), wait until at rest, close the records, exit 0.

Every thread (the cycle, the command and stop-lane threads, the I/O thread that publishes and records) is
watched (``service/supervisor.py``). When one dies or stalls, the job faults on it (it stops along the path,
the gun closes; the state and STATUS= name the thread) and, once the arm is at rest, the service stops
feeding the watchdog: systemd restarts it, and the interrupted job resumes from its journal. Without a
watchdog (run from a shell) the service exits with status 1 instead.

Run records (one folder per job under the cell's ``run_dir``) are written from the I/O thread: a job's folder
opens at its ``start`` (or at the ``rewind`` of a resume) and closes when the job is done; the events before
the start (enable, load) are written into it first. A resumed job gets a new folder whose journal carries the
finished rings over and names the folder it resumes.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import hashlib
import json
import logging
import os
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ductpaint.cell import CellConfig
from ductpaint.cell.atomic import write_atomic
from ductpaint.plans.errors import PlanError
from ductpaint.plans.planfile import MANIFEST, load_plan
from ductpaint.service.runrecord import JOURNAL, RunRecord, read_journal
from ductpaint.service.sdnotify import Notifier, Watchdog, watchdog_interval_s
from ductpaint.service.supervisor import Problem, Supervisor
from ductpaint.streamer.cycle import cycle_figures
from ductpaint.streamer.errors import StreamerError
from ductpaint.streamer.prepared import prepare_plan
from ductpaint.streamer.snapshot import Sample

log = logging.getLogger("ductpaint.service")
# Overruns in a row that fault the job: the cycle's default on the bus; with --sim the simulated drives do not
# care, and a shared test machine stalls for tens of milliseconds now and then (DESIGN.md §3).
SIM_OVERRUN_LIMIT = 250
# With --sim the simulated drives are a thread of this process: a stalled machine starves them too. Their
# heartbeat consumers still stop the axes when the service dies, after this long at the least.
SIM_HEARTBEAT_TIMEOUT_S = 1.0
# ... and their feedback lags by the stall: their following-error windows are widened by this factor.
SIM_FE_WINDOW_SCALE = 5.0
STOP_TIMEOUT_S = 60.0  # longest wait for the arm to come to rest along the path on SIGTERM
AT_REST_STATES = ("idle", "ready", "stopped", "done", "fault", "paused")
MOVING_STATES = ("approach", "running", "pausing", "resuming", "stopping", "retracting", "rewinding", "enabling",
                 "homing", "jogging")


@dataclass
class Interrupted:
    """A job that did not end: where its record is and how far it got."""

    folder: Path
    header: dict[str, Any]
    rings: list[dict[str, Any]]  # ring records of the journal (complete or not)
    plan_time_s: float | None  # last plan time in the state trace
    q_act: list[float] | None  # last actual joint positions in the state trace

    @property
    def rings_done(self) -> list[int]:
        return [r["ring"] for r in self.rings if r.get("complete")]

    def info(self) -> dict[str, Any]:
        return {"run_dir": str(self.folder), "plan": self.header.get("plan"), "plan_dir": self.header.get("plan_dir"),
                "plan_time_s": self.plan_time_s, "rings_done": self.rings_done}


def _last_json_line(path: Path, max_bytes: int = 65536) -> dict[str, Any] | None:
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - max_bytes))
            lines = f.read().split(b"\n")
    except OSError:
        return None
    for raw in reversed(lines):
        try:
            obj = json.loads(raw)
        except (ValueError, UnicodeDecodeError):
            continue  # the last line may be cut by the crash
        if isinstance(obj, dict):
            return obj
    return None


def find_interrupted(run_dir: Path) -> Interrupted | None:
    """The newest job folder under ``run_dir`` whose journal has a job header and no end record."""
    try:
        folders = sorted((p for p in run_dir.iterdir() if (p / JOURNAL).is_file()), key=lambda p: p.name)
    except OSError:
        return None
    for folder in reversed(folders):
        records = read_journal(folder / JOURNAL)
        if not records or records[0].get("kind") != "job" or not records[0].get("service"):
            continue  # not a service job (a demo run, an unreadable journal): never resumed
        if any(r.get("kind") == "end" for r in records):
            return None  # the newest service job ended cleanly
        last = _last_json_line(folder / "state.jsonl") or {}
        return Interrupted(folder, records[0], [r for r in records if r.get("kind") == "ring"],
                           last.get("plan_time_s"), last.get("q_act"))
    return None


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


class _Record(RunRecord):
    """A job's run record; the state trace is flushed at every line, so a crash loses at most one."""

    def trace(self, snap: dict[str, Any]) -> None:
        before = self._next_trace
        super().trace(snap)
        if self._next_trace != before and self.error is None:
            try:
                self._trace.flush()
            except OSError as exc:  # a full disk: the record ends (the job stops), the I/O thread goes on
                self._failed(exc, self.folder / "state.jsonl")

    def abandon(self, summary: dict[str, Any]) -> None:
        """Close the files of a job that did not end (no end record: the next start offers to resume it)."""
        try:
            write_atomic(self.folder / "summary.json", (json.dumps(summary, indent=1, default=str) + "\n").encode())
        except OSError as exc:
            self._failed(exc, self.folder)
        self._close_files()


class JobRecords:
    """Opens and closes the per-job run records from the I/O thread's event callback (never from the cycle)."""

    def __init__(self, cell: CellConfig, root: Path, service_header: dict[str, Any]) -> None:
        self.cell, self.root, self.header = cell, root, service_header
        self.streamer: Any = None  # set once the streamer exists
        self.current: _Record | None = None
        self.pending: list[dict[str, Any]] = []  # events since the last job ended
        self.plan_dir: str | None = None
        self.resume_from: Interrupted | None = None
        self.closed: list[Path] = []
        self._lock = threading.Lock()

    def on_event(self, ev: dict[str, Any]) -> None:
        with self._lock:
            kind = ev.get("kind")
            if kind == "plan":
                self.plan_dir = ev.get("source")
            if kind == "job" and ev.get("action") == "start":
                self._close(abandon=True, summary=self._job_summary())
                self._open(resumes=None)
            elif kind == "rewind" and self.current is None:
                self._open(resumes=self.resume_from)
            if self.current is None:
                self.pending.append(ev)
                del self.pending[:-1000]
                return
            if kind == "state" and ev.get("state") == "done":
                self._close(abandon=False, summary=self._job_summary())

    def _job_summary(self) -> dict[str, Any]:
        """The job's summary as the cycle handed it over at its last change of state (this is the I/O thread:
        it reads no field of the job)."""
        return dict(self.streamer.io.job_info.get("summary") or {})

    def _open(self, resumes: Interrupted | None) -> None:
        info = self.streamer.io.job_info
        plan_name = (info.get("summary") or {}).get("plan")
        plan_dir = self.plan_dir or (resumes.header.get("plan_dir") if resumes else None)
        header = {**self.header, "service": True, "plan": plan_name,
                  "plan_dir": str(plan_dir) if plan_dir else None,
                  "started": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                  "t_start": info.get("t", 0.0)}
        if plan_dir and (Path(plan_dir) / MANIFEST).is_file():  # the manifest names and hashes the arrays
            header["plan_sha256"] = sha256(Path(plan_dir) / MANIFEST)
        if resumes is not None:
            header["resumes"] = str(resumes.folder)
        rec = _Record(self.root, plan_name or "job", header)
        if info.get("plan_rings") is not None:
            rec.journal.append({"kind": "plan", "rings": info["plan_rings"], "duration_s": info["plan_duration_s"]})
        if resumes is not None:
            for r in resumes.rings:
                if r.get("complete"):
                    rec.journal.append({**r, "carried": True})
        for ev in self.pending:
            rec.event(ev)
        self.pending = []
        self.current = rec
        self._t_start_cycle = self.streamer.cycle.stats.cycles
        self.streamer.io.record = rec

    def _close(self, abandon: bool, summary: dict[str, Any]) -> None:
        rec = self.current
        if rec is None:
            return
        self.streamer.io.record = None
        self.current = None
        stats = self.streamer.cycle.stats
        summary["cycle"] = cycle_figures(stats.period_s, stats.window())
        summary["run_dir"] = str(rec.folder)
        w = stats.window(getattr(self, "_t_start_cycle", 0))  # this job's cycles (a copy: the cycle goes on)
        if len(w["compute_s"]):
            np.savez(rec.folder / "cycles.npz", compute_s=w["compute_s"], late_s=w["late_s"],
                     period_s=np.array(stats.period_s))
        if abandon:
            summary["interrupted"] = True
            rec.abandon(summary)
        else:
            rec.close(summary)
        self.closed.append(rec.folder)

    def close(self, job_state: str) -> None:
        """At exit: a job that is not done stays resumable (no end record)."""
        with self._lock:  # the cycle has ended: the job's own summary is the last word
            self._close(abandon=job_state != "done", summary=self.streamer.job.summary())


def status_line(snap: dict[str, Any] | None, job: Sample | None) -> str:
    """The one-line STATUS= of sd_notify, from the cycle's latest sample (and its JSON, for progress and ring)."""
    if job is None:
        return "idle"
    st = job.state
    parts = [st]
    if job.prepared is not None:
        plan = job.prepared.plan
        parts.append(f"plan {plan.name}")
        if snap and snap.get("progress") is not None:
            parts.append(f"{snap['progress'] * 100:.0f}%")
        if snap and snap.get("ring") is not None:
            parts.append(f"ring {snap['ring']}{snap.get('pass') or ''}")
    if job.interrupted:
        parts.append("interrupted job: enable, then resume")
    if job.faults:
        parts.append("fault: " + job.faults[0]["text"])
    return ", ".join(parts)


class Service:
    """Signal handling, sd_notify and job records around one :class:`ductpaint.service.runner.Streamer`."""

    def __init__(self, cell: CellConfig, *, sim: bool, plan: str | None, run_dir: Path | None = None,
                 listen: list[str] | None = None, notifier: Notifier | None = None, can_log: bool = False,
                 open_control: str | None = None) -> None:
        self.cell, self.sim_mode, self.plan_arg, self.can_log = cell, sim, plan, can_log
        self.open_control = open_control  # said once the session is open: why anyone may send commands
        self.root = Path(run_dir) if run_dir else cell.run_dir
        self.listen = listen
        self.notifier = notifier or Notifier()
        self.watchdog = Watchdog(self.notifier, watchdog_interval_s())
        self.exit_now = False
        self.stop_requested: str | None = None
        self._stop_since = 0.0
        self._last_status = ""
        self._ready = False
        self.summary: dict[str, Any] = {}
        self.supervisor = Supervisor()
        self.failure: Problem | None = None  # a thread that died or stalled
        self.record_error: str | None = None  # the run record could not be written (said once)
        self._failed_since = 0.0
        self.watchdog_off = False  # set once the arm is at rest after a failure: systemd restarts the service

    # --- signals ---------------------------------------------------------------------------------------
    def install_signals(self) -> None:
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._on_signal)

    def _on_signal(self, signum: int, frame: Any) -> None:
        if self.stop_requested is None:
            self.stop_requested = signal.Signals(signum).name
            self._stop_since = time.monotonic()
        else:  # a second signal: leave now (the drives stop by their heartbeat consumers)
            self.exit_now = True

    # --- the run ---------------------------------------------------------------------------------------------
    def run(self) -> int:
        from ductpaint.service.runner import Streamer

        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StreamerError(f"{self.root}: cannot create the run folder: {exc.strerror or exc}") from None
        interrupted = find_interrupted(self.root)
        restore = self._restore_plan(interrupted) if interrupted else None
        stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%S")
        # every frame of the whole service run (the drivers keep one file per process): ~0.45 MB/s at 4 ms
        can_log = self.root / f"{stamp}-{self.cell.name}-can.log" if self.can_log else None
        self.notifier.status("booting the drives")
        rig, drivers = self._boot(can_log, interrupted if restore else None)
        header = {"cell": self.cell.name, "period_s": self.cell.period_s, "mode": "sim" if self.sim_mode else "bus",
                  "can_log": str(can_log) if can_log else None,
                  "valve_delays_s": [self.cell.gun.valve_on_delay_s, self.cell.gun.valve_off_delay_s]}
        self.records = JobRecords(self.cell, self.root, header)
        streamer = None
        try:
            cell = rig.cell if rig is not None else self.cell
            extra = {"overrun_limit": SIM_OVERRUN_LIMIT} if self.sim_mode else {}
            streamer = Streamer(cell, drivers, sim=None, realtime=True, zenoh=True, listen=self.listen,
                                on_event=self.records.on_event, **extra)
            self.records.streamer = streamer
            self.streamer = streamer
            if self.open_control:
                log.warning(self.open_control)
            if restore is not None:
                assert interrupted is not None
                prepared, s0 = restore
                streamer.job.restore(prepared, s0, interrupted.rings, interrupted.info())
                self.records.resume_from = interrupted
                self.records.plan_dir = interrupted.header.get("plan_dir")
                streamer.outbox.post({"t": 0.0, "kind": "restored", **interrupted.info(), "plan_time": s0})
                if self.plan_arg:
                    log.warning("--plan %s not loaded: the interrupted job %s is restored with its own plan %s "
                                "(stop it, then load the other plan)", self.plan_arg, interrupted.folder,
                                interrupted.header.get("plan_dir"))
            elif interrupted is not None:
                streamer.outbox.post({"t": 0.0, "kind": "restore_refused", **interrupted.info(),
                                      "reason": self._restore_error})
            if self.plan_arg and restore is None:
                self._load_at_start(streamer)
            self._watch_threads(streamer)
            streamer.run(lambda job: self.exit_now, max_job_s=1e12, on_cycle=self._tick)
        finally:
            self.supervisor.uninstall()
            if streamer is not None:
                state = streamer.job.state
                self.records.close(state)
                self.summary = streamer.close()
            self.notifier.stopping("stopped")
            if rig is not None:
                rig.close()
            else:
                drivers.close()
                self._bus.shutdown()
        return 1 if self.failure is not None else 0

    def _watch_threads(self, streamer: Any) -> None:
        sup = self.supervisor
        sup.install()
        sup.watch("ductpaint-cycle", None, lambda: streamer.cycle.k, counter=True)
        sup.watch("ductpaint-io", streamer.io._thread, lambda: streamer.io.beat_at)
        zio = streamer.zio
        for th in zio._threads:
            sup.watch(th.name, th, lambda name=th.name: zio.beats[name])

    _restore_error: str | None = None

    def _restore_plan(self, it: Interrupted) -> tuple[Any, float] | None:
        plan_dir = it.header.get("plan_dir")
        if not plan_dir:
            self._restore_error = "the interrupted job's journal names no plan folder"
            return None
        p = Path(plan_dir)
        want = it.header.get("plan_sha256")
        try:
            if want and sha256(p / MANIFEST) != want:
                self._restore_error = f"{p}: the plan changed since the job started (checksum differs)"
                return None
            plan = load_plan(p, self.cell)
        except (OSError, PlanError) as exc:
            self._restore_error = f"{p}: {exc}"
            return None
        prepared = prepare_plan(plan, self.cell, source=str(p))
        s0 = float(it.plan_time_s or 0.0)
        if it.q_act is not None:
            s0 = _nearest_on_path(prepared, np.asarray(it.q_act, dtype=float), s0)
        return prepared, s0

    def _boot(self, can_log: Path | None, interrupted: Interrupted | None):
        if self.sim_mode:
            from ductpaint.service.sim_rig import boot_sim

            q0 = interrupted.q_act if interrupted is not None and interrupted.q_act else None
            hb = self.cell.heartbeat
            cell = dataclasses.replace(
                self.cell,
                heartbeat=dataclasses.replace(hb, consumer_timeout_s=max(hb.consumer_timeout_s,
                                                                         SIM_HEARTBEAT_TIMEOUT_S)),
                joints=tuple(dataclasses.replace(j, following_error_window=j.following_error_window
                                                 * SIM_FE_WINDOW_SCALE) for j in self.cell.joints))
            rig = boot_sim(cell, can_log=can_log, realtime=True, initial_positions=q0)
            _raise_sim_thread(rig.sim)
            return rig, rig.drivers
        from ductpaint.drivers import Drivers, open_bus

        self._bus = open_bus(self.cell.bus)
        try:
            drv = Drivers(self.cell, self._bus, can_log=can_log)
            drv.boot(timeout_s=10.0)
        except BaseException:
            self._bus.shutdown()
            raise
        return None, drv

    def _load_at_start(self, streamer: Any) -> None:
        from ductpaint.service.zenoh_io import PlanReader

        # the folder named on the service's own command line: trusted like the cell file (no plans-folder rule)
        args, error = PlanReader(streamer.cell, None).read(self.plan_arg)
        if error is not None:
            raise StreamerError(f"--plan {self.plan_arg}: {error}")
        streamer.port.post("load", args)

    # --- every 0.1 s, in the main thread ------------------------------------------------------------------
    def _tick(self, cycle: Any) -> None:
        job = self._sample()
        if not self._ready and cycle.k > 0:
            self._ready = True
            self.notifier.ready(status_line(None, job))
        self._supervise(cycle, job)
        self._watch_record(job)
        if not self.watchdog_off:
            self.watchdog.beat(cycle.k)
        snap = self.streamer.io.last_state
        line = status_line(snap, job)
        if self._restore_error:
            line = f"{line}; interrupted job not restored: {self._restore_error}"
        if self.record_error is not None:
            line = f"{line}; {self.record_error}"
        if self.failure is not None:
            then = "watchdog stopped: restart due" if self.watchdog_off else "stopping along the path"
            line = f"{self.failure.text}; {then}: {line}"
        if self.stop_requested:
            line = f"stopping ({self.stop_requested}): {line}"
        if line != self._last_status:
            self._last_status = line
            self.notifier.status(line)
        if self.stop_requested and not self.exit_now:
            self._stop_step(job)

    def _sample(self) -> Sample | None:
        """The job as the cycle last handed it over (the mailbox): this thread reads no field of the job."""
        snap, _ = self.streamer.mailbox.take(-1)
        return snap[0] if snap else None

    def _watch_record(self, job: Sample | None) -> None:
        """A run record that cannot be written (a full disk) stops the job along the path, gun closed: a job
        whose journal cannot grow could not be resumed after a crash. Said once, in one line."""
        rec = self.records.current
        error = rec.error if rec is not None else None
        if error is None or error == self.record_error:
            return
        self.record_error = error
        log.error("%s: the job stops along the path; free the disk, then reset and start again", error)
        if job is not None and job.state in MOVING_STATES:
            self.streamer.port.post("stop")

    def _supervise(self, cycle: Any, job: Sample | None) -> None:
        """A thread that died or stalled faults the job (along the path, gun closed); once the arm is at rest
        the watchdog stops, so that systemd restarts the service (without a watchdog: leave, status 1)."""
        if self.failure is None:
            problem = self.supervisor.check()
            if problem is None:
                return
            self.failure, self._failed_since = problem, time.monotonic()
            log.error("%s: the job stops along the path, then the service must restart", problem.text)
            # a short text without the exception's message: the job reads "bus" in a cycle fault as a bus error
            cycle.health_fault = f"service thread {problem.thread} {problem.kind}: the service restarts"
        if self.watchdog_off:
            return
        at_rest = job is not None and job.state == "fault" and job.at_rest and not job.gun_on
        if at_rest or time.monotonic() - self._failed_since > STOP_TIMEOUT_S:
            self.watchdog_off = True
            log.error("watchdog stopped after %s", self.failure.text)
            if self.watchdog.interval_s is None:
                self.exit_now = True  # no systemd watchdog to restart us: leave, so that Restart= does

    def _stop_step(self, job: Sample | None) -> None:
        st = job.state if job is not None else "idle"
        if st in ("running", "pausing", "resuming", "retracting", "rewinding", "approach", "homing", "jogging"):
            self.streamer.port.post("stop")  # along the path; the gun closes
        elif st in AT_REST_STATES and (job is None or (job.at_rest and not job.gun_on)):
            self.exit_now = True
        if time.monotonic() - self._stop_since > STOP_TIMEOUT_S:
            log.error("the arm did not come to rest within %g s of %s: leaving", STOP_TIMEOUT_S,
                      self.stop_requested)
            self.exit_now = True


def _raise_sim_thread(sim: Any, priority: int = 70) -> None:
    """The simulated drives stand for hardware with its own loops: run their thread just below the cycle's
    priority where that is allowed, so that a busy machine does not make them lag (following errors)."""
    th = getattr(sim, "_thread", None)
    if th is None or th.native_id is None:
        return
    try:
        os.sched_setscheduler(th.native_id, os.SCHED_FIFO, os.sched_param(priority))
        log.info("simulated drives: SCHED_FIFO %d", priority)
    except (OSError, AttributeError) as exc:
        log.info("simulated drives at normal priority (%s)", exc)


def _nearest_on_path(prepared: Any, q: np.ndarray, s_hint: float, back_s: float = 1.0, ahead_s: float = 5.0
                     ) -> float:
    """The plan time near ``s_hint`` whose joint position is closest to ``q`` (the arm coasted on after the
    last trace record before it stopped)."""
    traj = prepared.traj
    end = prepared.plan.duration_s
    grid = np.arange(max(0.0, s_hint - back_s), min(end, s_hint + ahead_s), 0.004)
    if grid.size == 0:
        return min(max(s_hint, 0.0), end)
    d = [float(np.max(np.abs(traj.position(float(s)) - q))) for s in grid]
    return float(grid[int(np.argmin(d))])
