"""The ``ductpaint`` command line: one console script, a subcommand per job.

Each subcommand lives in ``streamer/commands/<name>.py`` with ``add_parser(subparsers)`` and ``run(args)``.
``run`` returns the exit status. Bad input raises one of the project's error families; here it becomes one
line on stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Sequence

from cell import ConfigError
from drivers import DriveFault
from plans.errors import PlanError
from streamer.errors import StreamerError

# the order of the help text
COMMANDS = ("plan", "interlacing", "check", "demo", "run", "cmd", "monitor", "report", "credentials")

EXIT_OK, EXIT_FAIL, EXIT_USAGE = 0, 1, 2


class UsageError(Exception):
    """Bad input on the command line or in a file it names (exit status 2)."""


USER_ERRORS: tuple[type[BaseException], ...] = (ConfigError, PlanError, DriveFault, UsageError, StreamerError)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse prints usage + exits 2; keep it to one clear line
        where = self.prog.removeprefix("ductpaint").strip()
        raise UsageError(f"{where}: {message}" if where else message)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="ductpaint", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMANDS:
        importlib.import_module(f"streamer.commands.{name}").add_parser(sub)
    return parser


def emit_json(obj: object) -> None:
    """The one JSON object a ``--json`` subcommand prints on stdout."""
    sys.stdout.write(json.dumps(obj, separators=(",", ":"), allow_nan=False) + "\n")
    sys.stdout.flush()


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return int(args.func(args) or 0)
    except USER_ERRORS as exc:
        for line in str(exc).splitlines() or [type(exc).__name__]:
            print(f"ductpaint: {line}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("ductpaint: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
