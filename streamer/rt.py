"""Real-time settings for the control thread: SCHED_FIFO, mlockall, CPU pinning, garbage collector off.

Each is attempted on the calling thread only and may be refused (no CAP_SYS_NICE, RLIMIT_RTPRIO or
RLIMIT_MEMLOCK too low, one CPU): :func:`make_realtime` returns what was and was not granted, and the
caller logs it in one line. Threads inherit the scheduling policy of the thread that creates them, so the
Zenoh session and every helper thread are created before this is called (DESIGN.md §3).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import os
from dataclasses import dataclass, field

MCL_CURRENT, MCL_FUTURE = 1, 2


@dataclass
class RtReport:
    granted: list[str] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)

    def line(self) -> str:
        ok = ", ".join(self.granted) or "nothing"
        no = "; ".join(self.refused)
        return f"real-time: granted {ok}" + (f"; not granted: {no}" if no else "")


def make_realtime(priority: int = 80, cpu: int | None = None, lock_memory: bool = True) -> RtReport:
    """Raise the calling thread to SCHED_FIFO ``priority``, lock memory, pin it to ``cpu`` (default: the last)."""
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
            rep.granted.append(f"CPU {target}")
        else:
            rep.refused.append("CPU pinning (one CPU only)")
    except (OSError, AttributeError) as exc:
        rep.refused.append(f"CPU pinning ({_why(exc)})")
    return rep


def undo_realtime() -> None:
    """Back to normal scheduling on the calling thread (end of a job, tests)."""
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
