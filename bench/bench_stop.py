"""Benchmark of the stop lane under a flood. ``python bench/bench_stop.py [--trials N] [--rate HZ] [--json]``

The streamer runs as the service runs it (real-time cycle at the cell's period, simulated drives and gun node
in a thread of this process, the Zenoh session on loopback). A second process floods the service with
``status`` queries at ``--rate`` per second (1000 by default) without waiting for replies. A third session,
the operator's, sends ``pause`` while the job runs, waits for ``paused`` (from the events), sends ``resume``,
waits for ``running``, ``--trials`` times, then ``stop``.

For every pause and the stop it prints the cycles from the query to the job acting on it: the cycle count when
the query was sent (read from the cycle) against the job time of the job's ``command`` event (the cycle that
acted; 1 = the very next cycle), and the stop lane's own count (cycles from the query's arrival in Zenoh's
callback to the cycle that took it). Distributions: median, p99, max. Nothing here is a pass/fail test.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import socket
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ductpaint.cell import load_cell
from ductpaint.plans.synthetic import synthetic_plan
from ductpaint.service.runner import Streamer
from ductpaint.service.service import SIM_FE_WINDOW_SCALE, SIM_HEARTBEAT_TIMEOUT_S, SIM_OVERRUN_LIMIT
from ductpaint.service.sim_rig import boot_sim
from ductpaint.streamer.prepared import prepare_plan

CELL = Path(__file__).resolve().parents[1] / "config" / "cell.yaml"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _session(port: int, mode: str = "client"):
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    return zenoh.open(conf)


def flood(port: int, key: str, rate_hz: float, stop, counts) -> None:
    """In its own process: ``rate_hz`` queries a second on ``key``, replies counted, never awaited."""
    s = _session(port)
    lock = threading.Lock()

    def on_reply(r) -> None:
        if r.ok is not None:
            busy = b'"busy' in r.ok.payload.to_bytes()
            with lock:
                counts[1 if busy else 0] += 1

    querier = s.declare_querier(key, timeout=5.0)  # cheaper per query than session.get
    t0, sent = time.monotonic(), 0
    while not stop.is_set():
        due = int((time.monotonic() - t0) * rate_hz)
        while sent < due:
            querier.get(on_reply)
            sent += 1
        time.sleep(0.002)
    counts[2] = sent
    counts[3] = time.monotonic() - t0
    time.sleep(0.5)
    s.close()


def _cmd(session, prefix: str, verb: str) -> dict:
    import zenoh

    for r in session.get(f"{prefix}/cmd/{verb}", timeout=10.0, source_info=zenoh.SourceInfo(session.id, 0)):
        if r.ok is not None:
            return json.loads(r.ok.payload.to_string())
    raise RuntimeError(f"no reply to {verb}")


def _wait_state(events: list, mark: int, state: str, timeout_s: float = 60.0) -> int:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for i in range(mark, len(events)):
            e = events[i]
            if e.get("kind") == "state" and e.get("state") == state:
                return i
        time.sleep(0.005)
    raise RuntimeError(f"no state {state} within {timeout_s:g} s")


def _command_event(events: list, mark: int, verb: str) -> dict:
    end = time.monotonic() + 10.0
    while time.monotonic() < end:
        for e in events[mark:]:
            if e.get("kind") == "command" and e.get("verb") == verb:
                return e
        time.sleep(0.002)
    raise RuntimeError(f"no command event for {verb}")


def _dist(a: list[int]) -> dict:
    x = np.asarray(a, dtype=float)
    return {"n": int(x.size), "median": float(np.median(x)), "p99": float(np.percentile(x, 99)),
            "max": int(x.max())}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=30, help="pause/resume rounds (30)")
    ap.add_argument("--rate", type=float, default=1000.0, help="flood queries per second (1000)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    base = load_cell(CELL)
    hb = base.heartbeat
    cell = dataclasses.replace(  # as `ductpaint run --sim` does
        base, heartbeat=dataclasses.replace(hb, consumer_timeout_s=max(hb.consumer_timeout_s,
                                                                       SIM_HEARTBEAT_TIMEOUT_S)),
        joints=tuple(dataclasses.replace(j, following_error_window=j.following_error_window * SIM_FE_WINDOW_SCALE)
                     for j in base.joints))
    port = _free_port()
    rig = boot_sim(cell, realtime=True)
    streamer = Streamer(rig.cell, rig.drivers, realtime=True, listen=[f"tcp/127.0.0.1:{port}"],
                        overrun_limit=SIM_OVERRUN_LIMIT)
    period = rig.cell.period_s
    plan = synthetic_plan(rig.cell, duration_s=60.0 + 6.0 * args.trials, rings=4, name="bench-stop")
    done = threading.Event()
    runner = threading.Thread(target=streamer.run, args=(lambda job: done.is_set(), 1e9), daemon=True)
    runner.start()
    events = streamer.io.events
    prefix = rig.cell.zenoh.prefix
    ctx = mp.get_context("spawn")
    stop_flood, counts = ctx.Event(), ctx.Array("d", 4)
    flooder = None
    op = _session(port)
    to_act, lane = [], []
    try:
        time.sleep(0.5)
        streamer.port.submit("load", {"prepared": prepare_plan(plan, rig.cell)})
        mark = len(events)
        assert _cmd(op, prefix, "enable")["ok"]
        _wait_state(events, mark, "ready")
        mark = len(events)
        assert _cmd(op, prefix, "start")["ok"]
        _wait_state(events, mark, "running")
        flooder = ctx.Process(target=flood, args=(port, f"{prefix}/cmd/status", args.rate, stop_flood, counts))
        flooder.start()
        time.sleep(2.0)  # the flood under way
        for i in range(args.trials + 1):
            verb = "stop" if i == args.trials else "pause"
            mark = len(events)
            k_send = streamer.cycle.k  # the next cycle to run
            r = _cmd(op, prefix, verb)
            if not r["ok"]:
                raise RuntimeError(f"{verb} refused: {r}")
            ev = _command_event(events, mark, verb)
            to_act.append(round(ev["t"] / period) - k_send + 1)
            lane.append(r["stop_lane"]["taken_cycle"] - r["stop_lane"]["queued_cycle"])
            _wait_state(events, mark, "paused" if verb == "pause" else "stopped")
            if verb == "pause":
                mark = len(events)
                r = _cmd(op, prefix, "resume")
                if not r["ok"]:
                    raise RuntimeError(f"resume refused: {r}")
                _wait_state(events, mark, "running")
    finally:
        stop_flood.set()
        if flooder is not None:
            flooder.join(20)
        op.close()
        done.set()
        runner.join(20)
        summary = streamer.close()
        rig.close()
    sent, seconds = counts[2], counts[3]
    out = {"period_ms": period * 1e3, "trials": len(to_act),
           "flood": {"rate_hz": args.rate, "sent": int(sent), "achieved_hz": round(sent / seconds, 1) if seconds
                     else 0.0, "answered_ok": int(counts[0]), "answered_busy": int(counts[1])},
           "cycles_query_to_act": _dist(to_act), "cycles_in_stop_lane": _dist(lane),
           "overruns": summary["cycle"]["overruns"], "realtime": summary.get("realtime")}
    if args.json:
        print(json.dumps(out))
    else:
        f = out["flood"]
        print(f"flood: {f['sent']} status queries at {f['achieved_hz']} /s (asked {args.rate:g}); answered "
              f"{f['answered_ok']} ok, {f['answered_busy']} busy (rate limit per session)")
        for name, d in (("query sent -> job acted", out["cycles_query_to_act"]),
                        ("arrived in Zenoh's callback -> taken by the cycle", out["cycles_in_stop_lane"])):
            print(f"cycles {name}: median {d['median']:g}, p99 {d['p99']:g}, max {d['max']} (n={d['n']}, "
                  f"{period * 1e3:g} ms cycle)")
        print(f"cycle overruns during the run: {out['overruns']}; {out['realtime']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
