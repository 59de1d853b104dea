"""Benchmark of the streamer's control loop. ``python bench/bench_loop.py [--json] [--seconds S]``

1. Compute time per cycle (read → update → write → sync → snapshot/event hand-over; 10 axes, gun, Zenoh
   publishing to a subscriber) at 4 ms and 1 ms, on the wall clock with the real-time settings where granted.
   The simulated cell stands for hardware: it is stepped in lock-step right after each cycle's hand-over, on
   the real clock, outside the timed region (its step time and the sum are reported too). Once more at 4 ms
   with the simulated cell in a thread of this process (it takes GIL slices inside the timed region: the
   pessimistic figure of the earlier bench).
2. Wake-up lateness of that loop against a bare timer loop (same clock, same settings, no work) measured in the
   same run: the ratio of the p99s says what the loop adds.
3. Virtual-time speed: seconds of plan per second of wall time in lock-step with the simulated cell, and the
   same for the streamer's own update alone (what the streamer costs without drivers and simulator). The
   controller's compute per cycle in lock-step (no sleep between cycles: warm caches) is reported too.
4. The machine's own wake-up penalty: a fixed reference workload (Python and small numpy operations, like the
   cycle's) timed right after each wake-up of a timer loop at 4 ms and 1 ms, against the same workload run
   back to back. On a shared VM, code that just woke from a 4 ms sleep runs several times slower than the
   same code run hot; this puts the loop's real-time compute figures in proportion.

Figures are distributions (p50/p99/max) and ratios measured in one run; nothing here is a pass/fail test.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import socket
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ductpaint.cell import load_cell
from ductpaint.plans.synthetic import synthetic_plan
from ductpaint.service.runner import END_STATES, Streamer
from ductpaint.service.script import ScriptFeed
from ductpaint.service.sim_rig import boot_sim
from ductpaint.streamer.clock import RealClock
from ductpaint.streamer.interface import Command, Inputs
from ductpaint.streamer.job import Job
from ductpaint.streamer.prepared import prepare_plan
from ductpaint.streamer.rt import GcPaused, make_realtime, undo_realtime

CELL = Path(__file__).resolve().parents[1] / "config" / "cell.yaml"


def _pct(a: np.ndarray) -> dict:
    a = np.asarray(a) * 1e3
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max()),
            "n": int(a.size)}


def bare_timer(period_s: float, cycles: int) -> np.ndarray:
    """Lateness of a loop that only sleeps to absolute deadlines, on a real-time thread like the cycle's."""
    out = np.zeros(cycles)

    def run() -> None:
        make_realtime()
        clock = RealClock()
        t0 = clock.now() + period_s
        with GcPaused():
            for k in range(cycles):
                d = t0 + k * period_s
                clock.sleep_until(d)
                out[k] = clock.now() - d
        undo_realtime()

    th = threading.Thread(target=run)
    th.start()
    th.join()
    return out


_REF_A = np.arange(10.0)


def _reference_work() -> None:
    """About 20 µs of the cycle's kind of work when hot: Python arithmetic and 10-element numpy operations."""
    s = 0.0
    for i in range(20):
        _REF_A * 2.0 + 1.0
        s += i


def reference_after_wake(period_s: float, cycles: int) -> np.ndarray:
    """The reference workload's time right after each wake-up of a real-time timer loop (0: back to back)."""
    out = np.zeros(cycles)

    def run() -> None:
        make_realtime()
        clock = RealClock()
        t0 = clock.now() + max(period_s, 1e-3)
        with GcPaused():
            for k in range(cycles):
                if period_s:
                    clock.sleep_until(t0 + k * period_s)
                w = time.perf_counter()
                _reference_work()
                out[k] = time.perf_counter() - w
        undo_realtime()

    th = threading.Thread(target=run)
    th.start()
    th.join()
    return out[50:]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def loop_realtime(period_s: float, seconds: float, sim_thread: bool = False) -> dict:
    """The loop on the wall clock. The simulated devices stand for separate hardware: by default they are
    stepped in lock-step right after the cycle's hand-over, on the real clock, outside the timed region (the
    compute figure is the controller's own work: read → update → write → sync → snapshot/event hand-over);
    their step time is reported beside it. ``sim_thread``: they run in a thread of this process instead,
    taking GIL slices inside the controller's timed region (the pessimistic figure)."""
    import zenoh

    cell = load_cell(CELL)
    # a 1 ms cycle does not fit a 1 Mbit/s bus (the drivers refuse it); on the virtual bus the bench measures
    # the loop anyway, with the bus-load budget lifted
    bus = dataclasses.replace(cell.bus, load_budget=10.0) if period_s < 0.004 else cell.bus
    cell = dataclasses.replace(cell, period_s=period_s, bus=bus)
    rig = boot_sim(cell, realtime=sim_thread)
    port = _free_port()
    try:
        plan = synthetic_plan(rig.cell, duration_s=max(seconds, 8.0), rings=2)
        feed = ScriptFeed([], prepare_plan(plan, rig.cell))
        st = Streamer(rig.cell, rig.drivers, realtime=True, listen=[f"tcp/127.0.0.1:{port}"], script=feed,
                      overrun_limit=10**9)
        if not sim_thread:
            st.cycle.sim = rig.sim  # lock-step on the real clock (the Streamer leaves it out in real time)
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps("peer"))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        client = zenoh.open(conf)
        got = {"state": 0}
        sub = client.declare_subscriber(f"{rig.cell.zenoh.prefix}/state",
                                        lambda s: got.__setitem__("state", got["state"] + 1))
        time.sleep(0.3)
        limit = seconds
        st.run(lambda job: st.cycle.k * period_s >= limit, max_job_s=limit + 1)  # the loop runs on in a fault
        summary = st.close()
        sub.undeclare()
        client.close()
    finally:
        rig.close()
    n = min(st.cycle.stats.cycles, len(st.cycle.stats.compute_s))
    skip = int(0.5 / period_s)  # the boot-to-loop transition
    c = st.cycle.stats.compute_s[skip:n]
    w = st.cycle.stats.late_s[skip:n]
    u = st.cycle.stats.update_s[skip:n]
    sim = st.cycle.stats.sim_s[skip:n]
    return {"period_ms": period_s * 1e3, "sim": "thread" if sim_thread else "lock-step, outside the timed region",
            "compute_ms": _pct(c), "update_ms": _pct(u), "lateness_ms": _pct(w),
            "sim_step_ms": None if sim_thread else _pct(sim),
            "compute_plus_sim_ms": None if sim_thread else _pct(c + sim),
            "overruns": st.cycle.stats.overruns, "state": summary["state"], "states_received": got["state"],
            "faults": [f["text"] for f in summary["faults"]],
            "realtime": st.rt_report, "_late": w}


def virtual_speed(seconds: float) -> dict:
    cell = load_cell(CELL)
    rig = boot_sim(cell)
    try:
        plan = synthetic_plan(rig.cell, duration_s=seconds, rings=2)
        feed = ScriptFeed([], prepare_plan(plan, rig.cell))
        st = Streamer(rig.cell, rig.drivers, sim=rig.sim, zenoh=False, script=feed)
        # each cycle and its simulator step timed (two perf_counter calls each, under 1 % of a cycle): the
        # controller's own compute per cycle, hot
        cyc, simt = [], []
        sim_step, cycle_step = rig.sim.step, st.cycle.step

        def timed_sim(now: float) -> None:
            t = time.perf_counter()
            sim_step(now)
            simt.append(time.perf_counter() - t)

        def timed_cycle():
            t = time.perf_counter()
            r = cycle_step()
            cyc.append(time.perf_counter() - t)
            return r

        rig.sim.step, st.cycle.step = timed_sim, timed_cycle
        w0 = time.perf_counter()
        st.run(lambda job: feed.finished and job.state in END_STATES, max_job_s=seconds * 3 + 10)
        wall = time.perf_counter() - w0
        st.close()
    finally:
        rig.close()
    hot = np.array(cyc) - np.array(simt)
    job_s = st.cycle.k * cell.period_s
    # the streamer's own update alone, fed the feedback of perfectly following drives
    job = Job(cell)
    prepared = prepare_plan(plan, cell)
    q = np.array([0.5 * (j.position_min + j.position_max) for j in cell.joints])
    cmds = [Command("load", {"prepared": prepared}), Command("enable")]
    enabled = False
    k = 0
    w0 = time.perf_counter()
    while True:
        c = cmds if k == 0 else ([Command("start")] if job.state == "ready" else [])
        out = job.update(Inputs(k * cell.period_s, q, np.zeros_like(q), enabled, False, (), c))
        enabled = enabled or any(r == "enable" for r, _ in out.requests)
        q = out.positions
        k += 1
        if job.state == "done" or k > 10**6:
            break
        if k % 10 == 0:
            job.sample()  # the 25 Hz snapshot at 4 ms (the cycle hands over the sample)
    core_wall = time.perf_counter() - w0
    return {"plan_s": plan.duration_s, "job_s": job_s, "wall_s": wall, "plan_s_per_wall_s": plan.duration_s / wall,
            "streamer_update_us": core_wall / k * 1e6,
            "streamer_alone_plan_s_per_wall_s": plan.duration_s / core_wall,
            "others_us_per_cycle": (wall / st.cycle.k - core_wall / k) * 1e6,
            "controller_hot_ms": _pct(hot), "sim_step_hot_ms": _pct(np.array(simt))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--seconds", type=float, default=6.0, help="wall seconds per real-time loop (default 6)")
    args = ap.parse_args()
    out: dict = {"loops": []}
    for period, sim_thread in ((0.004, False), (0.001, False), (0.004, True)):
        res = loop_realtime(period, args.seconds, sim_thread)
        bare = bare_timer(period, len(res["_late"]))
        late = res.pop("_late")
        res["bare_timer_lateness_ms"] = _pct(bare)
        res["lateness_p99_ratio"] = float(np.percentile(late, 99) / max(np.percentile(bare, 99), 1e-9))
        res["compute_p99_share_of_period"] = res["compute_ms"]["p99"] / (period * 1e3)
        out["loops"].append(res)
    out["virtual"] = virtual_speed(20.0)
    hot = _pct(reference_after_wake(0.0, 1500))
    out["reference_work_ms"] = {"back_to_back": hot}
    for period in (0.004, 0.001):
        after = _pct(reference_after_wake(period, int(3.0 / period)))
        out["reference_work_ms"][f"after_wake_{period * 1e3:g}ms"] = after
        out["reference_work_ms"][f"wake_penalty_p50_{period * 1e3:g}ms"] = after["p50"] / hot["p50"]
    if args.json:
        print(json.dumps(out))
        return 0
    for r in out["loops"]:
        print(f"cycle {r['period_ms']:g} ms: compute p50 {r['compute_ms']['p50']:.3f} p99 {r['compute_ms']['p99']:.3f} "
              f"max {r['compute_ms']['max']:.3f} ms (p99 = {r['compute_p99_share_of_period']:.0%} of the period), "
              f"{r['overruns']} overruns in {r['compute_ms']['n']} cycles; of it job.update p50 "
              f"{r['update_ms']['p50']:.3f} p99 {r['update_ms']['p99']:.3f} ms; end state {r['state']}; "
              f"simulated cell: {r['sim']}")
        if r["sim_step_ms"] is not None:
            cs = r["compute_plus_sim_ms"]
            print(f"  simulated cell step p50 {r['sim_step_ms']['p50']:.3f} p99 {r['sim_step_ms']['p99']:.3f} ms; "
                  f"controller + sim step p50 {cs['p50']:.3f} p99 {cs['p99']:.3f} max {cs['max']:.3f} ms "
                  f"(p99 = {cs['p99'] / r['period_ms']:.0%} of the period)")
        b = r["bare_timer_lateness_ms"]
        print(f"  wake-up lateness p50 {r['lateness_ms']['p50']:.3f} p99 {r['lateness_ms']['p99']:.3f} max "
              f"{r['lateness_ms']['max']:.3f} ms; bare timer p50 {b['p50']:.3f} p99 {b['p99']:.3f} max {b['max']:.3f}"
              f" ms; p99 ratio {r['lateness_p99_ratio']:.2f}; states received {r['states_received']}")
        print(f"  {r['realtime']}")
    v = out["virtual"]
    print(f"virtual time: {v['plan_s']:g} s plan in {v['wall_s']:.2f} s wall = {v['plan_s_per_wall_s']:.1f} s of plan "
          f"per wall second (with drivers and simulated cell); streamer update alone {v['streamer_update_us']:.0f} µs"
          f"/cycle = {v['streamer_alone_plan_s_per_wall_s']:.0f} s/s; drivers + simulator "
          f"{v['others_us_per_cycle']:.0f} µs/cycle")
    h = v["controller_hot_ms"]
    print(f"  controller compute per cycle in lock-step (hot, no sleep): p50 {h['p50']:.3f} p99 {h['p99']:.3f} ms; "
          f"simulated cell step p50 {v['sim_step_hot_ms']['p50']:.3f} ms")
    ref = out["reference_work_ms"]
    print(f"reference workload: back to back p50 {ref['back_to_back']['p50'] * 1e3:.0f} µs; right after a wake-up "
          f"at 4 ms p50 {ref['after_wake_4ms']['p50'] * 1e3:.0f} p99 {ref['after_wake_4ms']['p99'] * 1e3:.0f} µs "
          f"({ref['wake_penalty_p50_4ms']:.1f}×), at 1 ms p50 {ref['after_wake_1ms']['p50'] * 1e3:.0f} p99 "
          f"{ref['after_wake_1ms']['p99'] * 1e3:.0f} µs ({ref['wake_penalty_p50_1ms']:.1f}×): the machine's own "
          "cost of waking")
    return 0


if __name__ == "__main__":
    sys.exit(main())
