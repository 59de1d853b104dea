"""Clocks for the cycle: absolute deadlines on the monotonic clock, or virtual time for lock-step runs.

``time.sleep`` takes a relative time, so a loop built on it drifts by its own compute time and by every
late wake-up. :class:`RealClock` sleeps until an absolute deadline with libc's
``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, …)`` (ctypes), the way a C control loop would.
:class:`VirtualClock` has the same interface and jumps straight to the deadline, so the same cycle code runs
as fast as the CPU allows and deterministically.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import os
import time

CLOCK_MONOTONIC = 1
TIMER_ABSTIME = 1


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _libc_nanosleep():
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.clock_nanosleep
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.POINTER(_Timespec)]
    fn.restype = ctypes.c_int
    return fn


_NANOSLEEP = _libc_nanosleep()


class RealClock:
    """Monotonic time [s] and sleeps to absolute deadlines."""

    virtual = False

    def now(self) -> float:
        return time.monotonic_ns() * 1e-9

    def sleep_until(self, deadline_s: float) -> None:
        """Return at (or after) the monotonic time ``deadline_s``; retried when a signal interrupts it."""
        if _NANOSLEEP is None:  # not glibc: the relative sleep is the best there is
            delay = deadline_s - self.now()
            if delay > 0:
                time.sleep(delay)
            return
        ns = int(deadline_s * 1e9)
        ts = _Timespec(ns // 1_000_000_000, ns % 1_000_000_000)
        while True:
            rc = _NANOSLEEP(CLOCK_MONOTONIC, TIMER_ABSTIME, ctypes.byref(ts), None)
            if rc != errno.EINTR:
                if rc != 0:
                    raise OSError(rc, os.strerror(rc))
                return


class VirtualClock:
    """Virtual time [s]: sleeping to a deadline sets the time to it, at once.

    ``pace`` > 0 keeps virtual time at most ``pace`` times faster than the wall clock (for watching a run
    or for commands from outside to land mid-job); 0 runs as fast as possible.
    """

    virtual = True

    def __init__(self, start_s: float = 0.0, pace: float = 0.0) -> None:
        self._t = start_s
        self.pace = pace
        self._wall0 = time.monotonic()
        self._t0 = start_s

    def now(self) -> float:
        return self._t

    def sleep_until(self, deadline_s: float) -> None:
        if deadline_s > self._t:
            self._t = deadline_s
        if self.pace > 0:
            wall_due = self._wall0 + (self._t - self._t0) / self.pace
            delay = wall_due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
