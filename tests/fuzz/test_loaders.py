"""Every loader, fed damaged inputs: one line, the documented exit status, no traceback, no hang, and nothing
invalid accepted.

In this process for the bulk (hypothesis picks the damage; a bounded number of examples), through the
``ductpaint`` command as a subprocess for a sample. bench/bench_fuzz.py runs the same cases by the thousand.
"""

from __future__ import annotations

import os
import random
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.fuzz.damage import CLI_KINDS, KINDS, ROOT, Case, cli_args, damage, loaders, verdict, write_case

EXIT_REFUSED = 2  # cli/__init__.py: a refused input, one line on stderr


@pytest.fixture(scope="module")
def loader_table():
    return loaders()


@pytest.mark.parametrize("kind", KINDS)
@settings(max_examples=40, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1))
def test_damaged_input_is_refused_in_one_line_or_valid(kind, seed, bases, loader_table, tmp_path_factory):
    case = damage(kind, bases, random.Random(seed))
    path = write_case(case, tmp_path_factory.mktemp(kind))
    v = verdict(case, path, *loader_table[kind])
    assert v.outcome in ("refused", "accepted"), f"{case.op}: {v.outcome}: {v.message}"


def ductpaint(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    script = Path(sys.executable).with_name("ductpaint")
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "ductpaint.cli"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT)


def _must_refuse_cases(kind: str, bases, n: int) -> list[Case]:
    out, seed = [], 0
    while len(out) < n:
        case = damage(kind, bases, random.Random(f"cli-{kind}-{seed}"))
        seed += 1
        if case.must_refuse:
            out.append(case)
    return out


@pytest.mark.parametrize("kind", CLI_KINDS)
def test_the_command_refuses_damaged_input_in_one_line(kind, bases, tmp_path):
    """Through the console script: exit status 2, one line on stderr naming the file, no traceback."""
    for i, case in enumerate(_must_refuse_cases(kind, bases, 2)):
        path = write_case(case, tmp_path / f"in{i}")
        r = ductpaint(*cli_args(kind, path, tmp_path / f"out{i}"))
        lines = r.stderr.strip().splitlines()
        assert r.returncode == EXIT_REFUSED, f"{case.op}: {r.returncode}: {r.stderr[-2000:]}"
        assert len(lines) == 1 and lines[0].startswith("ductpaint: "), f"{case.op}: {r.stderr[-2000:]}"
        assert str(tmp_path) in lines[0], lines[0]
        assert not (tmp_path / f"out{i}").exists(), "something was written"
