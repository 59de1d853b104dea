"""``ductpaint run --cell CELL [--plan PLAN] [--sim]``: the cell service (what systemd starts).

Runs until SIGTERM or SIGINT, then stops along the path, closes the gun and exits 0. ``--sim`` attaches the
simulated drives and gun node in this process on a python-can virtual bus (tests, training); without it the
service boots the drives on the bus of the cell configuration, and refuses to start when access control is
off (no ``zenoh.config_file`` with authentication and a deny-by-default access control) unless
``--insecure-open-control`` says so. Open control is said on stderr whenever it is open. Operators talk to
it with ``ductpaint cmd`` and watch it with ``ductpaint monitor``. See docs/service.md.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from ductpaint.cell import load_cell
from ductpaint.cli import UsageError, emit_json


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="the cell service: streamer, Zenoh interface, run records (systemd unit)")
    p.add_argument("--cell", required=True, help="cell configuration (YAML), e.g. /etc/ductpaint/cell.yaml")
    p.add_argument("--plan", help="plan folder to load at start (checked; an interrupted job restored at start "
                                  "keeps its own plan, and the service says so)")
    p.add_argument("--sim", action="store_true", help="simulated drives and gun node in this process")
    p.add_argument("--run-dir", metavar="DIR", help="folder for run records (default: the cell's run_dir)")
    p.add_argument("--listen", metavar="ENDPOINT", action="append",
                   help="Zenoh listen endpoint instead of the cell's (repeatable)")
    p.add_argument("--can-log", action="store_true",
                   help="write every CAN frame of this service run in candump format to the run folder "
                        "(about 0.45 MB/s at a 4 ms cycle)")
    p.add_argument("--insecure-open-control", action="store_true",
                   help="start on the bus although access control is off (anyone who reaches the endpoints "
                        "may move the arm); without it the service refuses")
    p.add_argument("--json", action="store_true", help="print the last job's summary as one JSON object at exit")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ductpaint.service.service import Service
    from ductpaint.service.zenoh_io import open_control

    cell = load_cell(args.cell)
    why = open_control(cell)
    eps = ", ".join(args.listen or cell.zenoh.listen) or "the cell's endpoints"
    if why is not None and not (args.sim or args.insecure_open_control):
        raise UsageError(f"run: access control is off ({why}): anyone who reaches {eps} could move the arm; "
                         f"set zenoh.config_file (ductpaint credentials init writes one), or pass "
                         f"--insecure-open-control")
    if args.plan:
        from ductpaint.plans.planfile import load_plan

        if not Path(args.plan).is_dir():
            raise UsageError(f"run: --plan {args.plan}: no such plan folder")
        # checked here, before anything boots, even when an interrupted job will be restored instead of it
        load_plan(args.plan, cell)
    open_note = None if why is None else f"control is OPEN ({why}): any process that reaches {eps} may send commands"
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="ductpaint: %(name)s: %(message)s")
    logging.getLogger("canopen").setLevel(logging.WARNING)  # every SDO of the boot at INFO
    svc = Service(cell, sim=args.sim, plan=args.plan, run_dir=Path(args.run_dir) if args.run_dir else None,
                  listen=args.listen, can_log=args.can_log, open_control=open_note)
    svc.install_signals()
    status = svc.run()
    if args.json:
        emit_json(_plain(svc.summary))
    return status


def _plain(obj):
    import json

    return json.loads(json.dumps(obj, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))
