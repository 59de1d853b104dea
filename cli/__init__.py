"""The ``ductpaint`` command line: one console script, a subcommand per job.

Each subcommand lives in ``cli/<name>.py`` with ``add_parser(subparsers)`` and ``run(args)``.
``run`` returns the exit status. Bad input raises one of the project's error families, and a file that cannot
be read or written raises an ``OSError`` naming it; here either becomes one line on stderr and exit status 2,
never a traceback (several faults: the first and "(and N more)"; with ``--json`` stdout also gets
``{"ok": false, "error": ..., "problems": [...]}`` listing them all). Any other exception is a bug and shows
its traceback; ``--debug`` shows the traceback of every error.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import json
import sys
from collections.abc import Sequence

from ductpaint.cell import ConfigError
from ductpaint.cell.yamlread import os_reason, problems_of, short_path
from ductpaint.drivers.errors import DriveFault
from ductpaint.plans.errors import PlanError
from ductpaint.streamer.errors import StreamerError

# every subcommand and its one-line help, in the order of the help text (one home: the modules use these)
COMMANDS = {
    "plan": "plan the painting of a duct: rings, speeds, coating, joint plan",
    "interlacing": "variance of interlaced painting v(c, d), or its optimum regions",
    "check": "validate a cell configuration and optionally a plan against it",
    "demo": "run the reference plan on a simulated cell (virtual time by default)",
    "run": "the cell service: streamer, Zenoh interface, run records (systemd unit)",
    "cmd": "send a command to the cell service (enable, load PLAN, start, ...)",
    "monitor": "live view of the cell service (survives its restarts)",
    "hmi": "the operator's screen in a browser: a web server that is a Zenoh client of the service",
    "report": "PNG figures of a job's run record (positions, errors, speed, gun, cycle), or an MCAP file",
    "credentials": "write the Zenoh user dictionary and access-control configuration",
    "bus": "commissioning: scan the CAN bus",
    "sdo": "commissioning: read or write one object of a node by SDO",
    "view": "a 3-D look at a plan in the browser: duct, film, arm, nozzle path, time slider",
    "jog": "commissioning: a terminal jog pendant (hold-to-run, reduced speed) for the cell service",
}

# exit statuses: 1 a reply that refuses (cmd), a mismatch (bus scan), an SDO abort; 2 bad input; 3 no reply
EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_NO_SERVICE = 0, 1, 2, 3
_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EROFS)


class UsageError(Exception):
    """Bad input on the command line or in a file it names (exit status 2)."""


USER_ERRORS: tuple[type[BaseException], ...] = (ConfigError, PlanError, DriveFault, UsageError, StreamerError)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse prints usage + exits 2; keep it to one clear line
        where = self.prog.removeprefix("ductpaint").strip()
        raise UsageError(f"{where}: {message}" if where else message)


def build_parser(argv: Sequence[str] = ()) -> argparse.ArgumentParser:
    """The parser; only the subcommand named in ``argv`` is imported (``cmd status`` loads no pinocchio, no canopen).

    The others get a parser with their help line only, enough for ``ductpaint --help`` and for argparse's
    "invalid choice" list.
    """
    chosen = next((a for a in argv if not a.startswith("-")), None)
    parser = _Parser(prog="ductpaint", description=__doc__.splitlines()[0])
    parser.add_argument("--debug", action="store_true", help="show the traceback of any error")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, help_line in COMMANDS.items():
        if name == chosen:
            importlib.import_module(f"ductpaint.cli.{name}").add_parser(sub)
        else:
            sub.add_parser(name, help=help_line)
    for p in sub.choices.values():  # also after the subcommand (SUPPRESS: absent there keeps the top's value)
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show the traceback of any error")
    return parser


def emit_json(obj: object) -> None:
    """The one JSON object a ``--json`` subcommand prints on stdout."""
    sys.stdout.write(json.dumps(obj, separators=(",", ":"), allow_nan=False) + "\n")
    sys.stdout.flush()


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = None
    try:
        args = build_parser(argv).parse_args(argv)
        return int(args.func(args) or 0)
    except USER_ERRORS as exc:
        return _refuse(args, argv, problems_of(exc))
    except OSError as exc:
        if exc.filename is not None:
            return _refuse(args, argv, [f"{short_path(exc.filename)}: {os_reason(exc)}"])
        if exc.errno in _FULL:  # a write that found the disk full names no file, but is never a bug
            return _refuse(args, argv, [f"cannot write: {os_reason(exc)}"])
        raise  # not about a file: a bug or the system, show it whole
    except KeyboardInterrupt:
        print("ductpaint: interrupted", file=sys.stderr)
        return 130


def _refuse(args: argparse.Namespace | None, argv: Sequence[str], problems: list[str]) -> int:
    """One line on stderr for a refusal (several faults: the first and how many more); exit status 2."""
    if getattr(args, "debug", False) or (args is None and "--debug" in argv):
        import traceback  # only here: keeps it off every command's start-up

        traceback.print_exc()
    lines = [" ".join(p.split()) or "error" for p in problems]  # one line each, whatever the message held
    first = lines[0] if len(lines) == 1 else f"{lines[0]} (and {len(lines) - 1} more)"
    print(f"ductpaint: {first}", file=sys.stderr)
    if getattr(args, "json", False):
        emit_json({"ok": False, "error": first, "problems": lines})
    return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
