"""The control cycle: fixed period, absolute deadlines, read → update → write → sync, overruns counted.

One cycle k at deadline t_k = t_0 + k·period::

    sleep_until(t_k) → fb = drivers.read(t_k) → out = job.update(inputs) → drivers.write(out)
                     → drivers.sync(t_k) → hand over snapshot, events, replies → [sim.step(t_k) in lock-step]

The same code runs in real time (:class:`streamer.clock.RealClock`, on a real-time thread) and in virtual
time (:class:`streamer.clock.VirtualClock`, in lock-step with ``drivers.sim``). Nothing here waits on
Zenoh, disk or logging: the snapshot goes to a latest-value :class:`Mailbox`, events to an :class:`Outbox`,
replies to the :class:`CommandPort`. A cycle that ends after the next deadline is an overrun;
``overrun_limit`` overruns in a row are a fault (the job stops along the path, the gun closes).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cell import CellConfig
from streamer.job import Command, Inputs, Job, Outputs, Sample, state_dict
from streamer.mailbox import CommandPort, Mailbox, Outbox
from streamer.runrecord import TRACE_PERIOD_S

SNAPSHOT_PERIOD_S = 0.04  # 25 Hz state
OVERRUN_LIMIT = 5
STATS_WINDOW = 1 << 16


@dataclass
class CycleStats:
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

    def figures(self) -> dict[str, Any]:
        n = min(self.cycles, STATS_WINDOW)
        c, w, u = self.compute_s[:n], self.late_s[:n], self.update_s[:n]
        def pct(a: np.ndarray, p: float) -> float:
            return float(np.percentile(a, p) * 1e3) if n else 0.0
        return {"period_ms": self.period_s * 1e3, "cycles": self.cycles, "overruns": self.overruns,
                "worst_overrun_streak": self.worst_streak,
                "compute_ms": {"p50": pct(c, 50), "p99": pct(c, 99), "max": float(c.max() * 1e3) if n else 0.0},
                "lateness_ms": {"p50": pct(w, 50), "p99": pct(w, 99), "max": float(w.max() * 1e3) if n else 0.0},
                "update_ms": {"p50": pct(u, 50), "p99": pct(u, 99), "max": float(u.max() * 1e3) if n else 0.0}}

    def brief(self) -> tuple[int, int, float, float]:
        """The last cycle's figures for the 25 Hz snapshot, raw (see :func:`snapshot_dict`)."""
        if not self.cycles:
            return 0, self.overruns, 0.0, 0.0
        i = (self.cycles - 1) % STATS_WINDOW
        return self.cycles, self.overruns, float(self.compute_s[i]), float(self.late_s[i])


def snapshot_dict(sample: tuple[Sample, tuple[int, int, float, float]]) -> dict[str, Any]:
    """The …/state payload from what the cycle handed over: (the job's sample, the cycle's brief figures)."""
    job, (cycles, overruns, compute, late) = sample
    out = state_dict(job)
    out["cycle"] = {"cycles": cycles, "overruns": overruns, "compute_ms": round(compute * 1e3, 4),
                    "lateness_ms": round(late * 1e3, 4)}
    return out


class Cycle:
    """Runs a :class:`Job` against the drivers on a clock."""

    def __init__(self, cell: CellConfig, drivers: Any, job: Job, clock: Any, port: CommandPort,
                 mailbox: Mailbox, outbox: Outbox, sim: Any = None, overrun_limit: int = OVERRUN_LIMIT,
                 script: Callable[[Job, float], list[Command]] | None = None) -> None:
        self.cell, self.drv, self.job, self.clock, self.sim = cell, drivers, job, clock, sim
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
        # set from outside the cycle (the service's supervisor: a thread of the service died or stalled); the
        # job faults on it like on a bus error: it stops along the path and closes the gun
        self.health_fault: str | None = None
        self.last: Outputs | None = None
        self.frames_sent = 0

    def start(self) -> None:
        self.t0 = self.clock.now() + self.period_s
        self.k = 0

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
            self._bus_error = f"bus error on read: {exc}"
        commands = self.port.drain()
        if self.script is not None:
            commands = self.script(self.job, t_job) + commands
        inp = Inputs(t=t_job, commands=commands,
                     cycle_fault=self._bus_error or self._overrun_fault or self.health_fault)
        if fb is not None:
            inp.positions = fb.positions
            inp.following_error = fb.following_error
            inp.enabled = bool(fb.enabled)
            inp.faulted = bool(fb.faulted)
            inp.drive_events = fb.events
        u0 = time.perf_counter()
        out = self.job.update(inp)
        update = time.perf_counter() - u0
        self._bus_error = self._overrun_fault = None
        # each step on its own: a request or a write that fails must not cost the SYNC and the heartbeat (the
        # drives would stop on their heartbeat consumers); sync() without a write holds the last setpoints
        failed = []
        for req, joints in out.requests:
            try:
                if req == "quick_stop":
                    self.drv.quick_stop(joints=list(joints) if joints else None)
                else:
                    getattr(self.drv, req)()
            except Exception as exc:
                failed.append(f"{req} request failed: {exc}")
        try:
            self.drv.write(out.positions, out.gun_on, out.flux_l_min)
        except Exception as exc:
            failed.append(f"write failed: {exc}")
        try:
            self.drv.sync(now)
        except Exception as exc:
            failed.append(f"sync failed: {exc}")
        if failed:
            self._bus_error = "bus error on write: " + "; ".join(failed)
        # hand-over: never blocks
        outbox = self.outbox
        for ev in out.events:
            outbox.post(ev)
        if out.replies:
            self.port.deliver(out.replies, self.job.state)
        else:
            self.port.last_state = self.job.state
        if k % self._snap_every == 0:
            # the raw sample only: the I/O thread makes the dict (snapshot_dict), outside the cycle
            snap = (self.job.sample(), self.stats.brief())
            self.mailbox.put(snap)
            if k % self._trace_every == 0:
                outbox.post({"kind": "_trace", "sample": snap})
            outbox.ring()  # the I/O thread publishes now, in this cycle's idle time
        elif out.events:
            outbox.ring()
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
            self.sim.step(now)
            if not clock.virtual:
                self.stats.sim_s[(self.stats.cycles - 1) % STATS_WINDOW] = time.perf_counter() - s0
        self.k = k + 1
        self.last = out
        return out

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
