"""``ductpaint monitor``: a live terminal view of the cell service (state, progress, ring, gun, errors, cycle).

Subscribes to ``…/state`` and ``…/event`` and watches the ``…/alive`` token. It survives the service
restarting: when the token goes away or no state arrives for a while, the view says so and the session is
opened again (every second, bounded by ``--duration``). ``--once`` prints one view (or one JSON object with
``--json``) as soon as a state arrives and exits: 0, or 3 if no service answered within ``--timeout``.

Ctrl-C (SIGINT) and SIGTERM end it within a loop step plus :data:`CLOSE_S` (exit 130 and 143): the signal sets a
flag the loop waits on, rather than a KeyboardInterrupt raised wherever the interpreter happens to be, and a
Zenoh session is closed in a thread of its own that is waited for at most :data:`CLOSE_S` (on a loaded machine a
monitor once did not end within 20 s of its SIGINT).
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import json
import signal
import sys
import threading
import time
from typing import Any

from ductpaint.cli import COMMANDS, EXIT_NO_SERVICE, EXIT_OK, UsageError, emit_json
from ductpaint.cli.cmd import add_connection_args, connection
from ductpaint.service.operator import (
    NoService,
    SessionRefused,
    open_session,
    read_credentials,
)

STALE_S = 2.0  # no state for this long: the service is gone (it publishes at 25 Hz)
REOPEN_S = 1.0
CLOSE_S = 2.0  # a session's close is waited for this long; the process may end with it still closing


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("monitor", help=COMMANDS["monitor"])
    add_connection_args(p)
    p.add_argument("--once", action="store_true", help="show one state and exit")
    p.add_argument("--duration", type=float, metavar="S", help="exit after this many seconds")
    p.add_argument("--timeout", type=float, default=5.0, metavar="S", help="--once: wait this long for a state (5)")
    p.add_argument("--json", action="store_true", help="--once: print the state as one JSON object; "
                                                        "otherwise one JSON line per state and event")
    p.set_defaults(func=run)


class Watch:
    """The client session and what it saw; reopened when the service goes away."""

    def __init__(self, connect: list[str], prefix: str, creds: Any) -> None:
        self.connect, self.prefix, self.creds = connect, prefix, creds
        self.session: Any = None
        self.state: dict[str, Any] | None = None
        self.state_at = 0.0
        self.events: collections.deque[dict[str, Any]] = collections.deque(maxlen=8)
        self.alive = False
        self.restarts = 0
        self.problem: str | None = None
        self.lines: collections.deque[str] = collections.deque(maxlen=10000)  # --json stream
        self._lock = threading.Lock()
        self._subs: list[Any] = []
        self._seen_down = False

    def open(self) -> bool:
        try:
            self.session = open_session(self.connect, self.creds, timeout_ms=1000)
        except (NoService, SessionRefused) as exc:
            self.problem = str(exc)
            self.session = None
            return False
        s, p = self.session, self.prefix
        self._subs = [s.declare_subscriber(f"{p}/state", self._on_state),
                      s.declare_subscriber(f"{p}/event", self._on_event),
                      s.liveliness().declare_subscriber(f"{p}/alive", self._on_alive, history=True)]
        self.problem = None
        return True

    def close(self) -> None:
        """Let go of the session: undeclared and closed in a daemon thread, waited for at most CLOSE_S."""
        session, subs = self.session, self._subs
        self.session, self._subs = None, []
        if session is None:
            return

        def close() -> None:
            for sub in subs:
                with contextlib.suppress(Exception):  # the session may already be gone
                    sub.undeclare()
            with contextlib.suppress(Exception):
                session.close()

        t = threading.Thread(target=close, name="monitor-close", daemon=True)
        t.start()
        t.join(CLOSE_S)

    def _on_state(self, sample: Any) -> None:
        try:
            snap = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with self._lock:
            if self._seen_down:
                self.restarts += 1
                self._seen_down = False
            self.state, self.state_at, self.alive = snap, time.monotonic(), True
            self.lines.append(json.dumps({"state": snap}, separators=(",", ":")))

    def _on_event(self, sample: Any) -> None:
        try:
            ev = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with self._lock:
            self.events.append(ev)
            self.lines.append(json.dumps({"event": ev}, separators=(",", ":")))

    def _on_alive(self, sample: Any) -> None:
        import zenoh

        with self._lock:
            self.alive = sample.kind == zenoh.SampleKind.PUT
            if not self.alive:
                self._seen_down = True

    def stale(self) -> bool:
        return time.monotonic() - self.state_at > STALE_S

    def service_down(self) -> None:
        with self._lock:
            self.alive = False
            self._seen_down = True


def run(args: argparse.Namespace) -> int:
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"monitor: --duration {args.duration:g}: must be a positive number of seconds")
    if not args.timeout > 0:
        raise UsageError(f"monitor: --timeout {args.timeout:g}: must be a positive number of seconds")
    connect, prefix = connection(args)
    w = Watch(connect, prefix, read_credentials(args.credentials))
    stop = threading.Event()
    caught: list[int] = []

    def on_signal(signum: int, _frame: Any) -> None:
        caught.append(signum)
        stop.set()

    previous = {}
    if threading.current_thread() is threading.main_thread():
        previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        rc = _once(w, args, stop) if args.once else _live(w, args, stop)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        w.close()
    if caught:
        print("ductpaint: interrupted", file=sys.stderr)
        return 128 + caught[0]
    return rc


def _once(w: Watch, args: argparse.Namespace, stop: threading.Event) -> int:
    end = time.monotonic() + args.timeout
    while time.monotonic() < end and not stop.is_set():
        if w.session is None and not w.open():
            stop.wait(0.2)
            continue
        if w.state is not None:
            break
        stop.wait(0.05)
    if stop.is_set():
        return EXIT_OK  # run() says it was interrupted
    if w.state is None:
        msg = w.problem or f"no state from {w.prefix} within {args.timeout:g} s"
        if args.json:
            emit_json({"ok": False, "error": msg})
        print(f"ductpaint: monitor: {msg}", file=sys.stderr)
        return EXIT_NO_SERVICE
    if args.json:
        emit_json({"ok": True, "state": w.state, "events": list(w.events)})
    else:
        from rich.console import Console

        Console().print(render(w))
    return EXIT_OK


def _live(w: Watch, args: argparse.Namespace, stop: threading.Event) -> int:
    end = time.monotonic() + args.duration if args.duration else float("inf")
    next_open = 0.0

    def step() -> None:
        nonlocal next_open
        now = time.monotonic()
        if w.session is not None and w.state is not None and w.stale():
            w.service_down()
            w.close()  # a fresh session once the service is back
            next_open = now + REOPEN_S
        if w.session is None and now >= next_open:
            w.open()
            w.state_at = now  # give the new session time for a first state
            next_open = now + REOPEN_S

    if args.json:  # a line per state and event, for scripts
        while time.monotonic() < end and not stop.is_set():
            step()
            while w.lines:
                sys.stdout.write(w.lines.popleft() + "\n")
            sys.stdout.flush()
            stop.wait(0.1)
        return EXIT_OK
    from rich.live import Live

    with Live(render(w), refresh_per_second=5, screen=False) as live:
        while time.monotonic() < end and not stop.is_set():
            step()
            live.update(render(w))
            stop.wait(0.2)
    return EXIT_OK


def render(w: Watch):
    from rich.panel import Panel
    from rich.progress_bar import ProgressBar
    from rich.table import Table

    s = w.state or {}
    t = Table.grid(padding=(0, 2))
    t.add_column(style="bold")
    t.add_column()
    if w.session is None or not w.alive or w.state is None:
        why = w.problem or ("waiting for the service" if w.state is None else "service gone: waiting for it")
        t.add_row("service", f"[red]down[/] — {why}")
    else:
        t.add_row("service", f"[green]up[/] ({w.prefix})" + (f", restarted {w.restarts}×" if w.restarts else ""))
    state = s.get("state", "?")
    colour = {"running": "green", "fault": "red", "paused": "yellow", "stopped": "yellow"}.get(state, "cyan")
    t.add_row("state", f"[{colour}]{state}[/]")
    if s.get("plan"):
        prog = float(s.get("progress") or 0.0)
        t.add_row("plan", f"{s['plan']}  {s.get('plan_time_s') or 0:.1f} s  ({prog * 100:.1f}%)")
        t.add_row("", ProgressBar(total=1.0, completed=min(max(prog, 0.0), 1.0), width=50))
    if s.get("segment"):
        ring = f"ring {s['ring']} pass {s.get('pass')}" if s.get("ring") is not None else s["segment"]
        t.add_row("where", f"{ring}  ({s.get('rings_done', 0)} rings done)")
    t.add_row("speed", f"{s.get('speed_percent', 100):g} % override, rate {s.get('rate') or 0:.3f}")
    gun = s.get("gun") or {}
    t.add_row("gun", f"[green]on[/] {gun.get('flux_l_min', 0):.3f} L/min" if gun.get("on") else "off")
    fe = s.get("following_error_max") or {}
    if fe:
        t.add_row("following error", f"{fe.get('value', 0) * 1000:.3f} mm|mrad on {fe.get('joint')} "
                                     f"(job max {fe.get('job_max', 0) * 1000:.3f})")
    faults = s.get("faults") or []
    t.add_row("faults", "[red]" + "; ".join(f.get("text", "?") for f in faults) + "[/]" if faults else "none")
    if s.get("interrupted"):
        it = s["interrupted"]
        t.add_row("interrupted", f"[yellow]{it.get('plan')} at {it.get('plan_time_s')} s, rings done "
                                 f"{it.get('rings_done')}: enable, then resume[/]")
    c = s.get("cycle") or {}
    if c:
        t.add_row("cycle", f"{c.get('cycles', 0)} cycles, {c.get('overruns', 0)} overruns, compute "
                           f"{c.get('compute_ms', 0):.3f} ms, late {c.get('lateness_ms', 0):.3f} ms")
    for ev in list(w.events)[-5:]:
        t.add_row("event", _event_text(ev))
    return Panel(t, title="ductpaint monitor", expand=False)


def _event_text(ev: dict[str, Any]) -> str:
    kind = ev.get("kind")
    rest = {k: v for k, v in ev.items() if k not in ("kind", "t", "plan_time")}
    body = ", ".join(f"{k}={v}" for k, v in rest.items())
    return f"{ev.get('t', 0):8.2f} s  {kind}  {body}"[:110]
