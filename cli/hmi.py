"""``ductpaint hmi --cell CELL [--listen 127.0.0.1:8080] [--credentials FILE]``: the operator's screen in a browser.

A web server (``ductpaint.hmi.server``) that is a Zenoh client of the cell service, like ``ductpaint monitor``:
it may run on the cell PC or on another machine, and cannot hold up the service. With the operator's
credentials the page has the controls; with the monitor's it is monitor-only (the controls are not in the
page, and the server refuses commands). Listens on 127.0.0.1 unless told otherwise. See docs/hmi.md.
"""

from __future__ import annotations

import argparse
import socket
import sys

from ductpaint.cli import COMMANDS, UsageError
from ductpaint.cli.cmd import add_connection_args, cell_path, connection

DEFAULT_LISTEN = "127.0.0.1:8080"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("hmi", help=COMMANDS["hmi"])
    add_connection_args(p)
    p.add_argument("--listen", default=DEFAULT_LISTEN, metavar="HOST:PORT",
                   help=f"address of the web server ({DEFAULT_LISTEN}; 0.0.0.0:8080 for a panel PC elsewhere)")
    p.set_defaults(func=run)


def listen_address(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise UsageError(f"hmi: --listen {text!r}: expected HOST:PORT, e.g. {DEFAULT_LISTEN}")
    return host, int(port)


def run(args: argparse.Namespace) -> int:
    host, port = listen_address(args.listen)
    from ductpaint.cell import load_cell
    from ductpaint.service.operator import read_credentials

    connect, prefix = connection(args)
    creds = read_credentials(args.credentials)
    cell = load_cell(cell_path(args.cell))
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))  # here, not in uvicorn: a port in use is one line and exit 2
    except OSError as exc:
        sock.close()
        raise UsageError(f"hmi: --listen {args.listen}: cannot listen there: {exc.strerror or exc}") from None
    import uvicorn

    from ductpaint.hmi.bridge import Bridge
    from ductpaint.hmi.server import Screen

    screen = Screen(Bridge(connect, prefix, creds, cell.plans_dir,
                           (cell.gun.valve_on_delay_s, cell.gun.valve_off_delay_s)))
    bound = sock.getsockname()
    who = f"as {creds.user}" if creds else "without credentials"
    print(f"ductpaint hmi: http://{bound[0]}:{bound[1]}/ for {prefix} at {', '.join(connect)} ({who})",
          file=sys.stderr, flush=True)
    server = uvicorn.Server(uvicorn.Config(screen.app, log_level="warning", ws="websockets-sansio", lifespan="on"))
    server.run(sockets=[sock])
    return 0
