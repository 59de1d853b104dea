"""A killed ``ductpaint plan`` takes its clearance workers with it (PR_SET_PDEATHSIG in the worker's
initializer): SIGKILL the planner while it plans the joints, and its worker process ends too."""

from __future__ import annotations

import contextlib
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(x) for x in text.split()]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_killed_planner_takes_its_workers_with_it(tmp_path):
    p = subprocess.Popen([sys.executable, "-m", "ductpaint.cli", "plan", "--duct", str(ROOT / "config" / "duct-s.yaml"),
                          "--cell", str(ROOT / "config" / "cell.yaml"), "-o", str(tmp_path / "plan"), "--json"],
                         cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while not workers and p.poll() is None and time.monotonic() < deadline:
            workers = _children(p.pid)  # the pool starts with the joint plan, a few seconds in
            time.sleep(0.05)
        assert workers, "the planner started no worker"
        fds = [os.pidfd_open(w) for w in workers]
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=30)
        # each pidfd becomes readable when its process has ended
        for fd in fds:
            ready, _, _ = select.select([fd], [], [], 60)
            assert ready, "a worker outlived its planner"
            os.close(fd)
    finally:
        p.kill()
        p.wait(timeout=30)
        for w in workers:
            with contextlib.suppress(ProcessLookupError):
                os.kill(w, signal.SIGKILL)
