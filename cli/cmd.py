"""``ductpaint cmd VERB [ARG] [--json]``: send one command to the cell service over Zenoh.

Verbs: enable, disable, load PLAN, start, pause, resume, stop, retract, speed PCT, reset [JOINT], status, home
[JOINT|all] (follows the homing's progress events until it ends; exit 1 if a joint failed). ``load``
takes a plan folder here (sent as its absolute path) or a name in the service's plans folder (``plans_dir``
of its cell.yaml; the service loads plans from there only).

Exit status: 0 done; 1 refused (by the job, with its reason; or the session was refused: wrong user or
password); 2 bad input (unknown verb, missing or malformed argument, unreadable credentials); 3 no service
(nothing listens, no ``…/alive`` token, or no reply in time).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import queue
import sys
import time
from pathlib import Path
from typing import Any

from ductpaint.cell import load_cell
from ductpaint.cli import COMMANDS, EXIT_FAIL, EXIT_NO_SERVICE, EXIT_OK, UsageError, emit_json
from ductpaint.service.operator import (
    NoService,
    SessionRefused,
    open_session,
    read_credentials,
    send_command,
    service_alive,
)
from ductpaint.streamer.interface import VERBS

DEFAULT_CELL = "/etc/ductpaint/cell.yaml"
CELL_ENV = "DUCTPAINT_CELL"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("cmd", help=COMMANDS["cmd"])
    p.add_argument("verb", help=f"one of: {', '.join(VERBS)}")
    p.add_argument("arg", nargs="?", help="load: plan folder; speed: percent (10-120); reset: one joint; "
                                         "home: one joint or all (the default)")
    add_connection_args(p)
    p.add_argument("--timeout", type=float, default=8.0, metavar="S", help="seconds to wait for the reply (8)")
    p.add_argument("--json", action="store_true", help="print the reply as one JSON object")
    p.set_defaults(func=run)


def add_connection_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cell", help=f"cell configuration: endpoints and key prefix (default: ${CELL_ENV}, else "
                                  f"{DEFAULT_CELL}, else ./config/cell.yaml)")
    p.add_argument("--connect", metavar="ENDPOINT", action="append",
                   help="service endpoint instead of the cell's zenoh.listen (repeatable)")
    p.add_argument("--credentials", metavar="FILE",
                   help="file with one line 'user:password' ($DUCTPAINT_CREDENTIALS, ~/.config/ductpaint/credentials)")


def cell_path(given: str | None) -> str:
    """The cell file that names the local service, looked up as the service is started: ``--cell``, else
    ``$DUCTPAINT_CELL``, else the installed /etc/ductpaint/cell.yaml, else the checkout's ./config/cell.yaml
    (what ``ductpaint run --cell config/cell.yaml`` uses; said on stderr, since it is a guess)."""
    if given:
        return given
    if os.environ.get(CELL_ENV):
        return os.environ[CELL_ENV]
    if Path(DEFAULT_CELL).exists():
        return DEFAULT_CELL
    local = Path("config") / "cell.yaml"
    if local.is_file():
        print(f"ductpaint: note: no --cell, ${CELL_ENV} or {DEFAULT_CELL}: using {local}", file=sys.stderr)
        return str(local)
    raise UsageError(f"no cell file: pass --cell CELL or set ${CELL_ENV} (neither {DEFAULT_CELL} nor "
                     f"./{local} exists)")


def endpoints(cell, given: list[str] | None) -> tuple[list[str], str]:
    """The service's endpoints (``--connect``, else the cell's zenoh.listen, else its zenoh.connect) and key
    prefix."""
    return list(given or cell.zenoh.listen or cell.zenoh.connect), cell.zenoh.prefix.rstrip("/")


def connection(args: argparse.Namespace) -> tuple[list[str], str]:
    path = cell_path(args.cell)
    connect, prefix = endpoints(load_cell(path), args.connect)
    if not connect:
        raise UsageError(f"{path}: zenoh.listen names no endpoint to connect to; use --connect ENDPOINT")
    return connect, prefix


def parse_args(verb: str, arg: str | None) -> dict[str, Any]:
    """The JSON body of a verb, checked here so that bad input never reaches the service."""
    if verb not in VERBS:
        raise UsageError(f"cmd: unknown verb {verb!r}; verbs: {', '.join(VERBS)}")
    if verb == "load":
        if not arg:
            raise UsageError("cmd load: needs a plan folder: ductpaint cmd load PLAN")
        p = Path(arg).expanduser()
        if not p.is_absolute() and not p.exists():
            return {"plan": arg}  # a plan in the service's plans folder (relative paths resolve there)
        if not (p / "manifest.yaml").is_file():
            raise UsageError(f"cmd load: {arg}: not a plan folder (no manifest.yaml)")
        return {"plan": str(p.resolve())}
    if verb == "speed":
        if arg is None:
            raise UsageError("cmd speed: needs a percentage: ductpaint cmd speed 80")
        try:
            pct = float(arg.rstrip("%"))
        except ValueError:
            raise UsageError(f"cmd speed: {arg!r} is not a number (a percentage from 10 to 120)") from None
        if not math.isfinite(pct) or not 10.0 <= pct <= 120.0:
            raise UsageError(f"cmd speed: {arg} is outside 10-120 %")
        return {"percent": pct}
    if verb == "home":
        return {} if arg in (None, "all") else {"joint": arg}  # the service names the joints with homing
    if verb == "jog":
        raise UsageError("cmd jog: hold-to-run needs a client that repeats it while a key is held: "
                         "ductpaint jog --cell CELL (the terminal pendant)")
    if verb == "reset" and arg is not None:
        return {"joint": arg}  # that axis alone (the service names the joints it knows)
    if arg is not None:
        raise UsageError(f"cmd {verb}: takes no argument, got {arg!r}")
    return {}


def run(args: argparse.Namespace) -> int:
    if not args.timeout > 0:
        raise UsageError(f"cmd: --timeout {args.timeout:g}: must be a positive number of seconds")
    body = parse_args(args.verb, args.arg)
    connect, prefix = connection(args)
    home_wait_s = _homing_time(args.cell, args.arg) if args.verb == "home" else 0.0
    creds = read_credentials(args.credentials)
    try:
        session = open_session(connect, creds)
    except SessionRefused as exc:
        return _fail(args, EXIT_FAIL, str(exc))
    except NoService as exc:
        return _fail(args, EXIT_NO_SERVICE, str(exc))
    try:
        if not service_alive(session, prefix):
            return _fail(args, EXIT_NO_SERVICE, f"no ductpaint service for {prefix} at {', '.join(connect)} "
                                                f"(no {prefix}/alive token)")
        events: queue.SimpleQueue = queue.SimpleQueue()
        sub = (session.declare_subscriber(f"{prefix}/event", lambda s: events.put(s.payload.to_bytes()))
               if args.verb == "home" else None)  # before the command: no progress event is missed
        reply = send_command(session, prefix, args.verb, body, args.timeout)
        if sub is not None and reply.get("ok"):
            reply = _follow_homing(reply, events, home_wait_s, quiet=args.json)
    except NoService as exc:
        return _fail(args, EXIT_NO_SERVICE, str(exc))
    finally:
        session.close()
    ok = bool(reply.get("ok"))
    if args.json:
        emit_json({**reply, "verb": args.verb})
    elif ok:
        _print_ok(args.verb, reply)
    else:
        print(f"ductpaint: {args.verb} refused: {reply.get('error')} (state {reply.get('state')})", file=sys.stderr)
    return EXIT_OK if ok else EXIT_FAIL


def _homing_time(cell: str | None, joint: str | None) -> float:
    """How long ``cmd home`` follows the progress: every joint's homing timeout, and some slack. A joint the
    cell does not have is bad input: nothing is sent."""
    c = load_cell(cell_path(cell))
    if joint not in (None, "all") and joint not in c.joint_names:
        raise UsageError(f"cmd home: no joint {joint!r} in {cell_path(cell)} (joints: {', '.join(c.joint_names)}, "
                         "or all)")
    return sum(j.homing.timeout_s for j in c.joints if j.homing is not None) + 30.0


def _follow_homing(reply: dict[str, Any], events: queue.SimpleQueue, wait_s: float, quiet: bool) -> dict[str, Any]:
    """Print the homing's progress events until its end; the reply then says how each joint ended."""
    joints = (reply.get("homing") or {}).get("joints") or []
    deadline = time.monotonic() + wait_s
    state = reply.get("state")
    while time.monotonic() < deadline:
        try:
            ev = json.loads(events.get(timeout=max(0.0, deadline - time.monotonic())))
        except queue.Empty:
            break
        if ev.get("kind") == "state":
            state = ev.get("state")
        if ev.get("kind") != "homing":
            continue
        action, joint = ev.get("action"), ev.get("joint")
        if not quiet and action in ("start", "homed", "failed"):
            at = f" at {ev['position']:.6g}" if action == "homed" and ev.get("position") is not None else ""
            why = f": {ev.get('reason')}" if action == "failed" else ""
            print(f"home: {joint} {'homing' if action == 'start' else action}{at}{why}", flush=True)
        if action == "done":
            final = ev.get("homing") or {}
            failed = [j for j in joints if final.get(j) != "homed"]
            return {**reply, "ok": not failed, "homing": final, "state": state,
                    "error": f"not homed: {', '.join(failed)}" if failed else None}
    return {**reply, "ok": False, "error": f"no end of the homing within {wait_s:g} s (see ductpaint monitor)"}


def _fail(args: argparse.Namespace, code: int, message: str) -> int:
    if args.json:
        emit_json({"ok": False, "state": None, "error": message, "verb": args.verb, "exit": code})
    print(f"ductpaint: {args.verb}: {message}", file=sys.stderr)
    return code


def _print_ok(verb: str, reply: dict[str, Any]) -> None:
    if verb != "status":
        print(f"{verb}: ok (state {reply.get('state')})")
        return
    s = reply.get("status") or {}
    line = [f"state {s.get('state')}"]
    if s.get("plan"):
        prog = s.get("progress")
        line.append(f"plan {s['plan']}" + (f" {prog * 100:.1f}%" if prog is not None else ""))
    if s.get("ring") is not None:
        line.append(f"ring {s['ring']}{s.get('pass') or ''}")
    line.append(f"speed {s.get('speed_percent', 100):g}%")
    gun = s.get("gun") or {}
    line.append("gun on" if gun.get("on") else "gun off")
    line.append(f"rings done {s.get('rings_done', 0)}")
    print(", ".join(line))
    it = s.get("interrupted")
    if it:
        print(f"interrupted job: plan {it.get('plan')} at plan time {it.get('plan_time_s')} s, rings done "
              f"{it.get('rings_done')} ({it.get('run_dir')}): enable, then resume (or retract)")
    for f in s.get("faults") or []:
        print(f"fault: {f.get('text')}")
