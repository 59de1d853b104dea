"""Stop always gets through: ``stop``, ``pause`` and ``retract`` have a lane of their own, never refused as
busy and taken by the next cycle, while another session floods the service with 1000 queries a second;
other verbs are rate-limited per session."""

from __future__ import annotations

import json
import threading
import time

import zenoh

from ductpaint.service.zenoh_io import SESSION_BURST, RateLimit
from ductpaint.streamer.interface import Command
from ductpaint.streamer.mailbox import MAX_QUEUED, CommandPort


class Flooder:
    """Another session sending ``status`` queries at about ``rate_hz`` without waiting for the replies."""

    def __init__(self, prefix: str, port: int, rate_hz: float = 1000.0) -> None:
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps("peer"))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        self.session = zenoh.open(conf)
        self.key, self.rate_hz = f"{prefix}/cmd/status", rate_hz
        self.sent = self.ok = self.busy = 0
        self.got_busy = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _on_reply(self, reply) -> None:
        if reply.ok is None:
            return
        r = json.loads(reply.ok.payload.to_string())
        with self._lock:
            if r["ok"]:
                self.ok += 1
            elif r["error"].startswith("busy"):
                self.busy += 1
                self.got_busy.set()

    def _loop(self) -> None:
        t0 = time.monotonic()
        while not self._stop.is_set():
            due = int((time.monotonic() - t0) * self.rate_hz)
            while self.sent < due:
                self.session.get(self.key, self._on_reply, timeout=5.0)
                self.sent += 1
            time.sleep(0.005)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(10)
        self.session.close()


def _state_event(live, state: str, mark: int = 0, timeout: float = 60.0) -> dict:
    """The first event of the job entering ``state`` among the events from index ``mark`` on."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        with live.client._lock:
            for e in live.client.events[mark:]:
                if e["kind"] == "state" and e["state"] == state:
                    return e
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for state {state}; last state {live.client.state()}")


def _mark(live) -> int:
    with live.client._lock:
        return len(live.client.events)


def _named_session(port: int) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("client"))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    return zenoh.open(conf)


def _cmd(session: zenoh.Session, prefix: str, verb: str) -> dict:
    """As ``ductpaint cmd`` sends it: with this session's source info (its own rate-limit bucket)."""
    replies = [r.ok for r in session.get(f"{prefix}/cmd/{verb}", timeout=10.0,
                                         source_info=zenoh.SourceInfo(session.id, 0)) if r.ok is not None]
    assert len(replies) == 1, (verb, replies)
    return json.loads(replies[0].payload.to_string())


def test_stop_and_pause_get_through_a_flood_of_queries(live, short_plan):
    folder, _ = short_plan
    prefix = live.rig.cell.zenoh.prefix
    op = _named_session(live.port)
    assert _cmd(op, prefix, "speed")["error"] is not None  # a refusal by the job: the session works
    assert live.client.cmd("load", {"plan": str(folder)})["ok"]
    assert _cmd(op, prefix, "enable")["ok"]
    _state_event(live, "ready")
    assert _cmd(op, prefix, "start")["ok"]
    _state_event(live, "running")
    flood = Flooder(prefix, live.port)
    try:
        assert flood.got_busy.wait(30), "the flood was never rate-limited"
        taken = []
        for _ in range(2):  # pause (stop lane) and resume (the rate-limited lane, another session) twice
            mark = _mark(live)
            r = _cmd(op, prefix, "pause")
            assert r["ok"] and r["state"] == "pausing", r
            taken.append(r["stop_lane"]["taken_cycle"] - r["stop_lane"]["queued_cycle"])
            _state_event(live, "paused", mark)
            mark = _mark(live)
            r = _cmd(op, prefix, "resume")
            assert r["ok"], r  # another session's flood does not use up this session's rate
            _state_event(live, "running", mark)
        mark = _mark(live)
        r = live.client.cmd("stop")  # an anonymous session, like the flooder: the stop lane has no rate limit
        assert r["ok"] and r["state"] == "stopping", r
        taken.append(r["stop_lane"]["taken_cycle"] - r["stop_lane"]["queued_cycle"])
        _state_event(live, "stopped", mark)
    finally:
        flood.close()
        op.close()
    # the job acted on each in the first or second cycle after it was queued (the cycle that took it)
    assert all(1 <= n <= 2 for n in taken), taken
    assert flood.busy > 0 and flood.ok > 0  # the flood was answered, partly refused as busy, throughout
    accepted = [e["verb"] for e in live.client.events if e["kind"] == "command" and e["ok"]]
    assert accepted[-5:] == ["pause", "resume", "pause", "resume", "stop"]


def test_the_stop_lane_is_never_full_and_goes_first():
    port = CommandPort()
    for i in range(MAX_QUEUED):
        assert port.post("status", {"i": i})
    assert not port.post("status")  # the ordinary queue is full
    ws = [port.urgent("stop") for _ in range(500)]  # a flood of stops: one command
    port.urgent("retract")
    port.urgent("stop")
    got = port.drain()
    assert [c.verb for c in got[:3]] == ["stop", "retract", "stop"] and len(got) == 3 + 4
    assert all(w.taken == 1 and w.queued == 0 for w in ws)
    port.deliver([_reply(got[0])], "stopping")
    assert all(w.event.is_set() and w.reply.ok for w in ws)


def _reply(c: Command):
    from ductpaint.streamer.interface import Reply

    return Reply(c.token, True, "stopping", None)


def test_rate_limit_per_session():
    now = [0.0]
    lim = RateLimit(rate_hz=10.0, burst=SESSION_BURST, clock=lambda: now[0])
    assert all(lim.allow("a") for _ in range(SESSION_BURST))
    assert not lim.allow("a")  # a's burst used up
    assert lim.allow("b")  # another session is not
    now[0] = 0.5
    assert sum(lim.allow("a") for _ in range(10)) == 5  # 10 per second again
