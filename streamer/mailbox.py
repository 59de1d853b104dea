"""Hand-over between the cycle and the threads around it, never blocking the cycle.

- :class:`Mailbox`: the latest value only (the state snapshot); the cycle overwrites, the reader takes.
- :class:`Outbox`: events in order (a deque: append and popleft are atomic in CPython and never wait), and a
  doorbell: the cycle rings it after its hand-over, so the I/O thread runs right after a cycle, in the idle
  time before the next deadline, instead of at a random phase that can hold the GIL when the cycle wakes.
- :class:`CommandPort`: commands into the cycle through a bounded queue; the cycle takes what is there each
  cycle (at most :data:`MAX_PER_CYCLE`) and hands back replies, which wake the thread that asked.
"""

from __future__ import annotations

import itertools
import queue
import threading
from collections import deque
from typing import Any

from streamer.job import Command, Reply

MAX_QUEUED = 32
MAX_PER_CYCLE = 4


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
    __slots__ = ("event", "reply")

    def __init__(self) -> None:
        self.event = threading.Event()
        self.reply: Reply | None = None


class CommandPort:
    def __init__(self, maxsize: int = MAX_QUEUED) -> None:
        self._q: queue.Queue[Command] = queue.Queue(maxsize)
        self._tokens = itertools.count(1)
        self._waiters: dict[int, _Waiter] = {}
        self._lock = threading.Lock()
        self.last_state = "idle"

    # --- the side that asks (Zenoh thread, script, tests) --------------------------------------------------
    def submit(self, verb: str, args: dict[str, Any] | None = None, timeout_s: float = 5.0) -> Reply:
        """Queue a command and wait for the cycle's reply (never called from the cycle)."""
        token = next(self._tokens)
        w = _Waiter()
        with self._lock:
            self._waiters[token] = w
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

    def post(self, verb: str, args: dict[str, Any] | None = None) -> bool:
        """Queue a command without waiting for its reply (False if the queue is full)."""
        try:
            self._q.put_nowait(Command(verb, args or {}, 0))
            return True
        except queue.Full:
            return False

    # --- the cycle's side ------------------------------------------------------------------------------------
    def drain(self) -> list[Command]:
        out: list[Command] = []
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
                w = self._waiters.pop(r.token, None)
            if w is not None:
                w.reply = r
                w.event.set()
