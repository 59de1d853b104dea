"""The operator's screen: what its film costs a ring, and how many states a browser shows.

    python bench/bench_hmi.py [--plan PLAN] [--seconds S] [--no-browser] [--json]

1. The film (``ductpaint.hmi.film.FilmView``): the plan's rings laid out on the unrolled wall (FK of the
   plan), then the states a job of the plan would publish at 25 Hz fed in, and the film updated as each ring
   ends: the time of each update (1-D model on the ring's samples, the screen's 5 mm grid). PLAN defaults to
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


def states_of(plan, dt: float = 0.04):
    traj = plan.trajectory()
    ev = sorted(plan.gun_events, key=lambda e: e.t)
    ts = np.arange(0.0, plan.duration_s, dt)
    q = traj.sample_many(ts)[0]
    k = 0
    on, flux = False, 0.0
    for i, t in enumerate(ts):
        while k < len(ev) and ev[k].t <= t:
            on, flux = ev[k].on, ev[k].flux_l_min
            k += 1
        seg = next(s for s in plan.segments if s.t_start <= t < s.t_end)
        yield {"t": float(t), "state": "running", "plan": plan.name, "segment": seg.kind, "ring": seg.ring,
               "pass": seg.pass_, "q_act": q[i].tolist(), "gun": {"on": on, "flux_l_min": flux}, "rings_done": 0}


def film_bench(plan_dir: Path) -> dict:
    t0 = time.process_time()
    v = FilmView.open(plan_dir)
    open_s = time.process_time() - t0
    times, films = [], []
    for s in states_of(v.plan):
        if v.add_state(s):
            t0 = time.process_time()
            if v.update():
                times.append(time.process_time() - t0)
                films.append(v.film())
    a = np.array(times) * 1e3
    last = films[-1] if films else {}
    return {"plan": v.plan.name, "rings": len(v.plan.rings), "open_cpu_s": round(open_s, 3),
            "updates": len(times), "update_cpu_ms": {"median": round(float(np.median(a)), 1),
                                                     "max": round(float(a.max()), 1)} if a.size else None,
            "film_at_end": {k: last.get(k) for k in ("band_m", "mean", "in_tolerance", "thin_share", "thick_share",
                                                    "spots")}}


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
    print(f"film: plan {f['plan']} ({f['rings']} rings): layout {f['open_cpu_s']} s CPU; {f['updates']} updates, "
          f"CPU per ring median {f['update_cpu_ms']['median']} ms, max {f['update_cpu_ms']['max']} ms")
    print(f"      at the end: {f['film_at_end']}")
    if "page" in out:
        p = out["page"]
        print(f"page: over {p['service_s']} s of service time: published {p['published_per_s']}/s, screen received "
              f"{p['screen_received_per_s']}/s, page showed {p['page_shown_per_s']}/s ({p['page_shown_of_published']})")
    print(f"load average {out.get('load_average')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
