"""The cell service as a separate process (``ductpaint run --sim``), driven by ``ductpaint cmd`` processes and
watched by a Zenoh subscriber in the test. Every subprocess has a timeout and is killed in teardown; every
service listens on a free loopback port; credentials are generated per test in a temporary folder."""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable
CMD_TIMEOUT_S = 40.0


def _die_with_parent() -> None:
    """In the child: SIGKILL when the test process dies (a killed pytest must not leave a service running)."""
    import ctypes

    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def env() -> dict[str, str]:
    e = {k: v for k, v in os.environ.items() if k not in ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID")}
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    return e


class Cell:
    """A cell folder: cell.yaml on a free port, the shipped Zenoh config with a generated dictionary, a plan."""

    def __init__(self, folder: Path, plan_s: float = 9.0, rings: int = 3) -> None:
        self.folder = folder
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        # the secrets as an installer makes them: ductpaint credentials init (random passwords, mode 0600)
        from ductpaint.cli import main

        with contextlib.redirect_stdout(io.StringIO()):
            assert main(["credentials", "init", "--dir", str(folder), "--json"]) == 0
        creds = folder / "credentials"
        self.cred = {u: creds / u for u in ("operator", "monitor")}
        self.passwords = {u: f.read_text().strip().split(":", 1)[1] for u, f in self.cred.items()}
        for name, line in (("intruder", "intruder:guess"), ("wrong", "operator:not-the-password")):
            f = creds / f"{name}.cred"
            f.write_text(line + "\n")
            f.chmod(0o600)
            self.cred[name] = f
        data = yaml.safe_load((ROOT / "config" / "cell.yaml").read_text())
        data["zenoh"] = {"mode": "peer", "listen": [self.endpoint], "connect": [], "config_file": "zenoh-cell.json5"}
        data["run_dir"] = "runs"
        data["plans_dir"] = "plans"
        self.cell_file = folder / "cell.yaml"
        self.cell_file.write_text(yaml.safe_dump(data))
        self.runs = folder / "runs"
        from ductpaint.cell import load_cell
        from ductpaint.plans.planwrite import save_plan
        from ductpaint.plans.synthetic import synthetic_plan

        self.cell = load_cell(self.cell_file)
        self.prefix = self.cell.zenoh.prefix
        self.plan = folder / "plans" / "short"
        save_plan(synthetic_plan(self.cell, duration_s=plan_s, rings=rings, name="short", fraction=0.12), self.plan)

    def cmd(self, verb: str, arg: str | None = None, who: str | None = "operator", timeout: float = 8.0,
            extra: tuple[str, ...] = ()) -> tuple[int, dict[str, Any], str]:
        argv = [PY, "-m", "ductpaint.cli", "cmd", verb, *([arg] if arg is not None else []), "--cell",
                str(self.cell_file), "--json", "--timeout", str(timeout), *extra]
        if who is not None:
            argv += ["--credentials", str(self.cred[who])]
        p = subprocess.run(argv, capture_output=True, text=True, timeout=CMD_TIMEOUT_S, env=env(), cwd=self.folder)
        try:
            obj = json.loads(p.stdout.strip().splitlines()[-1]) if p.stdout.strip() else {}
        except json.JSONDecodeError:
            obj = {"raw": p.stdout}
        return p.returncode, obj, p.stderr


class NotifySocket:
    """A real datagram socket standing in for systemd's notification socket."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(self.path)
        self.sock.settimeout(0.1)
        self.messages: list[str] = []
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._loop, daemon=True)
        self._th.start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                self.messages.append(self.sock.recv(4096).decode())
            except TimeoutError:
                continue
            except OSError:
                return

    def fields(self, key: str) -> list[str]:
        out = []
        for m in list(self.messages):
            for line in m.split("\n"):
                if line.startswith(key + "="):
                    out.append(line[len(key) + 1:])
        return out

    def close(self) -> None:
        self._stop.set()
        self._th.join(2.0)
        self.sock.close()


class ServiceProcess:
    """``ductpaint run --cell CELL --sim`` in its own process group."""

    def __init__(self, cell: Cell, notify: NotifySocket | None = None, extra: tuple[str, ...] = ()) -> None:
        self.cell, self.notify = cell, notify
        self.log = open(cell.folder / f"service-{time.monotonic_ns()}.log", "w")  # noqa: SIM115
        e = env()
        if notify is not None:
            e["NOTIFY_SOCKET"] = notify.path
            e["WATCHDOG_USEC"] = "1000000"
        self.proc = subprocess.Popen([PY, "-m", "ductpaint.cli", "run", "--cell", str(cell.cell_file), "--sim", *extra],
                                     stdout=self.log, stderr=subprocess.STDOUT, env=e, cwd=cell.folder,
                                     start_new_session=True, preexec_fn=_die_with_parent)

    def kill(self, sig: int = signal.SIGKILL) -> None:
        if self.proc.poll() is None:
            os.kill(self.proc.pid, sig)

    def wait(self, timeout: float) -> int:
        return self.proc.wait(timeout=timeout)

    def output(self) -> str:
        self.log.flush()
        return Path(self.log.name).read_text()

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)
        self.log.close()


class Watcher:
    """A Zenoh subscriber (monitor identity) on …/state, …/event and the …/alive token."""

    def __init__(self, cell: Cell, who: str = "monitor") -> None:
        import zenoh

        from ductpaint.service.operator import Credentials, client_config

        creds = Credentials(who, cell.passwords[who], cell.cred[who])
        self.session = None
        end = time.monotonic() + 60
        while self.session is None:
            try:
                self.session = zenoh.open(client_config([cell.endpoint], creds, 1000))
            except zenoh.ZError:
                if time.monotonic() > end:
                    raise
                time.sleep(0.3)
        self.states: list[dict[str, Any]] = []
        self.events: list[dict[str, Any]] = []
        self.alive: list[str] = []
        self._lock = threading.RLock()  # predicates in wait() read .state under it
        p = cell.prefix
        self._subs = [
            self.session.declare_subscriber(f"{p}/state", lambda s: self._add(self.states, s)),
            self.session.declare_subscriber(f"{p}/event", lambda s: self._add(self.events, s)),
            self.session.liveliness().declare_subscriber(f"{p}/alive", lambda s: self.alive.append(str(s.kind)),
                                                         history=True),
        ]

    def _add(self, where: list, sample: Any) -> None:
        with self._lock:
            where.append(json.loads(sample.payload.to_bytes()))

    @property
    def state(self) -> dict[str, Any]:
        with self._lock:
            return self.states[-1] if self.states else {}

    def wait(self, pred, timeout: float = 40.0, what: str = "") -> Any:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self._lock:
                got = pred(self)
            if got:
                return got
            time.sleep(0.05)
        raise AssertionError(f"timed out after {timeout:g} s waiting for {what or pred}; "
                             f"last state {self.state.get('state')!r}, faults {self.state.get('faults')}")

    def wait_state(self, *states: str, timeout: float = 40.0) -> dict[str, Any]:
        return self.wait(lambda w: w.states and w.states[-1].get("state") in states and w.states[-1],
                         timeout, f"state {states}")

    def mark(self) -> int:
        """Where the events stand now: pass it to :meth:`wait_entered` to look only at what comes after."""
        with self._lock:
            return len(self.events)

    def entered(self, mark: int = 0) -> list[str]:
        """The states the job entered, in order, from its reliable …/event stream (from event ``mark`` on).
        The …/state stream is latest-value at 25 Hz: a short state (rewinding, stopping) can be missed there."""
        with self._lock:
            return [e["state"] for e in self.events[mark:] if e.get("kind") == "state"]

    def wait_entered(self, state: str, mark: int = 0, timeout: float = 40.0) -> dict[str, Any]:
        """The event of the job entering ``state`` (from event ``mark`` on)."""
        def pred(w):
            return next((e for e in w.events[mark:] if e.get("kind") == "state" and e.get("state") == state), None)
        return self.wait(pred, timeout, f"the job entering state {state} (…/event)")

    def events_of(self, kind: str) -> list[dict[str, Any]]:
        with self._lock:
            return [e for e in self.events if e.get("kind") == kind]

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.session.close()


