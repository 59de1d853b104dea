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

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from cell.yamlread import read_text
from streamer.errors import StreamerError
from streamer.job import VERBS, Command, Job

SCRIPT_VERBS = tuple(v for v in VERBS if v not in ("load", "status"))


@dataclass(frozen=True)
class Step:
    t: float
    verb: str
    args: dict[str, Any] = field(default_factory=dict)


def parse_script(text: str, where: str = "<script>") -> list[Step]:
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
    try:
        data = yaml.safe_load(text)
    except RecursionError:  # nesting deeper than the parser's stack: no script is like that
        raise StreamerError(f"{where}: not valid YAML (nested too deeply)") from None
    except yaml.YAMLError as exc:
        raise StreamerError(f"{where}: not valid YAML ({' '.join(str(exc).split())})") from None  # one line
    if not isinstance(data, list):
        raise StreamerError(f"{where}: expected a list of {{t: <seconds>, cmd: <command>}}")
    steps = []
    for i, item in enumerate(data):
        if not isinstance(item, dict) or "t" not in item or "cmd" not in item:
            raise StreamerError(f"{where}: item {i}: expected {{t: <seconds>, cmd: <command>}}, got {item!r:.60}")
        rest = [] if "percent" not in item else [item["percent"]]
        extra = set(item) - {"t", "cmd", "percent"}
        if extra:
            raise StreamerError(f"{where}: item {i}: unknown keys {', '.join(sorted(map(str, extra)))}")
        steps.append(_step(item["t"], item["cmd"], rest, f"{where}: item {i}"))
    return _ordered(steps, where)


def _step(t: Any, verb: Any, rest: list[Any], where: str) -> Step:
    try:
        tf = float(t)
    except (TypeError, ValueError):
        raise StreamerError(f"{where}: time {t!r} is not a number of seconds") from None
    if not math.isfinite(tf) or tf < 0:
        raise StreamerError(f"{where}: time {t!r} must be a finite number of seconds >= 0")
    if verb not in SCRIPT_VERBS:
        raise StreamerError(f"{where}: unknown command {verb!r}; a script may use {', '.join(SCRIPT_VERBS)}")
    args: dict[str, Any] = {}
    if verb == "speed":
        if len(rest) != 1:
            raise StreamerError(f"{where}: speed needs a percentage, e.g. '60 speed 50'")
        try:
            args["percent"] = float(rest[0])
        except (TypeError, ValueError):
            raise StreamerError(f"{where}: speed {rest[0]!r} is not a number") from None
        if not 10 <= args["percent"] <= 120:
            raise StreamerError(f"{where}: speed {args['percent']:g} % is outside 10–120 %")
    elif rest:
        raise StreamerError(f"{where}: {verb} takes no argument, got {' '.join(map(str, rest))!r}")
    return Step(tf, str(verb), args)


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
