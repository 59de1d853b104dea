"""Fixtures for the streamer: short plans, simulated cells, a streamer on Zenoh with a real client session,
and a decoder of candump logs that shares no code with the streamer (python-can's log reader + struct)."""

from __future__ import annotations

import dataclasses
import json
import re
import socket
import struct
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np
import pytest
import zenoh

from ductpaint.plans.planfile import load_plan
from ductpaint.plans.planwrite import save_plan
from ductpaint.plans.synthetic import synthetic_plan

SHORT_PLAN_S = 14.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def short_plan(cell, tmp_path_factory):
    """A 14 s synthetic plan with 2 rings, saved and loaded like any plan."""
    folder = save_plan(synthetic_plan(cell, duration_s=SHORT_PLAN_S, rings=2, name="short"),
                       tmp_path_factory.mktemp("plans") / "short")
    return folder, load_plan(folder, cell)


# --- candump decoding, independent of the streamer -------------------------------------------------------------

@dataclass
class Decoded:
    q: np.ndarray  # (K, n) joint targets in effect at each SYNC (SI), from the RPDOs sent before it
    enabled: np.ndarray  # (K,) bool: every axis' controlword said "enable operation" (0x0F in bits 0..3)
    gun_on: np.ndarray  # (K,) bool
    flux_raw: np.ndarray  # (K,) int
    frames: list[tuple[int, bytes]]  # every frame from the first SYNC on: (COB-ID, data)


_LINE = re.compile(rb"^\(\d+\.\d+\) \S+ [0-9A-F]{3}#[0-9A-F]{0,16}( [RT])?$")


def check_log(path: Path) -> int:
    """The number of frames in a candump log; a damaged line (one that is not a candump line, e.g. bytes of
    two writers interleaved) fails the test, naming its line number and content."""
    lines = Path(path).read_bytes().split(b"\n")
    if lines and not lines[-1]:
        lines.pop()  # the newline that ends the last line
    for number, line in enumerate(lines, start=1):
        if not _LINE.match(line):
            pytest.fail(f"{path}: line {number} of {len(lines)} is not a candump line: {line!r}", pytrace=False)
    return len(lines)


def decode_log(path: Path, cell) -> Decoded:
    """Per SYNC: the latest RPDO1 target of every joint (bytes 0..3, INTEGER32) and the gun RPDO (<Bh)."""
    check_log(path)
    node_index = {j.node_id: i for i, j in enumerate(cell.joints)}
    cpu = np.array([j.counts_per_unit * j.sign for j in cell.joints], dtype=float)
    off = np.array([j.offset_counts for j in cell.joints], dtype=float)
    targets = np.full(len(cell.joints), np.nan)
    cw = np.zeros(len(cell.joints), dtype=int)
    gun = (False, 0)
    qs, en, guns, flux, frames = [], [], [], [], []
    started = False
    with can.CanutilsLogReader(str(path)) as reader:
        for msg in reader:
            cid, data = msg.arbitration_id, bytes(msg.data)
            if cid == 0x080:
                started = True
                qs.append((targets - off) / cpu)
                en.append(bool(((cw & 0x0F) == 0x0F).all()))
                guns.append(gun[0])
                flux.append(gun[1])
            elif 0x201 <= cid <= 0x27F and cid - 0x200 in node_index and len(data) >= 4:
                i = node_index[cid - 0x200]
                targets[i] = struct.unpack_from("<i", data)[0]
                if len(data) >= 6:
                    cw[i] = struct.unpack_from("<H", data, 4)[0]
            elif cid == 0x200 + cell.gun.node_id and len(data) >= 3:
                do, ao = struct.unpack_from("<Bh", data)
                gun = (bool(do & 1), ao)
            if started:
                frames.append((cid, data))
    return Decoded(np.array(qs), np.array(en), np.array(guns), np.array(flux), frames)


def quantum(cell) -> np.ndarray:
    """One encoder count in SI, per joint."""
    return np.array([1.0 / j.counts_per_unit for j in cell.joints])


# --- a streamer on Zenoh, with a client --------------------------------------------------------------------------

class Client:
    """A separate Zenoh session that talks to the streamer as an operator tool would."""

    def __init__(self, prefix: str, port: int) -> None:
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps("peer"))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        self.prefix = prefix
        self.session = zenoh.open(conf)
        self.states: list[dict] = []
        self.events: list[dict] = []
        self._lock = threading.Lock()
        self._subs = [
            self.session.declare_subscriber(f"{prefix}/state", self._on_state),
            self.session.declare_subscriber(f"{prefix}/event", self._on_event),
        ]

    def _on_state(self, sample) -> None:
        with self._lock:
            self.states.append(json.loads(sample.payload.to_string()))

    def _on_event(self, sample) -> None:
        with self._lock:
            self.events.append(json.loads(sample.payload.to_string()))

    def cmd(self, verb: str, payload: bytes | str | dict | None = None, timeout: float = 10.0) -> dict:
        if isinstance(payload, dict):
            payload = json.dumps(payload)
        replies = list(self.session.get(f"{self.prefix}/cmd/{verb}", payload=payload, timeout=timeout))
        oks = [r.ok for r in replies if r.ok is not None]
        assert len(oks) == 1, f"expected one reply to {verb}, got {replies}"
        return json.loads(oks[0].payload.to_string())

    def state(self) -> dict:
        with self._lock:
            return self.states[-1] if self.states else {}

    def wait(self, pred, timeout: float = 60.0, what: str = "") -> dict:
        """Wait (bounded) for a state snapshot that satisfies ``pred``."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self._lock:
                for s in reversed(self.states[-5:]):
                    if pred(s):
                        return s
            time.sleep(0.01)
        raise AssertionError(f"timed out waiting for {what or pred}; last state {self.state()}")

    def wait_event(self, pred, timeout: float = 60.0, what: str = "") -> dict:
        """Wait (bounded) for an event that satisfies ``pred``: every event comes once, in order, reliably;
        the 25 Hz states are latest-value and can skip a short state or a narrow window."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self._lock:
                for e in self.events:
                    if pred(e):
                        return e
            time.sleep(0.01)
        raise AssertionError(f"timed out waiting for the event {what or pred}; last state {self.state()}")

    def alive(self) -> list[str]:
        return [str(r.ok.key_expr) for r in self.session.liveliness().get(f"{self.prefix}/alive", timeout=2.0)
                if r.ok is not None]

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.session.close()


class Live:
    """A streamer on a booted simulated cell, cycling in virtual time (paced) in a thread until closed."""

    def __init__(self, cell, tmp_path: Path, pace: float = 3.0) -> None:
        from ductpaint.service.runner import Streamer
        from ductpaint.service.runrecord import RunRecord
        from ductpaint.service.sim_rig import boot_sim

        self.port = free_port()
        self.record = RunRecord(tmp_path / "runs", "live", {"plan": "live"})
        self.rig = boot_sim(cell, can_log=self.record.can_log)
        self.streamer = Streamer(self.rig.cell, self.rig.drivers, sim=self.rig.sim, pace=pace,
                                 listen=[f"tcp/127.0.0.1:{self.port}"], record=self.record)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.error: BaseException | None = None
        self.summary: dict | None = None
        self._thread.start()
        self.client = Client(self.rig.cell.zenoh.prefix, self.port)
        self.client.wait(lambda s: s.get("state") == "idle", 20, "the first state")

    def _run(self) -> None:
        try:
            self.streamer.run(lambda job: self._stop.is_set(), max_job_s=600.0)
        except BaseException as exc:
            self.error = exc

    @property
    def job(self):
        return self.streamer.job

    def close(self) -> dict:
        if self.summary is not None:
            return self.summary
        self._stop.set()
        self._thread.join(timeout=20)
        self.client.close()
        summary = self.streamer.close()
        self.rig.close()
        self.summary = summary
        if self.error is not None:
            raise self.error
        return summary


@pytest.fixture
def live(cell, tmp_path, short_plan):
    # the service loads plans only from its plans folder: here the folder the short plan was saved in
    lv = Live(dataclasses.replace(cell, plans_dir=short_plan[0].parent), tmp_path)
    yield lv
    lv.close()
