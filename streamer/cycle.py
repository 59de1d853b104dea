"""The control cycle: fixed period, absolute deadlines, read → update → write → sync, overruns counted.

One cycle k at deadline t_k = t_0 + k·period::

    sleep_until(t_k) → fb = drivers.read(t_k) → out = job.update(inputs) → drivers.write(out)
                     → drivers.sync(t_k) → hand over snapshot, events, replies → [sim.step(t_k) in lock-step]

The same code runs in real time (:class:`ductpaint.streamer.clock.RealClock`, on a real-time thread) and in virtual
time (:class:`.clock.VirtualClock`, in lock-step with ``ductpaint.drivers.sim``). Nothing here waits on
Zenoh, disk or logging: the snapshot goes to a latest-value :class:`Mailbox`, events to an :class:`Outbox`,
replies to the :class:`CommandPort`. A cycle that ends after the next deadline is an overrun;
``overrun_limit`` overruns in a row are a fault (the job stops along the path, the gun closes).

No exception ends the loop. Each stage is guarded on its own, so SYNC and the heartbeat go out every cycle
whatever failed: a failing read, request, write, sync, hand-over or simulator step is a fault the job gets in
its next update (it stops along the path, the gun closes). When ``job.update`` itself raises, the cycle
holds the last setpoints with the gun closed for that cycle (the write still goes out), replies to the
commands it took that they were not done, and hands the job the fault when ``update`` works again; after
``cell.update_failure_cycles`` failures in a row it disables the drives. Every such fault names the stage
and the exception (type, message, where) in an event and in the state.
"""

from __future__ import annotations

import contextlib
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ductpaint.cell import CellConfig
from ductpaint.streamer.interface import Command, EventKind, Hardware, Inputs, Outputs, Reply, send_request
from ductpaint.streamer.job import Job
from ductpaint.streamer.mailbox import CommandPort, Mailbox, Outbox, Tape
from ductpaint.streamer.snapshot import Sample, state_dict

SNAPSHOT_PERIOD_S = 0.04  # 25 Hz state
TRACE_PERIOD_S = 0.2  # the run record's decimated state trace
OVERRUN_LIMIT = 5
STATS_WINDOW = 1 << 16
STATS_GUARD = 1 << 10  # rows a reader leaves out: 4 s of cycles at 4 ms, far longer than its copy takes


@dataclass
class CycleStats:
    """The cycle's timing figures: rings written by the cycle alone (single writer). Another thread reads them
    only through :meth:`window`, which copies the rows up to the count it read first and leaves out the
    oldest ``STATS_GUARD`` rows of the ring, the ones the cycle could overwrite during the copy."""

    period_s: float
    cycles: int = 0
    overruns: int = 0
    streak: int = 0
    worst_streak: int = 0
    compute_s: np.ndarray = field(default_factory=lambda: np.zeros(STATS_WINDOW))
    late_s: np.ndarray = field(default_factory=lambda: np.zeros(STATS_WINDOW))
    update_s: np.ndarray = field(default_factory=lambda: np.zeros(STATS_WINDOW))  # job.update alone
    sim_s: np.ndarray = field(default_factory=lambda: np.zeros(STATS_WINDOW))  # lock-step sim step (not compute)

    def record(self, compute: float, late: float, update: float) -> None:
        i = self.cycles % STATS_WINDOW
        self.compute_s[i] = compute
        self.late_s[i] = late
        self.update_s[i] = update
        self.cycles += 1

    def window(self, since: int = 0) -> dict[str, Any]:
        """Copies of the timed rows from cycle ``since`` on (at most the ring less its guard), with the counts."""
        end, overruns, worst = self.cycles, self.overruns, self.worst_streak  # the count first, then the rows
        n = max(0, min(end - since, STATS_WINDOW - STATS_GUARD))
        idx = np.arange(end - n, end) % STATS_WINDOW
        return {"cycles": end, "overruns": overruns, "worst_streak": worst, "compute_s": self.compute_s[idx],
                "late_s": self.late_s[idx], "update_s": self.update_s[idx]}

    def figures(self, since: int = 0) -> dict[str, Any]:
        return cycle_figures(self.period_s, self.window(since))

    def brief(self) -> tuple[int, int, float, float]:
        """The last cycle's figures for the 25 Hz snapshot, raw (see :func:`snapshot_dict`)."""
        if not self.cycles:
            return 0, self.overruns, 0.0, 0.0
        i = (self.cycles - 1) % STATS_WINDOW
        return self.cycles, self.overruns, float(self.compute_s[i]), float(self.late_s[i])


def cycle_figures(period_s: float, w: dict[str, Any]) -> dict[str, Any]:
    """The summary's cycle figures (ms) from a :meth:`CycleStats.window`."""
    def stat(a: np.ndarray) -> dict[str, float]:
        if not len(a):
            return {"p50": 0.0, "p99": 0.0, "max": 0.0}
        p50, p99 = np.percentile(a, [50, 99]) * 1e3
        return {"p50": float(p50), "p99": float(p99), "max": float(a.max() * 1e3)}
    return {"period_ms": period_s * 1e3, "cycles": w["cycles"], "overruns": w["overruns"],
            "worst_overrun_streak": w["worst_streak"], "compute_ms": stat(w["compute_s"]),
            "lateness_ms": stat(w["late_s"]), "update_ms": stat(w["update_s"])}


def snapshot_dict(sample: tuple[Any, ...]) -> dict[str, Any]:
    """The …/state payload from what the cycle handed over: (the job's sample, the cycle's brief figures
    [, the cycle's own faults, holding]). ``holding``: ``job.update`` is failing and the cycle holds the
    last setpoints with the gun closed; the state then says ``fault`` whatever the job's sample says."""
    job, (cycles, overruns, compute, late) = sample[0], sample[1]
    faults, holding = sample[2] if len(sample) > 2 else ((), False)
    out = state_dict(job)
    out["cycle"] = {"cycles": cycles, "overruns": overruns, "compute_ms": round(compute * 1e3, 4),
                    "lateness_ms": round(late * 1e3, 4)}
    if faults:
        out["faults"] = out["faults"] + list(faults)
    if holding:
        out["state"] = "fault"
        out["gun"] = {"on": False, "flux_l_min": 0.0}
    return out


def describe(stage: str, exc: BaseException) -> dict[str, str]:
    """What failed, for a fault: the stage, the exception's type and message, and where it was raised (the
    innermost frame, as package/module.py:line in function)."""
    tb = traceback.extract_tb(exc.__traceback__)
    where = ""
    if tb:
        f = tb[-1]
        parts = f.filename.replace("\\", "/").split("/")
        where = f"{'/'.join(parts[-2:])}:{f.lineno} in {f.name}"
    return {"stage": stage, "type": type(exc).__name__, "message": str(exc), "where": where}


def fault_text(d: dict[str, str]) -> str:
    return f"{d['stage']} raised {d['type']}: {d['message']}" + (f" ({d['where']})" if d["where"] else "")


class Cycle:
    """Runs a :class:`Job` against the drivers on a clock."""

    def __init__(self, cell: CellConfig, drivers: Hardware, job: Job, clock: Any, port: CommandPort,
                 mailbox: Mailbox, outbox: Outbox, sim: Any = None, overrun_limit: int = OVERRUN_LIMIT,
                 script: Callable[[Job, float], list[Command]] | None = None, tape: Tape | None = None) -> None:
        self.cell, self.drv, self.job, self.clock, self.sim = cell, drivers, job, clock, sim
        self.tape = tape
        self.port, self.mailbox, self.outbox = port, mailbox, outbox
        self.period_s = cell.period_s
        self.overrun_limit = overrun_limit
        self.script = script
        self.stats = CycleStats(self.period_s)
        self._snap_every = max(1, round(SNAPSHOT_PERIOD_S / self.period_s))
        self._trace_every = max(1, round(TRACE_PERIOD_S / self.period_s))
        self.k = 0
        self.t0 = 0.0
        self._bus_error: str | None = None
        self._overrun_fault: str | None = None
        self._cycle_error: str | None = None  # a hand-over or simulator step that failed: for the next update
        self._job_error: str | None = None  # job.update failed: handed to the job when update works again
        self.update_failures = 0  # job.update failures in a row
        self.update_failure_cycles = cell.update_failure_cycles
        self.faults: list[dict[str, str]] = []  # the cycle's own faults the job has not taken yet (state)
        self._fault_keys: set[tuple[str, str, str]] = set()
        # set from outside the cycle (the service's supervisor: a thread of the service died or stalled); the
        # job faults on it like on a bus error: it stops along the path and closes the gun
        self.health_fault: str | None = None
        self.last: Outputs | None = None

    def start(self) -> None:
        self.t0 = self.clock.now() + self.period_s
        self.k = 0
        if self.clock.virtual and hasattr(self.drv, "log_epoch"):
            # the CAN log in the virtual clock from here on, continuing from the boot's wall-clock stamps
            self.drv.log_epoch = time.time() - self.t0

    def deadline(self, k: int) -> float:
        return self.t0 + k * self.period_s

    def step(self) -> Outputs:
        """One cycle: wait for its deadline, then read → update → write → sync."""
        k = self.k
        deadline = self.deadline(k)
        clock = self.clock
        clock.sleep_until(deadline)
        woke = clock.now()
        t_job = k * self.period_s
        now = deadline if clock.virtual else woke
        fb = None
        try:
            fb = self.drv.read(now)
        except Exception as exc:  # a bus that fails is a fault of the job, never a crash of the loop
            self._bus_error = f"bus error on read: {fault_text(self._raise('read', exc))}"
        commands: list[Command] = []
        try:
            commands = self.port.drain()
            if self.script is not None:
                commands = self.script(self.job, t_job) + commands
        except Exception as exc:
            self._cycle_error = fault_text(self._raise("commands hand-over", exc))
        inp = Inputs(t=t_job, commands=commands,
                     cycle_fault=self._bus_error or self._overrun_fault or self._cycle_error or self.health_fault,
                     job_error=self._job_error)
        if fb is not None:
            inp.positions = fb.positions
            inp.following_error = fb.following_error
            inp.enabled = bool(fb.enabled)
            inp.faulted = bool(fb.faulted)
            inp.drive_events = fb.events
            inp.homing = fb.homing
        u0 = time.perf_counter()
        try:
            out = self.job.update(inp)
        except Exception as exc:
            out = self._hold(exc, commands, fb)
        else:
            if self.faults:  # the job took the faults in this update: they are in its state now
                self.update_failures = 0
                self._job_error = None
                self.faults.clear()
            elif self._fault_keys and not self.job.faults:  # reset: the next failure is an event again
                self._fault_keys.clear()
            self._bus_error = self._overrun_fault = self._cycle_error = None
        update = time.perf_counter() - u0
        # each step on its own: a request or a write that fails must not cost the SYNC and the heartbeat (the
        # drives would stop on their heartbeat consumers); sync() without a write holds the last setpoints
        # and closes the gun
        failed = []
        for req, joints in out.requests:
            try:
                send_request(self.drv, req, joints)
            except Exception as exc:
                failed.append(f"{req} request failed: {fault_text(self._raise(f'{req} request', exc))}")
        try:
            self.drv.write(out.positions, out.gun_on, out.flux_l_min)
        except Exception as exc:
            failed.append(f"write failed: {fault_text(self._raise('write', exc))}")
        try:
            self.drv.sync(now)
        except Exception as exc:
            failed.append(f"sync failed: {fault_text(self._raise('sync', exc))}")
        if failed:
            self._bus_error = "bus error on write: " + "; ".join(failed)
        try:
            self._hand_over(k, out)
        except Exception as exc:  # the threads around miss a snapshot or an event; the cycle goes on
            self._cycle_error = fault_text(self._raise("hand-over", exc))
        done = clock.now()
        if not clock.virtual:
            compute = done - woke
            self.stats.record(compute, woke - deadline, update)
            if done > self.deadline(k + 1):
                self.stats.overruns += 1
                self.stats.streak += 1
                self.stats.worst_streak = max(self.stats.worst_streak, self.stats.streak)
                if self.stats.streak >= self.overrun_limit:
                    self._overrun_fault = (f"cycle overrun: {self.stats.streak} cycles in a row ended after "
                                           f"their deadline ({self.period_s * 1e3:g} ms period)")
                if done > self.deadline(k + 10):  # far behind (a stall): restart the grid from now
                    self.t0 = done - (k + 1) * self.period_s
            else:
                self.stats.streak = 0
        else:
            self.stats.cycles += 1
        if self.sim is not None:
            # the simulated devices answer this cycle's frames (lock-step). They stand for hardware, so their
            # step is outside the controller's compute time; with a real clock it runs in the loop's idle time
            s0 = time.perf_counter()
            try:
                self.sim.step(now)
            except Exception as exc:
                self._cycle_error = fault_text(self._raise("simulator step", exc))
            if not clock.virtual:
                self.stats.sim_s[(self.stats.cycles - 1) % STATS_WINDOW] = time.perf_counter() - s0
        self.k = k + 1
        self.last = out
        return out

    def _raise(self, stage: str, exc: BaseException) -> dict[str, str]:
        """A fault of the cycle's own: an event (once per stage and exception type until the job has taken
        it) and an entry in the state. Returns the description."""
        d = describe(stage, exc)
        key = (stage, d["type"], d["where"])
        if key not in self._fault_keys:
            self._fault_keys.add(key)
            f = {"source": "cycle", "text": fault_text(d), "exception": d}
            self.faults.append(f)
            with contextlib.suppress(Exception):  # a broken outbox: the state still carries the fault
                self.outbox.post({"t": round(self.k * self.period_s, 6), "kind": "fault", **f})
        return d

    def _hold(self, exc: Exception, commands: list[Command], fb: Any) -> Outputs:
        """The outputs of a cycle whose ``job.update`` raised: the last setpoints, the gun closed, the commands
        taken this cycle answered as not done; the drives disabled after ``update_failure_cycles`` in a row."""
        self.update_failures += 1
        text = fault_text(self._raise("job.update", exc))
        self._job_error = f"the job's update failed: {text}"
        if self.last is not None:
            q = self.last.positions
        elif fb is not None:
            q = fb.positions
        else:
            q = self.drv.positions
        requests: list[tuple[str, tuple[str, ...] | None]] = []
        if self.update_failures == self.update_failure_cycles:
            requests.append(("disable", None))
            self._raise("job.update", RuntimeError(
                f"job.update failed {self.update_failures} cycles in a row: holding position with the gun "
                f"closed and disabling the drives (cell.update_failure_cycles = {self.update_failure_cycles})"))
        replies = [Reply(c.token, False, "fault", f"not done: {text}") for c in commands]
        return Outputs(q, False, 0.0, requests, replies, [])

    def _job_summary(self) -> dict | None:
        try:
            return self.job.summary()
        except Exception as exc:  # a job too broken to sum itself up: the cycle goes on (as for job.sample)
            self._raise("job.summary", exc)
            return None

    def _plan_rings(self) -> list[int] | None:
        prepared = self.job.prepared
        return None if prepared is None else [r.ring for r in prepared.plan.rings]

    def _plan_duration(self) -> float | None:
        prepared = self.job.prepared
        return None if prepared is None else prepared.plan.duration_s

    def _hand_over(self, k: int, out: Outputs) -> None:
        """Snapshot, events and replies to the threads around; never blocks."""
        outbox = self.outbox
        if any(ev["kind"] == EventKind.STATE for ev in out.events):
            # what the run records need of the job, handed over at each change of state (before the event that
            # tells of it), so that no other thread reads the job's fields
            outbox.post({"kind": "_job", "t": self.job.t, "summary": self._job_summary(),
                         "plan_rings": self._plan_rings(), "plan_duration_s": self._plan_duration()})
        for ev in out.events:
            outbox.post(ev)
        if self.tape is not None:  # the full-rate joint log: numbers into preallocated arrays
            self.tape.put(k * self.period_s, out.positions, self.job.q_act, out.gun_on, out.flux_l_min)
        holding = self.update_failures > 0
        state = "fault" if holding else self.job.state
        if out.replies:
            self.port.deliver(out.replies, state)
        else:
            self.port.last_state = state
        if k % self._snap_every == 0:
            # the raw sample only: the I/O thread makes the dict (snapshot_dict), outside the cycle
            try:
                sample = self.job.sample()
            except Exception as exc:  # a job too broken to describe itself: what the cycle knows, as a fault
                self._raise("job.sample", exc)
                holding = True
                n = len(out.positions)
                sample = Sample(k * self.period_s, "fault", None, None, None, 0.0, np.array(out.positions, float),
                                None, np.zeros(n), 0.0, False, 0.0, 0, (), None, self.cell.joint_names)
            snap = ((sample, self.stats.brief(), (tuple(self.faults), holding)) if self.faults or holding
                    else (sample, self.stats.brief()))
            self.mailbox.put(snap)
            if k % self._trace_every == 0:
                outbox.post({"kind": "_trace", "sample": snap})
            outbox.ring()  # the I/O thread publishes now, in this cycle's idle time
        elif out.events or self.faults:
            outbox.ring()

    def run(self, until: Callable[[Job], bool], max_job_s: float, on_cycle: Callable[[Cycle], None] | None = None,
            every: int = 50) -> None:
        """Cycle until ``until(job)`` or ``max_job_s`` of job time."""
        self.start()
        limit = int(max_job_s / self.period_s)
        while self.k < limit:
            self.step()
            if on_cycle is not None and self.k % every == 0:
                on_cycle(self)
            if until(self.job):
                break
