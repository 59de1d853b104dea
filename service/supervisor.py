"""Someone watches every thread of the service: each reports liveness, the supervisor notices one that died
or stalled.

A watched thread is a :class:`threading.Thread` and a beat: a callable giving the monotonic time of its last
round (its loop stamps it) or, for the control cycle, a counter that grows while it runs. A thread that is no
longer alive, or whose beat has not moved for longer than its bound, is reported by :meth:`Supervisor.check`
with its name and, for a death, the exception that ended it (recorded by :func:`threading.excepthook`).

The service (``service/service.py``) acts on the report: it faults the job (the job stops along the path
and closes the gun), names the thread in the state and in STATUS=, and stops feeding systemd's watchdog once
the arm is at rest, so systemd restarts the service and the interrupted job resumes from its journal.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

# How long a thread may go without a round before it counts as stalled. The command thread may wait for a
# plan read (10 s) and then for the cycle's reply (5 s); the stop lane's thread for one reply (5 s); the I/O
# thread for a journal fsync or a Zenoh publication under congestion. The cycle's count moves every few
# milliseconds once it runs, but its first cycle comes after the real-time setup (mlockall of the whole
# process), which takes a second or more on a loaded machine; a stalled cycle stops the heartbeat and the
# drives stop by their consumers long before this bound anyway.
STALL_S = {"ductpaint-cycle": 5.0, "ductpaint-cmd": 30.0, "ductpaint-stoplane": 15.0, "ductpaint-io": 10.0}
DEFAULT_STALL_S = 10.0


@dataclass
class Watched:
    name: str
    thread: threading.Thread | None  # None: alive as long as its beat moves (the cycle, seen by its count)
    beat: Callable[[], float]  # time of the last round, or a counter
    bound_s: float
    counter: bool = False  # beat is a counter: stalled when it has not changed for bound_s
    _last_value: float | None = None
    _since: float = 0.0


class Supervisor:
    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self.watched: list[Watched] = []
        self.deaths: dict[str, str] = {}  # thread name -> the exception that ended it
        self._prev_hook = threading.excepthook

    def install(self) -> None:
        """Record why a thread died (the previous hook still prints the traceback to the log)."""
        threading.excepthook = self._excepthook

    def uninstall(self) -> None:
        if threading.excepthook == self._excepthook:
            threading.excepthook = self._prev_hook

    def _excepthook(self, args: threading.ExceptHookArgs) -> None:
        name = args.thread.name if args.thread is not None else "?"
        self.deaths[name] = f"{args.exc_type.__name__}: {args.exc_value}"
        self._prev_hook(args)

    def watch(self, name: str, thread: threading.Thread | None, beat: Callable[[], float],
              counter: bool = False, bound_s: float | None = None) -> None:
        bound = bound_s if bound_s is not None else STALL_S.get(name, DEFAULT_STALL_S)
        self.watched.append(Watched(name, thread, beat, bound, counter, None, self._clock()))

    def check(self) -> Problem | None:
        """The first thread that died or stalled; None while all of them work."""
        now = self._clock()
        for w in self.watched:
            if w.thread is not None and not w.thread.is_alive():
                why = self.deaths.get(w.thread.name)
                return Problem(w.name, "died", f"thread {w.name} died" + (f" ({why})" if why else ""))
            value = w.beat()
            if w.counter:
                if value != w._last_value:
                    w._last_value, w._since = value, now
                age = now - w._since
            else:
                age = now - value
            if age > w.bound_s:
                return Problem(w.name, "stalled", f"thread {w.name} stalled: no progress for {age:.1f} s "
                                                  f"(bound {w.bound_s:g} s)")
        return None


@dataclass(frozen=True)
class Problem:
    thread: str
    kind: str  # "died" | "stalled"
    text: str  # one line naming the thread and why
