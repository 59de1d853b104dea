"""Benchmark of the stop lane under a flood. ``python bench/bench_stop.py [--trials N] [--rate HZ] [--flooders K]
[--json]``

The streamer runs as the service runs it (real-time cycle at the cell's period, simulated drives and gun node
in a thread of this process, the Zenoh session on loopback). ``--flooders`` other processes, each with its own
Zenoh session, flood the service with ``status`` queries, ``--rate`` a second in all (1000 by default), without
waiting for the replies. The operator is one more process: it sends ``pause`` while the job runs, waits for
``paused`` on …/event, sends ``resume``, waits for ``running``, ``--trials`` times, then ``stop``; between the
commands it sends a bare query to an echo queryable declared in the service's own session (its callback replies
at once with the time it ran: Zenoh's delivery into this process, GIL included, with nothing of the service in
the way). All processes are started before the control thread takes its CPU, so they run on any CPU.

Phases, in one run: (1) no flood: stop-lane commands and echoes; (2) the flood on: the same; (3) the flood on a
bare Zenoh process (a queryable that replies from its callback, no streamer): Zenoh and Python alone on this
machine under the same flood.

For every stop-lane command it prints, from the operator's clock (CLOCK_MONOTONIC, shared by the processes):
query sent → the service's Zenoh callback (delivery), callback → the cycle that took it (pick-up), and query sent
→ the cycle that took it (the job acts in that cycle: it is the ``command`` event's cycle), in ms, and in cycles
(1 = the first cycle that started after the query was sent). Distributions: median, p90, p99, max. Nothing here
is a pass/fail test.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import os
import socket
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

CELL = Path(__file__).resolve().parents[1] / "config" / "cell.yaml"
ECHO = "bench/echo"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _conf(port: int, mode: str = "client", listen: bool = False):
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    conf.insert_json5("listen/endpoints" if listen else "connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    return conf


def _session(port: int):
    import zenoh

    end = time.monotonic() + 30.0
    while True:
        try:
            return zenoh.open(_conf(port))
        except zenoh.ZError:
            if time.monotonic() > end:
                raise
            time.sleep(0.1)


def _any_cpu() -> None:
    os.sched_setaffinity(0, range(os.cpu_count() or 1))


def flood(port: int, key: str, rate_hz: float, go, stop, counts, i: int) -> None:
    """In its own process: ``rate_hz`` queries a second on ``key`` while ``go`` is set and ``stop`` is not;
    replies counted, never awaited. counts[4i:4i+4] = ok, busy, sent, seconds flooding."""
    _any_cpu()
    s = _session(port)
    got = [0, 0]

    def on_reply(r) -> None:  # one Zenoh thread calls it: no lock needed for a count
        if r.ok is not None:
            got[1 if b'"busy' in r.ok.payload.to_bytes() else 0] += 1

    querier = s.declare_querier(key, timeout=5.0)  # cheaper per query than session.get
    sent, seconds = 0, 0.0
    while not stop.is_set():
        if not go.wait(0.05):
            continue
        t0, n = time.monotonic(), 0
        while go.is_set() and not stop.is_set():
            due = int((time.monotonic() - t0) * rate_hz)
            while n < due:
                querier.get(on_reply)
                n += 1
            time.sleep(0.001)
        sent, seconds = sent + n, seconds + time.monotonic() - t0
    time.sleep(0.5)
    counts[4 * i:4 * i + 4] = [got[0], got[1], sent, seconds]
    s.close()


def bare_server(port: int, ready, stop) -> None:
    """A Zenoh process with nothing but queryables that reply from their callback (phase 3)."""
    import zenoh

    _any_cpu()
    s = zenoh.open(_conf(port, "peer", listen=True))
    busy = b'{"ok":false,"state":"idle","error":"busy"}'
    q1 = s.declare_queryable("ductpaint/bare/cmd/*", lambda q: q.reply(q.key_expr, busy))
    q2 = s.declare_queryable(ECHO, lambda q: q.reply(ECHO, repr(time.monotonic())))
    ready.set()
    stop.wait()
    q1.undeclare()
    q2.undeclare()
    s.close()


def operator(port: int, prefix: str, plan: list, results, go=None) -> None:
    """In its own process: the commands of ``plan`` (("echo", n) | ("pause-resume", n) | ("stop", 1) | ("wait",
    seconds) | ("mark", name): the phase of what follows; "flood" sets ``go``); results gets [(phase, verb,
    t_sent, t_reply, reply)]."""
    import zenoh

    _any_cpu()
    s = _session(port)
    events: list[dict] = []
    cond = threading.Condition()

    def on_event(sample) -> None:
        with cond:
            events.append(json.loads(sample.payload.to_bytes()))
            cond.notify_all()

    sub = s.declare_subscriber(f"{prefix}/event", on_event)
    src = zenoh.SourceInfo(s.id, 0)
    out, phase = [], ""

    def ask(key: str, verb: str) -> dict:
        t = time.monotonic()
        replies = [r.ok for r in s.get(key, timeout=10.0, source_info=src) if r.ok is not None]
        t_reply = time.monotonic()
        if not replies:
            raise RuntimeError(f"no reply to {key}")
        body = replies[0].payload.to_bytes()
        r = {"t_callback": float(body)} if verb == "echo" else json.loads(body)
        out.append((phase, verb, t, t_reply, r))
        return r

    def wait_state(mark: int, state: str) -> None:
        with cond:
            ok = cond.wait_for(lambda: any(e.get("kind") == "state" and e.get("state") == state
                                           for e in events[mark:]), 60.0)
        if not ok:
            raise RuntimeError(f"no state {state} within 60 s")

    try:
        for what, n in plan:
            if what == "mark":
                phase = n
                if n == "flood" and go is not None:
                    go.set()
            elif what == "wait":
                time.sleep(n)
            elif what == "echo":
                for _ in range(n):
                    ask(ECHO, "echo")
                    time.sleep(0.01)
            elif what in ("pause-resume", "stop"):
                for _ in range(n):
                    verb = "pause" if what == "pause-resume" else "stop"
                    with cond:
                        mark = len(events)
                    r = ask(f"{prefix}/cmd/{verb}", verb)
                    if not r["ok"]:
                        raise RuntimeError(f"{verb} refused: {r}")
                    wait_state(mark, "paused" if verb == "pause" else "stopped")
                    if verb == "pause":
                        with cond:
                            mark = len(events)
                        r = ask(f"{prefix}/cmd/resume", "resume")
                        if not r["ok"]:
                            raise RuntimeError(f"resume refused: {r}")
                        wait_state(mark, "running")
                    ask(ECHO, "echo")
    except Exception as exc:
        out.append(("error", str(exc), 0.0, 0.0, {}))
    results.put(out)
    sub.undeclare()
    s.close()


def _dist(a, digits: int = 2) -> dict:
    x = np.asarray(a, dtype=float)
    if not x.size:
        return {"n": 0}
    return {"n": int(x.size), "median": round(float(np.median(x)), digits),
            "p90": round(float(np.percentile(x, 90)), digits), "p99": round(float(np.percentile(x, 99)), digits),
            "max": round(float(x.max()), digits)}


def _bare_phase(ctx, rate: float, flooders: int, n_echo: int) -> dict:
    """Phase 3: the same flood on a bare Zenoh process; echo delivery from another process."""
    port = _free_port()
    ready, stop, go = ctx.Event(), ctx.Event(), ctx.Event()
    counts = ctx.Array("d", 4 * flooders)
    results = ctx.Queue()
    server = ctx.Process(target=bare_server, args=(port, ready, stop))
    server.start()
    ready.wait(30)
    fl = [ctx.Process(target=flood, args=(port, "ductpaint/bare/cmd/status", rate / flooders, go, stop, counts, i))
          for i in range(flooders)]
    for p in fl:
        p.start()
    go.set()
    time.sleep(1.0)
    op = ctx.Process(target=operator, args=(port, "ductpaint/bare", [("mark", "bare"), ("echo", n_echo)],
                                            results))
    op.start()
    got = results.get(timeout=120)
    op.join(10)
    go.clear()
    stop.set()
    for p in fl:
        p.join(20)
    server.join(20)
    delivery = [(r["t_callback"] - t) * 1e3 for _, v, t, _, r in got if v == "echo"]
    rtt = [(t2 - t) * 1e3 for _, v, t, t2, _ in got if v == "echo"]
    return {"echo_delivery_ms": _dist(delivery), "echo_rtt_ms": _dist(rtt), "flood": _flood_figures(counts, flooders)}


def _flood_figures(counts, flooders: int) -> dict:
    c = np.asarray(counts[:], dtype=float).reshape(flooders, 4)
    sent, seconds = c[:, 2].sum(), c[:, 3].max()
    return {"sent": int(sent), "achieved_hz": round(sent / seconds, 1) if seconds else 0.0,
            "answered_ok": int(c[:, 0].sum()), "answered_busy": int(c[:, 1].sum())}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=30, help="pause/resume rounds per phase (30)")
    ap.add_argument("--rate", type=float, default=1000.0, help="flood queries per second, all flooders (1000)")
    ap.add_argument("--flooders", type=int, default=2, help="flooding processes, one session each (2)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    from ductpaint.cell import load_cell
    from ductpaint.plans.synthetic import synthetic_plan
    from ductpaint.service.runner import Streamer
    from ductpaint.service.service import SIM_FE_WINDOW_SCALE, SIM_HEARTBEAT_TIMEOUT_S, SIM_OVERRUN_LIMIT
    from ductpaint.service.sim_rig import boot_sim
    from ductpaint.streamer.prepared import prepare_plan

    base = load_cell(CELL)
    hb = base.heartbeat
    cell = dataclasses.replace(  # as `ductpaint run --sim` does
        base, heartbeat=dataclasses.replace(hb, consumer_timeout_s=max(hb.consumer_timeout_s,
                                                                       SIM_HEARTBEAT_TIMEOUT_S)),
        joints=tuple(dataclasses.replace(j, following_error_window=j.following_error_window * SIM_FE_WINDOW_SCALE)
                     for j in base.joints))
    prefix = cell.zenoh.prefix
    ctx = mp.get_context("spawn")
    # every other process first, while this process may still run on any CPU (the control thread takes one)
    port = _free_port()
    go, stop_flood = ctx.Event(), ctx.Event()
    counts = ctx.Array("d", 4 * args.flooders)
    results = ctx.Queue()
    n_echo = max(10, args.trials)
    plan_ops = [("wait", 1.0), ("mark", "quiet"), ("echo", n_echo), ("pause-resume", args.trials),
                ("mark", "flood"), ("wait", 2.0), ("echo", n_echo), ("pause-resume", args.trials), ("stop", 1)]
    flooders = [ctx.Process(target=flood, args=(port, f"{prefix}/cmd/status", args.rate / args.flooders, go,
                                                stop_flood, counts, i)) for i in range(args.flooders)]
    op = ctx.Process(target=operator, args=(port, prefix, plan_ops, results, go))

    rig = boot_sim(cell, realtime=True)
    streamer = Streamer(rig.cell, rig.drivers, realtime=True, listen=[f"tcp/127.0.0.1:{port}"],
                        overrun_limit=SIM_OVERRUN_LIMIT)
    period = rig.cell.period_s
    zio = streamer.zio
    echo = zio.session.declare_queryable(ECHO, lambda q: q.reply(ECHO, repr(time.monotonic())))
    # instruments: when each stop-lane query reached the Zenoh callback, when each cycle took its commands
    arrivals: list[tuple[str, float]] = []
    lane = zio._stop_lane

    def timed_lane(query, verb):
        arrivals.append((verb, time.monotonic()))
        lane(query, verb)

    zio._stop_lane = timed_lane
    drain_t = np.zeros(1 << 20)
    drain = streamer.port.drain

    def timed_drain():
        drain_t[(streamer.port.drains + 1) % drain_t.size] = time.monotonic()
        return drain()

    streamer.port.drain = timed_drain
    plan = synthetic_plan(rig.cell, duration_s=120.0 + 12.0 * args.trials, rings=4, name="bench-stop")
    done = threading.Event()
    runner = threading.Thread(target=streamer.run, args=(lambda job: done.is_set(), 1e9), daemon=True)
    for p in flooders:
        p.start()
    op_started = False
    got: list = []
    try:
        runner.start()
        time.sleep(0.5)
        streamer.port.submit("load", {"prepared": prepare_plan(plan, rig.cell)})
        for verb, state in (("enable", "ready"), ("start", "running")):
            r = streamer.port.submit(verb, {}, 10.0)
            if not r.ok:
                raise RuntimeError(f"{verb}: {r.error}")
            end = time.monotonic() + 60
            while streamer.job.state != state and time.monotonic() < end:
                time.sleep(0.02)
        op.start()  # it turns the flood on for its second phase
        op_started = True
        got = results.get(timeout=60 + 30 * args.trials)
    finally:
        go.clear()
        stop_flood.set()
        for p in flooders:
            p.join(20)
        if op_started:
            op.join(20)
        done.set()
        runner.join(20)
        echo.undeclare()
        summary = streamer.close()
        rig.close()
    errors = [v for ph, v, *_ in got if ph == "error"]
    if errors:
        raise RuntimeError(f"operator: {errors[0]}; the job's faults: {streamer.job.faults}")
    flood_main = _flood_figures(counts, args.flooders)
    bare = _bare_phase(ctx, args.rate, args.flooders, n_echo)

    n_drains = streamer.port.drains
    times = drain_t[1:n_drains + 1]
    lane_cmds = [g for g in got if g[1] in ("pause", "stop")]
    if len(lane_cmds) != len(arrivals):
        raise RuntimeError(f"{len(lane_cmds)} stop-lane commands sent, {len(arrivals)} arrived")
    phases: dict[str, dict] = {}
    for name in ("quiet", "flood"):
        rows = [(g, a) for g, a in zip(lane_cmds, arrivals, strict=True) if g[0] == name]
        deliver, pickup, total, cycles, lane_c = [], [], [], [], []
        for (_, _, t_sent, _, r), (_, t_arr) in rows:
            taken = r["stop_lane"]["taken_cycle"]
            t_taken = drain_t[taken % drain_t.size]
            before = int(np.searchsorted(times, t_sent))  # cycles that took their commands before the send
            deliver.append((t_arr - t_sent) * 1e3)
            pickup.append((t_taken - t_arr) * 1e3)
            total.append((t_taken - t_sent) * 1e3)
            cycles.append(taken - before)
            lane_c.append(taken - r["stop_lane"]["queued_cycle"])
        echoes = [(r["t_callback"] - t) * 1e3 for ph, v, t, _, r in got if v == "echo" and ph == name]
        phases[name] = {"cycles_sent_to_act": _dist(cycles, 1), "ms_sent_to_act": _dist(total),
                        "ms_sent_to_callback": _dist(deliver), "ms_callback_to_cycle": _dist(pickup),
                        "cycles_callback_to_cycle": _dist(lane_c, 1), "ms_echo_delivery": _dist(echoes),
                        "within_2_cycles": f"{sum(c <= 2 for c in cycles)}/{len(cycles)}"}
    out = {"period_ms": period * 1e3, "flooders": args.flooders, "rate_hz": args.rate,
           "load_average": os.getloadavg()[0], "flood": flood_main, "quiet": phases["quiet"],
           "under_flood": phases["flood"], "bare_zenoh_under_flood": bare,
           "overruns": summary["cycle"]["overruns"], "realtime": summary.get("realtime")}
    if args.json:
        print(json.dumps(out))
        return 0
    f = flood_main
    print(f"flood: {f['sent']} status queries from {args.flooders} sessions at {f['achieved_hz']} /s (asked "
          f"{args.rate:g}); answered {f['answered_ok']} ok, {f['answered_busy']} busy (rate limit per session)")
    print(f"{period * 1e3:g} ms cycle; load average {out['load_average']:.1f}; cycle overruns {out['overruns']}; "
          f"{out['realtime']}")

    def line(name: str, d: dict, unit: str) -> str:
        return (f"  {name:<34} median {d['median']:g}, p90 {d['p90']:g}, p99 {d['p99']:g}, max {d['max']:g} "
                f"{unit} (n={d['n']})")

    for name, ph in (("no flood", phases["quiet"]), ("under the flood", phases["flood"])):
        print(f"{name}: acted on within 2 cycles: {ph['within_2_cycles']}")
        print(line("query sent -> job acted", ph["cycles_sent_to_act"], "cycles"))
        print(line("query sent -> job acted", ph["ms_sent_to_act"], "ms"))
        print(line("  sent -> service's callback", ph["ms_sent_to_callback"], "ms"))
        print(line("  callback -> cycle took it", ph["ms_callback_to_cycle"], "ms"))
        print(line("bare echo in the service session", ph["ms_echo_delivery"], "ms"))
    b = bare
    print(f"bare Zenoh process under the same flood ({b['flood']['achieved_hz']} /s):")
    print(line("echo sent -> callback", b["echo_delivery_ms"], "ms"))
    print(line("echo round trip", b["echo_rtt_ms"], "ms"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
