"""``ductpaint jog --cell CELL``: a terminal jog pendant for the cell service (hold-to-run, ``cmd/jog``).

Keys: 1-9 and 0 pick joint j1..j10, s the nozzle along its spray axis, b the nozzle along the boom axis (Tab / n,
p: next, previous), ↑ or → jog it the positive way, ↓ or ← the negative way, + and - change the speed (10-100 % of
the jog speed), space stops, q quits. The view shows each joint's position, limits and homing state, and the
job's state.

A terminal reports key presses, not releases: a held key repeats (after its repeat delay, then some 30 times a
second). :class:`Pendant` therefore counts a key as held for :data:`FIRST_HOLD_S` after the first press (longer
than the usual repeat delay) and, once it repeats, for :data:`REPEAT_HOLD_S` after the last repeat. While held it
sends ``cmd/jog`` every :data:`SEND_S`; once released it sends nothing, and the job's deadman (0.2 s without a
jog) stops the axis, jerk-limited. Its logic takes key events and the time and returns the commands to send,
so it is tested without a terminal; :func:`run` adds the raw tty (termios) and the display (rich).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import select
import sys
import time
from dataclasses import dataclass, field
from typing import Any

from ductpaint.cell import CellConfig, load_cell
from ductpaint.cli import COMMANDS, EXIT_FAIL, EXIT_NO_SERVICE, EXIT_OK, UsageError
from ductpaint.cli.cmd import add_connection_args, cell_path

FIRST_HOLD_S = 0.6  # above a terminal's usual key-repeat delay (250-500 ms)
REPEAT_HOLD_S = 0.15  # a repeating key (about every 33 ms) is released when no repeat came for this long
SEND_S = 0.1  # the jog's repeat: well inside the job's 0.2 s deadman
SPEED_STEP = 10.0
ESCAPES = {b"\x1b[A": "up", b"\x1b[B": "down", b"\x1b[C": "right", b"\x1b[D": "left",
           b"\x1bOA": "up", b"\x1bOB": "down", b"\x1bOC": "right", b"\x1bOD": "left"}
SINGLE = {b"\t": "next", b"n": "next", b"p": "previous", b"+": "faster", b"=": "faster", b"-": "slower",
          b" ": "stop", b"q": "quit", b"\x03": "quit", b"\x04": "quit", b"s": "spray", b"b": "boom"}
AXES = ("spray", "boom")  # the nozzle jogs, after the joints in the pendant's list


def parse_keys(data: bytes) -> list[str]:
    """Key names in the bytes a raw terminal gave: arrows (both escape forms), digits, the single keys above;
    anything else is skipped."""
    keys, i = [], 0
    while i < len(data):
        seq = data[i:i + 3]
        if seq in ESCAPES:
            keys.append(ESCAPES[seq])
            i += 3
            continue
        ch = data[i:i + 1]
        if ch.isdigit():
            keys.append(ch.decode())
        elif ch in SINGLE:
            keys.append(SINGLE[ch])
        i += 1
    return keys


@dataclass
class Pendant:
    """The pendant without a terminal: :meth:`key` for each key event, :meth:`tick` for the command to send."""

    names: tuple[str, ...]
    joint: int = 0  # the joint picked, or len(names) + k for the nozzle along AXES[k]
    percent: float = 50.0
    direction: int = 0
    held_until: float = -1.0
    last_key: float = -1.0
    repeating: bool = False
    last_sent: float = -1.0
    message: str = ""
    sent: list[dict[str, Any]] = field(default_factory=list)

    def key(self, name: str, now: float) -> str | None:
        """One key event at ``now`` [s]; returns "stop" or "quit" when the pendant should send a stop or end."""
        if name in ("up", "right", "down", "left"):
            d = 1 if name in ("up", "right") else -1
            self.repeating = d == self.direction and now - self.last_key < FIRST_HOLD_S
            if d != self.direction:
                self.message = ""
            self.direction, self.last_key = d, now
            self.held_until = now + (REPEAT_HOLD_S if self.repeating else FIRST_HOLD_S)
            return None
        self.release()
        if name.isdigit():
            i = (int(name) - 1) % 10
            if i < len(self.names):
                self.joint = i
        elif name in AXES:
            self.joint = len(self.names) + AXES.index(name)
        elif name in ("next", "previous"):
            self.joint = (self.joint + (1 if name == "next" else -1)) % (len(self.names) + len(AXES))
        elif name in ("faster", "slower"):
            step = SPEED_STEP if name == "faster" else -SPEED_STEP
            self.percent = min(100.0, max(SPEED_STEP, self.percent + step))
        elif name in ("stop", "quit"):
            return name
        return None

    def release(self) -> None:
        self.direction, self.held_until, self.repeating = 0, -1.0, False

    def tick(self, now: float) -> dict[str, Any] | None:
        """The ``cmd/jog`` body to send at ``now``, or None (no key held, or sent less than SEND_S ago)."""
        if self.direction == 0:
            return None
        if now > self.held_until:
            self.release()  # let go: nothing more is sent, the job's deadman stops the axis
            return None
        if now - self.last_sent < SEND_S:
            return None
        self.last_sent = now
        target = ({"joint": self.names[self.joint]} if self.joint < len(self.names)
                  else {"axis": AXES[self.joint - len(self.names)]})
        body = {**target, "direction": self.direction, "speed_percent": self.percent}
        self.sent.append(body)
        return body

    def refused(self, error: str) -> None:
        """The service refused the jog: say why and send no more until the next key press."""
        self.message = error
        self.release()


def view(p: Pendant, cell: CellConfig, state: dict[str, Any] | None) -> Any:
    """What the terminal shows: per joint the position against its limits and the homing state; the job."""
    from rich.table import Table

    q = (state or {}).get("q_act") or [None] * len(cell.joints)
    homing = (state or {}).get("homing") or {}
    t = Table(title=f"ductpaint jog — {cell.name}: state {(state or {}).get('state', '?')}, "
                    f"speed {p.percent:.0f} %",
              caption=p.message or "1-0 joint, s/b nozzle, arrows jog, +/- speed, space stop, q quit")
    for col in ("", "joint", "position", "min", "max", "homing"):
        t.add_column(col, justify="right" if col in ("position", "min", "max") else "left")
    def mark(i: int) -> str:
        return ("▶ " + ("+" if p.direction > 0 else "-" if p.direction < 0 else "")) if i == p.joint else ""

    for i, j in enumerate(cell.joints):
        pos = "?" if q[i] is None else f"{q[i]:.4f} {j.unit}"
        t.add_row(mark(i), j.name, pos, f"{j.position_min:g}", f"{j.position_max:g}", homing.get(j.name, ""))
    for k, axis in enumerate(AXES):
        t.add_row(mark(len(cell.joints) + k), f"nozzle along the {axis} axis ({axis[0]})", "", "", "", "")
    return t


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("jog", help=COMMANDS["jog"])
    add_connection_args(p)
    p.add_argument("--speed", type=float, default=50.0, metavar="PCT", help="starting speed, 10-100 %% (50)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ductpaint.service.operator import (
        NoService,
        SessionRefused,
        open_session,
        read_credentials,
        send_command,
        service_alive,
    )

    if not 10.0 <= args.speed <= 100.0:
        raise UsageError(f"jog: --speed {args.speed:g}: must be 10-100 (% of each joint's jog speed)")
    if not sys.stdin.isatty():
        raise UsageError("jog: the pendant needs a terminal (stdin is not a tty)")
    path = cell_path(args.cell)
    cell = load_cell(path)
    connect = list(args.connect or cell.zenoh.listen or cell.zenoh.connect)
    prefix = cell.zenoh.prefix.rstrip("/")
    creds = read_credentials(args.credentials)
    try:
        session = open_session(connect, creds)
    except SessionRefused as exc:
        print(f"ductpaint: jog: {exc}", file=sys.stderr)
        return EXIT_FAIL
    except NoService as exc:
        print(f"ductpaint: jog: {exc}", file=sys.stderr)
        return EXIT_NO_SERVICE
    latest: dict[str, Any] = {}
    try:
        if not service_alive(session, prefix):
            print(f"ductpaint: jog: no ductpaint service for {prefix} at {', '.join(connect)}", file=sys.stderr)
            return EXIT_NO_SERVICE
        session.declare_subscriber(f"{prefix}/state",
                                   lambda s: latest.update(state=json.loads(s.payload.to_bytes())))
        pendant = Pendant(cell.joint_names, percent=args.speed)
        _loop(pendant, cell, latest, lambda verb, body: send_command(session, prefix, verb, body, 2.0))
    except NoService as exc:
        print(f"ductpaint: jog: {exc}", file=sys.stderr)
        return EXIT_NO_SERVICE
    finally:
        session.close()
    return EXIT_OK


def _loop(pendant: Pendant, cell: CellConfig, latest: dict[str, Any], send: Any) -> None:
    """The raw terminal: keys in (select, no blocking read), commands out, the view redrawn at 10 Hz."""
    import termios
    import tty

    from rich.live import Live

    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)  # keys as they come, no echo; Ctrl-C still reaches us as a key (ISIG off below)
        attrs = termios.tcgetattr(fd)
        attrs[3] &= ~termios.ISIG
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
        with Live(view(pendant, cell, latest.get("state")), refresh_per_second=10, transient=False) as live:
            while True:
                ready, _, _ = select.select([fd], [], [], 0.02)
                now = time.monotonic()
                if ready:
                    for k in parse_keys(os.read(fd, 64)):
                        action = pendant.key(k, now)
                        if action == "quit":
                            return
                        if action == "stop":
                            with contextlib.suppress(Exception):
                                send("stop", {})
                body = pendant.tick(now)
                if body is not None:
                    reply = send("jog", body)
                    if not reply.get("ok"):
                        pendant.refused(str(reply.get("error")))
                live.update(view(pendant, cell, latest.get("state")))
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)
