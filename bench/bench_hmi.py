"""The operator's screen: what its film costs a ring, and how many states a browser shows.

    python bench/bench_hmi.py [--plan PLAN] [--seconds S] [--no-browser] [--json]

1. The film (``ductpaint.hmi.film.FilmView``): the plan's rings laid out on the unrolled wall (FK of the
   plan), then the states (25 Hz) and gun events a job of the plan would publish fed in, and the film updated
   as each ring ends: the CPU time of each update (1-D model on the ring's samples, the screen's 5 mm grid)
   and the film at the end; again without the gun events (strokes from the states' gun flag alone). PLAN defaults to
   the reference plan that ``ductpaint demo`` caches in ``runs/reference-plan`` (planned here if missing).
2. The page (unless ``--no-browser`` or no /usr/bin/chromedriver): ``ductpaint run --sim`` with a synthetic
   plan, ``ductpaint hmi`` and headless chromium on loopback; a job started, then over S seconds of the
   service's clock (default 20): states published, states the screen received, distinct states the page
   showed, each per second of service time.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "service"))

from ductpaint.hmi.film import FilmView  # noqa: E402


def feed(v: FilmView, gun_events: bool, dt: float = 0.04):
    """Feed ``v`` the states (25 Hz) and gun events a job of its plan would publish; yields the CPU seconds of
    every film update and the film after it."""
    plan = v.plan
    ev = sorted(plan.gun_events, key=lambda e: e.t)
    ts = np.arange(0.0, plan.duration_s, dt)
    q = plan.trajectory().sample_many(ts)[0]
    k = 0
    on, flux = False, 0.0
    for i, t in enumerate(ts):
        while k < len(ev) and ev[k].t <= t:
            on, flux = ev[k].on, ev[k].flux_l_min
            if gun_events:
                v.gun_event(ev[k].t, on, flux)
            k += 1
        seg = next(s for s in plan.segments if s.t_start <= t < s.t_end)
        state = {"t": float(t), "state": "running", "plan": plan.name, "segment": seg.kind, "ring": seg.ring,
                 "pass": seg.pass_, "q_act": q[i].tolist(), "gun": {"on": on, "flux_l_min": flux}, "rings_done": 0}
        if v.add_state(state):
            t0 = time.process_time()
            if v.update():
                yield time.process_time() - t0, v.film()


def film_bench(plan_dir: Path) -> dict:
    t0 = time.process_time()
    v = FilmView.open(plan_dir)
    open_s = time.process_time() - t0
    runs = {}
    for name, with_events in (("valve", True), ("states_only", False)):
        got = list(feed(v if with_events else FilmView.open(plan_dir), with_events))
        a = np.array([c for c, _ in got]) * 1e3
        last = got[-1][1] if got else {}
        runs[name] = {"updates": len(got), "update_cpu_ms": {"median": round(float(np.median(a)), 1),
                                                             "max": round(float(a.max()), 1)} if a.size else None,
                      "film_at_end": {k: last.get(k) for k in ("band_m", "mean", "in_tolerance", "thin_share",
                                                              "thick_share", "spots")}}
    return {"plan": v.plan.name, "rings": len(v.plan.rings), "open_cpu_s": round(open_s, 3), **runs}


def page_bench(seconds: float) -> dict:
    import urllib.request

    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from svc_harness import PY, Cell, ServiceProcess, Watcher, env, free_port

    folder = Path(tempfile.mkdtemp(prefix="bench-hmi-"))
    cell = Cell(folder, plan_s=seconds + 30.0, rings=4)
    svc = ServiceProcess(cell, extra=("--plan", str(cell.plan)))
    w = Watcher(cell)
    port = free_port()
    log = open(folder / "hmi.log", "w")  # noqa: SIM115
    hmi = subprocess.Popen([PY, "-m", "ductpaint.cli", "hmi", "--cell", str(cell.cell_file), "--listen",
                            f"127.0.0.1:{port}", "--credentials", str(cell.cred["monitor"])], stdout=log,
                           stderr=subprocess.STDOUT, env=env(), cwd=folder)
    opts = webdriver.ChromeOptions()
    opts.binary_location = "/usr/bin/chromium"
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        opts.add_argument(a)
    driver = None
    try:
        w.wait(lambda w: w.states, 60, "the service")

        def api():
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/state", timeout=5) as r:
                return json.load(r)

        def screen_up(_):
            with contextlib.suppress(OSError):
                return api()["connected"]
            return False

        w.wait(screen_up, 60, "the screen")
        driver = webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=opts)
        driver.get(f"http://127.0.0.1:{port}/")
        mark = w.mark()
        for verb in ("enable", "start"):
            assert cell.cmd(verb)[0] == 0
        w.wait_entered("running", mark)
        a0, n0 = api()["states"], len(driver.execute_script("return hmi.shown"))
        t_start = w.state["t"]
        w.wait(lambda w: w.state.get("t", 0) >= t_start + seconds, seconds * 5 + 60, f"{seconds:g} s of service time")
        shown = driver.execute_script("return hmi.shown")[n0:]
        a1 = api()["states"]
        t_end = w.state["t"]
        with w._lock:
            published = sum(1 for s in w.states if t_start < s["t"] <= t_end)
        span = t_end - t_start
        page = [t for t in shown if t_start < t <= t_end]
        return {"service_s": round(span, 2), "published_per_s": round(published / span, 1),
                "screen_received_per_s": round((a1 - a0) / span, 1), "page_shown_per_s": round(len(page) / span, 1),
                "page_shown_of_published": f"{len(page)}/{published}"}
    finally:
        if driver is not None:
            driver.quit()
        hmi.terminate()
        hmi.wait(15)
        log.close()
        w.close()
        svc.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plan", help="plan folder (default: runs/reference-plan, planned if missing)")
    ap.add_argument("--seconds", type=float, default=20.0, help="service seconds the page is watched (20)")
    ap.add_argument("--no-browser", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    plan = Path(args.plan) if args.plan else ROOT / "runs" / "reference-plan"
    if not (plan / "manifest.yaml").exists():
        from ductpaint.cli import main as ductpaint

        print(f"planning the reference duct into {plan} ...", file=sys.stderr)
        with contextlib.redirect_stdout(io.StringIO()):
            assert ductpaint(["plan", "--duct", str(ROOT / "config" / "duct-s.yaml"), "--cell",
                              str(ROOT / "config" / "cell.yaml"), "-o", str(plan)]) == 0
    out = {"film": film_bench(plan)}
    if not args.no_browser and Path("/usr/bin/chromedriver").exists():
        out["page"] = page_bench(args.seconds)
    with contextlib.suppress(OSError):
        out["load_average"] = [round(x, 2) for x in __import__("os").getloadavg()]
    if args.json:
        print(json.dumps(out))
        return 0
    f = out["film"]
    print(f"film: plan {f['plan']} ({f['rings']} rings): layout {f['open_cpu_s']} s CPU")
    for name, what in (("valve", "strokes from the gun events"), ("states_only", "strokes from the states' gun flag")):
        r = f[name]
        e = r["film_at_end"]
        sp = e["spots"] or {}
        print(f"  {what}: {r['updates']} updates, CPU per ring median {r['update_cpu_ms']['median']} ms, max "
              f"{r['update_cpu_ms']['max']} ms; at the end band {e['band_m']} m, mean {e['mean']}, in tolerance "
              f"{e['in_tolerance']}, thinnest {sp.get('thinnest')}, thickest {sp.get('thickest')}")
    if "page" in out:
        p = out["page"]
        print(f"page: over {p['service_s']} s of service time: published {p['published_per_s']}/s, screen received "
              f"{p['screen_received_per_s']}/s, page showed {p['page_shown_per_s']}/s ({p['page_shown_of_published']})")
    print(f"load average {out.get('load_average')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
