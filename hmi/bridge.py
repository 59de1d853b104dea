"""The operator's screen's side of Zenoh: a client session to the cell service, as ``ductpaint monitor`` has.

It subscribes to ``…/state`` and ``…/event`` and watches the ``…/alive`` token. Zenoh's callbacks only parse
and store (latest state, the last events) and wake the web server's loop; nothing here can make the service
wait: the session is a client of the service's Zenoh, the state is published with congestion control DROP, and
a screen that falls behind loses states, never the service's time. When the token goes away or no state came
for :data:`STALE_S`, the link is "disconnected" and a keeper thread opens a fresh session every
:data:`REOPEN_S` until the service is back.

Whether this screen may command is asked of the service, not guessed from a user name: on every new session
the keeper sends ``status`` (a ``cmd/`` key): a reply means the identity may send commands; no reply while the
``…/alive`` token is there means the service's access control dropped it (the monitor identity).

The film (:mod:`ductpaint.hmi.film`) is worked out in a thread of its own, fed from the callbacks through a
queue: a ring's deposit or a plan's FK never holds up the states.
"""

from __future__ import annotations

import collections
import contextlib
import json
import math
import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ductpaint.hmi.film import FilmView
from ductpaint.service.operator import NoService, SessionRefused, open_session, send_command

STALE_S = 2.0  # no state for this long: the service is gone (it publishes at 25 Hz)
REOPEN_S = 1.0
PROBE_TIMEOUT_S = 2.0
EVENTS_KEPT = 500


def _null(constant: str) -> None:
    """NaN and ±Infinity in a payload (Python's json writes them) become null: the browser's JSON has none."""
    return None


def _number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


class Role:
    UNKNOWN, OPERATOR, MONITOR = "unknown", "operator", "monitor"


class Bridge:
    """The client session, what it saw, and the film of the job; ``notify`` is called (from Zenoh's threads or
    the keeper's) whenever something changed: it must not block."""

    def __init__(self, connect: list[str], prefix: str, creds: Any, plans_dir: Path | None,
                 valve_delays_s: tuple[float, float] = (0.0, 0.0), notify: Callable[[], None] = lambda: None) -> None:
        self.connect, self.prefix, self.creds, self.plans_dir = connect, prefix, creds, plans_dir
        self.valve_delays_s = valve_delays_s  # the cell's: the film's strokes start and end where the valve did
        self.notify = notify
        self.session: Any = None
        self.state: dict[str, Any] | None = None
        self.state_seq = 0  # counts the states received
        self.state_at = 0.0
        self.events: collections.deque[tuple[int, dict[str, Any]]] = collections.deque(maxlen=EVENTS_KEPT)
        self.event_seq = 0
        self.alive = False
        self.role = Role.UNKNOWN
        self.problem: str | None = "connecting"
        self.film_view: FilmView | None = None
        self.film_data: dict[str, Any] | None = None  # what the page gets: layout, film, rings' status
        self.film_seq = 0
        self._plan_name: str | None = None  # the plan the film is of (or failed to open)
        self._plan_sources: dict[str, str] = {}  # plan name → folder, from the service's plan events
        self._lock = threading.Lock()
        self._subs: list[Any] = []
        self._work: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._keep, name="hmi-zenoh", daemon=True),
                         threading.Thread(target=self._film_worker, name="hmi-film", daemon=True)]

    def start(self) -> None:
        for th in self._threads:
            th.start()

    def close(self) -> None:
        self._stop.set()
        self._work.put(("stop", None))
        for th in self._threads:
            if th.is_alive():
                th.join(5.0)
        self._close_session()

    @property
    def connected(self) -> bool:
        return self.session is not None and self.alive and self.state is not None and \
            time.monotonic() - self.state_at <= STALE_S

    # --- the session -------------------------------------------------------------------------------------------
    def _open(self) -> bool:
        try:
            session = open_session(self.connect, self.creds, timeout_ms=1000)
        except (NoService, SessionRefused) as exc:
            self.problem = str(exc)
            return False
        p = self.prefix
        self.session = session
        self._subs = [session.declare_subscriber(f"{p}/state", self._on_state),
                      session.declare_subscriber(f"{p}/event", self._on_event),
                      session.liveliness().declare_subscriber(f"{p}/alive", self._on_alive, history=True)]
        self.problem = "waiting for the service's state"
        return True

    def _close_session(self) -> None:
        s, self.session = self.session, None
        if s is None:
            return
        for sub in self._subs:
            with contextlib.suppress(Exception):  # the session may already be gone
                sub.undeclare()
        self._subs = []
        with contextlib.suppress(Exception):
            s.close()

    def _keep(self) -> None:
        """Opens the session, notices the service going away, reopens; asks the service for the role."""
        next_open = 0.0
        probed = False
        while not self._stop.is_set():
            now = time.monotonic()
            if self.session is not None and (self.state is not None or now - self.state_at > 3 * STALE_S) \
                    and now - self.state_at > STALE_S:
                self.alive = False
                self.problem = "no state from the service: disconnected, reconnecting"
                self._close_session()  # a fresh session once the service is back
                next_open = now + REOPEN_S
                probed = False
                self.notify()
            if self.session is None and now >= next_open:
                if self._open():
                    self.state_at = time.monotonic()  # give the new session time for a first state
                next_open = now + REOPEN_S
                self.notify()
            if self.session is not None and not probed and self.connected:
                probed = self._probe()
            self._stop.wait(0.1)

    def _probe(self) -> bool:
        """Ask the service whether this identity may command; True once it is decided for this session.

        Once an operator, always one in this process (the credentials do not change): a status that got no reply
        (a busy service) must not take the stop button off the operator's page."""
        try:
            send_command(self.session, self.prefix, "status", {}, PROBE_TIMEOUT_S)
            role = Role.OPERATOR
        except NoService:
            if not self.alive:
                return False
            role = Role.OPERATOR if self.role == Role.OPERATOR else Role.MONITOR
        except Exception:  # the session closed under the query: ask again
            return False
        if role != self.role:
            self.role = role
            self.notify()
        return True

    def command(self, verb: str, args: dict[str, Any], timeout_s: float) -> dict[str, Any]:
        """One command to the service and its reply (blocking: call it from a worker thread)."""
        session = self.session
        if session is None or not self.alive:
            raise NoService(f"disconnected from the service ({self.problem})")
        return send_command(session, self.prefix, verb, args, timeout_s)

    # --- Zenoh's callbacks: parse, store, hand over -------------------------------------------------------------
    def _on_state(self, sample: Any) -> None:
        try:
            snap = json.loads(sample.payload.to_bytes(), parse_constant=_null)
        except ValueError:
            return
        if not isinstance(snap, dict):
            return
        with self._lock:
            self.state, self.state_at, self.alive = snap, time.monotonic(), True
            self.state_seq += 1
            self.problem = None
        self._work.put(("state", snap))
        self.notify()

    def _on_event(self, sample: Any) -> None:
        try:
            ev = json.loads(sample.payload.to_bytes(), parse_constant=_null)
        except ValueError:
            return
        if not isinstance(ev, dict):
            return
        with self._lock:
            self.event_seq += 1
            self.events.append((self.event_seq, ev))
        self._work.put(("event", ev))
        self.notify()

    def _on_alive(self, sample: Any) -> None:
        import zenoh

        self.alive = sample.kind == zenoh.SampleKind.PUT
        if not self.alive:
            self.problem = "the service's …/alive token went away: disconnected, reconnecting"
        self.notify()

    def events_after(self, seq: int) -> list[tuple[int, dict[str, Any]]]:
        with self._lock:
            return [(k, e) for k, e in self.events if k > seq]

    # --- the film -----------------------------------------------------------------------------------------------
    def _film_worker(self) -> None:
        last_status: dict[int, str] = {}
        while True:
            kind, obj = self._work.get()
            if kind == "stop":
                return
            try:
                if kind == "event":
                    if obj.get("kind") == "plan" and obj.get("plan") and obj.get("source"):
                        self._plan_sources[str(obj["plan"])] = str(obj["source"])
                    elif obj.get("kind") == "job" and obj.get("action") == "start":
                        self._plan_name = None  # a new job: its film starts from a bare wall
                    elif obj.get("kind") == "ring_done" and self.film_view is not None:
                        self.film_view.ring_done(obj.get("ring"), bool(obj.get("complete")))
                    elif obj.get("kind") == "gun" and self.film_view is not None and _number(obj.get("t")):
                        self.film_view.gun_event(obj["t"], bool(obj.get("on")),
                                                 obj["flux_l_min"] if _number(obj.get("flux_l_min")) else 0.0)
                    continue
                changed = self._follow_plan(obj)
                v = self.film_view
                if v is not None:
                    if v.add_state(obj) and v.update():
                        self.film_data = {**self.film_data, "film": v.film(), "note": v.note}
                        changed = True
                    status = v.ring_status(obj)
                    if status != last_status:
                        last_status = status
                        self.film_data = {**self.film_data, "status": {str(k): s for k, s in status.items()}}
                        changed = True
                if changed:
                    self.film_seq += 1
                    self.notify()
            except Exception as exc:  # one bad state costs its film update, never the screen
                self.film_data = {**(self.film_data or {}), "note": f"film: {type(exc).__name__}: {exc}"}

    def _follow_plan(self, state: dict[str, Any]) -> bool:
        """Open the plan the job has, once: from the folder the service's plan event named, else the cell's
        plans folder under the plan's name."""
        name = state.get("plan")
        if self.film_data is not None and name == self._plan_name:
            return False
        self._plan_name = name
        self.film_view = None
        if name is None:
            self.film_data = {"layout": None, "film": None, "status": {}, "note": "no plan loaded"}
            return True
        folder = self._plan_sources.get(name) or (str(self.plans_dir / name) if self.plans_dir else None)
        if folder is None:
            self.film_data = {"layout": None, "film": None, "status": {},
                              "note": f"plan {name}: its folder is not known here (no plans_dir)"}
            return True
        try:
            self.film_view = FilmView.open(folder, self.valve_delays_s)
        except Exception as exc:
            self.film_data = {"layout": None, "film": None, "status": {},
                              "note": f"plan {name}: cannot be read here ({folder}): {exc}"}
            return True
        if self.film_view.plan.name != name:
            self.film_data = {"layout": None, "film": None, "status": {},
                              "note": f"plan {name}: {folder} holds plan {self.film_view.plan.name!r}"}
            self.film_view = None
            return True
        self.film_data = {"layout": self.film_view.layout, "film": None, "status": {}, "note": self.film_view.note}
        return True
