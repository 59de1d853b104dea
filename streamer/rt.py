"""Real-time settings for the control thread: SCHED_FIFO, mlockall, CPU pinning, CPU idle latency 0,
garbage collector off.

Each is attempted on the calling thread only and may be refused (no CAP_SYS_NICE, RLIMIT_RTPRIO or
RLIMIT_MEMLOCK too low, one CPU, no write access to /dev/cpu_dma_latency): :func:`make_realtime` returns
what was and was not granted, and the caller logs it in one line. Threads inherit the scheduling policy of
the thread that creates them, so the Zenoh session and every helper thread are created before this is
called (DESIGN.md §3).

CPU idle latency: while a process holds /dev/cpu_dma_latency open with 0 written to it, the kernel keeps
the CPUs out of deep idle states (the PM QoS interface cyclictest and tuned's latency profiles use). A
control thread that sleeps most of its 4 ms period otherwise wakes into a CPU (or, in a VM, a vCPU) that has
to come back from idle first: measured here, the cycle's compute p50 drops by about a fifth with it
(``python bench/bench_loop.py``). It is held until :func:`undo_realtime`.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import os
import struct
import threading
from dataclasses import dataclass, field

MCL_CURRENT, MCL_FUTURE = 1, 2
CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"
_latency_fd: int | None = None  # held open while the request stands
_latency_holders: set[int] = set()  # the threads that asked for it (released when the last one undoes)
_moved_threads: dict[int, set[int]] = {}  # threads moved off the control CPU -> their CPUs before
_control_threads: set[int] = set()  # threads in make_realtime's settings (never moved by another one)


@dataclass
class RtReport:
    granted: list[str] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)

    def line(self) -> str:
        ok = ", ".join(self.granted) or "nothing"
        no = "; ".join(self.refused)
        return f"real-time: granted {ok}" + (f"; not granted: {no}" if no else "")


def make_realtime(priority: int = 80, cpu: int | None = None, lock_memory: bool = True,
                  cpu_latency: bool = True, latency_device: str = CPU_LATENCY_DEVICE) -> RtReport:
    """Raise the calling thread to SCHED_FIFO ``priority``, lock memory, pin it to ``cpu`` (default: the last),
    and ask for CPU idle latency 0 (``latency_device``) until :func:`undo_realtime`."""
    rep = RtReport()
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))  # 0 = the calling thread (Linux)
        rep.granted.append(f"SCHED_FIFO {priority}")
    except (PermissionError, OSError, AttributeError) as exc:
        rep.refused.append(f"SCHED_FIFO {priority} ({_why(exc)}; set LimitRTPRIO= or run with CAP_SYS_NICE)")
    if lock_memory:
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
                err = ctypes.get_errno()
                raise OSError(err, os.strerror(err))
            rep.granted.append("mlockall")
        except OSError as exc:
            rep.refused.append(f"mlockall ({_why(exc)}; set LimitMEMLOCK=infinity)")
    try:
        cpus = sorted(os.sched_getaffinity(0))
        target = cpu if cpu is not None else cpus[-1]
        if len(cpus) > 1 or cpu is not None:
            os.sched_setaffinity(0, {target})
            _control_threads.add(threading.get_native_id())
            others = set(cpus) - {target}
            moved = _move_other_threads(others) if others else 0
            rep.granted.append(f"CPU {target}" + (f" to itself ({moved} other threads moved off it)" if moved else ""))
        else:
            rep.refused.append("CPU pinning (one CPU only)")
    except (OSError, AttributeError) as exc:
        rep.refused.append(f"CPU pinning ({_why(exc)})")
    if cpu_latency:
        why = _hold_cpu_latency(latency_device)
        if why is None:
            rep.granted.append("CPU idle latency 0")
        else:
            rep.refused.append(f"CPU idle latency 0 ({why}; the udev rule systemd/90-ductpaint-cpu-latency.rules "
                               f"gives the ductpaint group write access to {latency_device})")
    return rep


def _move_other_threads(cpus: set[int]) -> int:
    """Every other thread of this process (the I/O thread, Zenoh's runtime, the main thread) to ``cpus``, so
    that while the control thread sleeps nothing of ours runs on its CPU and evicts its caches (measured:
    compute p99 at 4 ms lower in six of six interleaved pairs). Threads they start later inherit it."""
    moved = 0
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return 0
    for tid in tids:
        if tid in _control_threads:
            continue
        try:
            before = os.sched_getaffinity(tid)
            os.sched_setaffinity(tid, cpus & before or cpus)
        except OSError:  # ended meanwhile, or not permitted
            continue
        _moved_threads.setdefault(tid, before)
        moved += 1
    return moved


def _restore_other_threads() -> None:
    _control_threads.discard(threading.get_native_id())
    if _control_threads:  # another control thread still runs: its CPU stays its own
        return
    for tid, before in _moved_threads.items():
        with contextlib.suppress(OSError):  # a thread that has ended
            os.sched_setaffinity(tid, before)
    _moved_threads.clear()


def _hold_cpu_latency(device: str) -> str | None:
    """Open ``device`` and write a 0 µs latency request (kept while the file stays open); None or why not."""
    global _latency_fd
    if _latency_fd is not None:
        _latency_holders.add(threading.get_ident())
        return None
    try:
        fd = os.open(device, os.O_WRONLY | os.O_CLOEXEC)
    except OSError as exc:
        return _why(exc)
    try:
        os.write(fd, struct.pack("=i", 0))  # a binary s32 in microseconds
    except OSError as exc:
        os.close(fd)
        return _why(exc)
    _latency_fd = fd
    _latency_holders.add(threading.get_ident())
    return None


def _release_cpu_latency() -> None:
    global _latency_fd
    _latency_holders.discard(threading.get_ident())
    if _latency_fd is not None and not _latency_holders:
        with contextlib.suppress(OSError):
            os.close(_latency_fd)
        _latency_fd = None


def undo_realtime() -> None:
    """Back to normal scheduling on the calling thread, the other threads back on every CPU, no CPU latency
    request (end of a job, tests)."""
    _release_cpu_latency()
    _restore_other_threads()
    with contextlib.suppress(PermissionError, OSError, AttributeError):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    with contextlib.suppress(OSError, AttributeError):
        os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))


class GcPaused:
    """Freeze the heap and disable the garbage collector for the duration of a job (a context manager)."""

    def __enter__(self) -> GcPaused:
        gc.collect()
        gc.freeze()
        self._was = gc.isenabled()
        gc.disable()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._was:
            gc.enable()
        gc.unfreeze()


def _why(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.errno is not None:
        return os.strerror(exc.errno)
    return str(exc) or type(exc).__name__
