"""Command scripts for reproducible runs: commands at job times.

Text, one command a line (``#`` starts a comment)::

    30 pause
    35 resume
    60 speed 50
    70 stop
    75 retract

or YAML, a list of ``{t: 30, cmd: pause}`` / ``{t: 60, cmd: speed, percent: 50}``. Times are seconds of job
time since the job's start command (plan time stands still while paused, so a resume must be timed in job
time). Commands are fed to the job in the cycle itself, so a script run in virtual time is deterministic.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ductpaint.cell.yamlread import Reader, parse_yaml, read_text
from ductpaint.streamer.errors import StreamerError
from ductpaint.streamer.interface import VERBS, Command
from ductpaint.streamer.job import Job

SCRIPT_VERBS = tuple(v for v in VERBS if v not in ("load", "status"))
_CONTROL = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f]")
MAX_TIME_S = 86_400.0  # a day of job time: no job is longer


@dataclass(frozen=True)
class Step:
    t: float
    verb: str
    args: dict[str, Any] = field(default_factory=dict)


def parse_script(text: str, where: str = "<script>") -> list[Step]:
    bad = _CONTROL.search(text)
    if bad:  # a script is text: a control character is damage (or a binary file), even in a comment
        n = text.count("\n", 0, bad.start()) + 1
        raise StreamerError(f"{where}:{n}: control character #x{ord(bad.group()):04x} in the script")
    stripped = text.strip()
    if re.match(r"(-\s|\[)", stripped):  # a YAML list ("-5 pause" is a text line with a bad time)
        return _from_yaml(stripped, where)
    steps = []
    for n, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) < 2:
            raise StreamerError(f"{where}:{n}: expected '<seconds> <command> [percent]', got {line!r}")
        steps.append(_step(parts[0], parts[1], parts[2:], f"{where}:{n}"))
    return _ordered(steps, where)


def _from_yaml(text: str, where: str) -> list[Step]:
    data = parse_yaml(text, where, StreamerError)
    if not isinstance(data, list):
        raise StreamerError(f"{where}: expected a list of {{t: <seconds>, cmd: <command>}}")
    steps = []
    for i, v in enumerate(data):
        item = _Reader(where, v, f"item {i}")
        item.mapping({"t", "cmd", "percent"}, {"t", "cmd"})
        t = item.num("t", lo=0.0, hi=MAX_TIME_S)
        verb = item.str("cmd", choices=SCRIPT_VERBS)
        if verb == "speed":
            steps.append(Step(t, verb, {"percent": item.num("percent", lo=10.0, hi=120.0)}))
        elif item.has("percent"):
            raise item.fail(f"{verb} takes no percent", "percent")
        else:
            steps.append(Step(t, verb))
    return _ordered(steps, where)


class _Reader(Reader):
    error = StreamerError


def _step(t: str, verb: str, rest: list[str], where: str) -> Step:
    try:
        tf = float(t)
    except ValueError:
        raise StreamerError(f"{where}: time {t!r} is not a number of seconds") from None
    if not 0 <= tf <= MAX_TIME_S:  # NaN fails too
        raise StreamerError(f"{where}: time {t!r} must be a number of seconds in [0, {MAX_TIME_S:g}]")
    if verb not in SCRIPT_VERBS:
        raise StreamerError(f"{where}: unknown command {verb!r}; a script may use {', '.join(SCRIPT_VERBS)}")
    args: dict[str, Any] = {}
    if verb == "speed":
        if len(rest) != 1:
            raise StreamerError(f"{where}: speed needs a percentage, e.g. '60 speed 50'")
        try:
            args["percent"] = float(rest[0])
        except ValueError:
            raise StreamerError(f"{where}: speed {rest[0]!r} is not a number") from None
        if not 10 <= args["percent"] <= 120:
            raise StreamerError(f"{where}: speed {args['percent']:g} % is outside 10–120 %")
    elif rest:
        raise StreamerError(f"{where}: {verb} takes no argument, got {' '.join(rest)!r}")
    return Step(tf, verb, args)


def _ordered(steps: list[Step], where: str) -> list[Step]:
    return sorted(steps, key=lambda s: s.t)


def load_script(path: str | Path) -> list[Step]:
    return parse_script(read_text(path, StreamerError, "the script"), str(path))


class ScriptFeed:
    """Runs a job from a script inside the cycle: load and enable, start once ready, then the steps.

    Step times count from the cycle in which the start command was given (job time). ``until_s`` adds a
    stop, along the path, once the plan time reaches it.
    """

    def __init__(self, steps: list[Step], prepared: Any, until_s: float | None = None) -> None:
        self.pending = list(steps)
        self.prepared = prepared
        self.until_s = until_s
        self.t_start: float | None = None
        self._loaded = False
        self.until_sent = False  # the stop at --until was given

    @property
    def finished(self) -> bool:
        return self.t_start is not None and not self.pending

    def __call__(self, job: Job, t: float) -> list[Command]:
        if not self._loaded:
            self._loaded = True
            return [Command("load", {"prepared": self.prepared}), Command("enable")]
        if self.t_start is None:
            if job.state == "ready":
                self.t_start = t
                return [Command("start")]
            return []
        out: list[Command] = []
        jt = t - self.t_start
        while self.pending and self.pending[0].t <= jt + 1e-9:
            st = self.pending.pop(0)
            out.append(Command(st.verb, dict(st.args)))
        if (self.until_s is not None and not self.until_sent and job.ts is not None
                and job.ts.state.s >= self.until_s and job.state in ("running", "resuming", "pausing")):
            self.until_sent = True
            out.append(Command("stop"))
        return out
