"""Hand-over between the cycle and the threads around it, never blocking the cycle.

- :class:`Mailbox`: the latest value only (the state snapshot); the cycle overwrites, the reader takes.
- :class:`Outbox`: events in order (a deque: append and popleft are atomic in CPython and never wait), and a
  doorbell: the cycle rings it after its hand-over, so the I/O thread runs right after a cycle, in the idle
  time before the next deadline, instead of at a random phase that can hold the GIL when the cycle wakes.
- :class:`CommandPort`: commands into the cycle through a bounded queue; the cycle takes what is there each
  cycle (at most :data:`MAX_PER_CYCLE`) and hands back replies, which wake the thread that asked. ``stop``,
  ``pause`` and ``retract`` have a lane of their own (:meth:`CommandPort.urgent`): never full, taken before
  the others and all at once, the same verb asked again while one waits joins it (a flood of stops is one).
"""

from __future__ import annotations

import itertools
import queue
import threading
from collections import deque
from typing import Any

from ductpaint.streamer.interface import Command, Reply

MAX_QUEUED = 32
MAX_PER_CYCLE = 4
STOP_LANE = ("stop", "pause", "retract")


class Mailbox:
    def __init__(self) -> None:
        self._value: Any = None
        self._seq = 0

    def put(self, value: Any) -> None:
        self._value = value
        self._seq += 1

    def take(self, seen: int) -> tuple[Any, int]:
        """The latest value and its sequence number, or (None, seen) if nothing new since ``seen``."""
        seq, value = self._seq, self._value
        return (value, seq) if seq != seen else (None, seen)


class Outbox:
    def __init__(self, maxlen: int = 100_000) -> None:
        self._q: deque[Any] = deque(maxlen=maxlen)
        self.posted = 0
        self._bell: queue.SimpleQueue[None] = queue.SimpleQueue()  # C: put never waits
        self._rung = False

    def post(self, item: Any) -> None:
        self._q.append(item)
        self.posted += 1

    def ring(self) -> None:
        """Wake the reader (never waits; at most one ring pending)."""
        if not self._rung:
            self._rung = True
            self._bell.put(None)

    def wait(self, timeout_s: float) -> bool:
        """The reader's side: wait for a ring (True) or ``timeout_s`` (False). Posts made before a ring are
        in the queue when this returns: a ring skipped because one was pending is covered by that one."""
        try:
            self._bell.get(timeout=timeout_s)
            rung = True
        except queue.Empty:
            rung = False
        self._rung = False
        return rung

    def drain(self) -> list[Any]:
        out = []
        q = self._q
        while q:
            out.append(q.popleft())
        return out


class _Waiter:
    __slots__ = ("event", "queued", "reply", "taken")

    def __init__(self, queued: int = 0) -> None:
        self.event = threading.Event()
        self.reply: Reply | None = None
        self.queued = queued  # the port's cycle count (drains) when the command was queued
        self.taken: int | None = None  # ... when the cycle took it (and the job acted on it, in that cycle)


class CommandPort:
    def __init__(self, maxsize: int = MAX_QUEUED) -> None:
        self._q: queue.Queue[Command] = queue.Queue(maxsize)
        self._tokens = itertools.count(1)
        self._waiters: dict[int, list[_Waiter]] = {}
        self._lock = threading.Lock()
        self._urgent: deque[Command] = deque()
        self._urgent_waiters: dict[int, list[_Waiter]] = {}  # waiters of queued urgent commands, for drain
        self.last_state = "idle"
        self.drains = 0  # one per cycle: the cycle count as the port sees it

    # --- the side that asks (Zenoh thread, script, tests) --------------------------------------------------
    def submit(self, verb: str, args: dict[str, Any] | None = None, timeout_s: float = 5.0) -> Reply:
        """Queue a command and wait for the cycle's reply (never called from the cycle)."""
        token = next(self._tokens)
        w = _Waiter()
        with self._lock:
            self._waiters[token] = [w]
        try:
            self._q.put_nowait(Command(verb, args or {}, token))
        except queue.Full:
            with self._lock:
                self._waiters.pop(token, None)
            return Reply(token, False, self.last_state, "busy: too many commands queued; try again")
        if not w.event.wait(timeout_s):
            with self._lock:
                self._waiters.pop(token, None)
            return Reply(token, False, self.last_state, f"no reply from the control cycle within {timeout_s:g} s")
        assert w.reply is not None
        return w.reply

    def urgent(self, verb: str, args: dict[str, Any] | None = None) -> _Waiter:
        """Queue a command of the stop lane without waiting (never refused); wait on the returned waiter's
        ``event`` for the reply. The same verb asked again before the cycle took it joins that command."""
        w = _Waiter(self.drains)
        with self._lock:  # deliver() takes the lock too: a waiter that joins is there when the reply comes
            last = self._urgent[-1] if self._urgent else None
            if last is not None and last.verb == verb and not args and not last.args:
                self._waiters[last.token].append(w)
                self._urgent_waiters[last.token].append(w)
                return w
            token = next(self._tokens)
            self._waiters[token] = [w]
            self._urgent_waiters[token] = [w]
            self._urgent.append(Command(verb, args or {}, token))
        return w

    def forget(self, w: _Waiter) -> None:
        """A waiter that gave up (its reply would come too late)."""
        with self._lock:
            for lst in self._waiters.values():
                if w in lst:
                    lst.remove(w)

    def post(self, verb: str, args: dict[str, Any] | None = None) -> bool:
        """Queue a command without waiting for its reply (False if the queue is full)."""
        try:
            self._q.put_nowait(Command(verb, args or {}, 0))
            return True
        except queue.Full:
            return False

    # --- the cycle's side ------------------------------------------------------------------------------------
    def drain(self) -> list[Command]:
        """This cycle's commands: every one of the stop lane first, then at most MAX_PER_CYCLE others."""
        self.drains += 1
        out: list[Command] = []
        urgent = self._urgent
        if urgent:
            with self._lock:  # brief: held only by urgent(), forget() and deliver(), never across a wait
                while urgent:
                    c = urgent.popleft()
                    for w in self._urgent_waiters.pop(c.token, ()):
                        w.taken = self.drains
                    out.append(c)
        if not self._q.queue:  # the usual case, without the lock and the Empty exception; a command queued
            return out         # at this instant is taken in the next cycle
        for _ in range(MAX_PER_CYCLE):
            try:
                out.append(self._q.get_nowait())
            except queue.Empty:
                break
        return out

    def deliver(self, replies: list[Reply], state: str) -> None:
        self.last_state = state
        for r in replies:
            if r.token == 0:
                continue
            with self._lock:
                waiting = self._waiters.pop(r.token, ())
            for w in waiting:
                w.reply = r
                w.event.set()
