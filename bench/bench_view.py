"""``ductpaint view``: how long a plan's 3-D scene takes to build and to reach a browser, and how large it is.

    python bench/bench_view.py [PLAN] [--json]

PLAN defaults to ``runs/reference-plan`` (what ``ductpaint demo`` caches; ``ductpaint plan --duct
config/duct-s.yaml --cell config/cell.yaml -o PLAN`` makes one). Prints the scene's build time (wall and CPU:
the film, the FK of every animation key, packing), the bytes the server sends each browser, and, where
Debian's chromium and chromedriver are installed, the time from loading the page to the whole scene (arm,
wall, animation) being in meshcat's scene graph, in headless chromium with software WebGL.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path

import umsgpack

from ductpaint.cli.view import Served, build_scene, listen, make_app
from ductpaint.plans.planfile import load_plan
from ductpaint.plans.planfilm import predicted_film
from ductpaint.plans.provenance import rebuild

ROOT = Path(__file__).resolve().parents[1]
CHROMEDRIVER = Path("/usr/bin/chromedriver")


def _browser_load_s(url: str, commands: int) -> float:
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.support.ui import WebDriverWait

    opts = webdriver.ChromeOptions()
    for a in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1280,800",
              "--enable-unsafe-swiftshader", "--use-angle=swiftshader"):
        opts.add_argument(a)
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=opts)
    try:
        t0 = time.perf_counter()
        driver.get(url)
        WebDriverWait(driver, 600, poll_frequency=0.05).until(
            lambda d: d.execute_script("return typeof viewer !== 'undefined' && viewer.num_messages_received >= "
                                       f"{commands} && viewer.animator.duration > 0"))
        return time.perf_counter() - t0
    finally:
        driver.quit()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plan", nargs="?", default=str(ROOT / "runs" / "reference-plan"))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if not Path(args.plan).is_dir():
        print(f"bench_view: no plan at {args.plan}: run ductpaint demo once, or name a plan", file=sys.stderr)
        return 2
    plan = load_plan(args.plan)
    duct, process, robot, design_m, notes = rebuild(plan.made_by)
    t0, c0 = time.perf_counter(), time.process_time()
    scene = build_scene(plan, duct, process, robot, design_m, notes)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    c1 = time.process_time()
    predicted_film(plan, duct, process, robot, design_m)  # the film alone, again: its share of the build
    film_cpu = time.process_time() - c1
    sizes = sorted((len(c) for c in scene.commands), reverse=True)
    kinds: dict[str, int] = {}
    for c in scene.commands:
        cmd = umsgpack.unpackb(c)
        kind = "animation" if cmd["type"] == "set_animation" else "wall" if cmd["path"].endswith("/wall") else "rest"
        kinds[kind] = kinds.get(kind, 0) + len(c)
    row = {"plan": plan.name, "plan_s": round(plan.duration_s, 1), "keys": int(scene.key_times.size),
           "build_s": round(wall, 2), "build_cpu_s": round(cpu, 2), "film_cpu_s": round(film_cpu, 2),
           "commands": len(sizes), "scene_mb": round(sum(sizes) / 1e6, 2),
           **{f"{k}_mb": round(v / 1e6, 2) for k, v in sorted(kinds.items())}}
    if CHROMEDRIVER.exists():
        import asyncio

        import tornado.ioloop

        served = Served()
        served.scene, served.title = scene, plan.name
        ready = threading.Event()
        box: dict = {}

        def serve() -> None:
            asyncio.set_event_loop(asyncio.new_event_loop())
            box["port"] = listen(make_app(served), 0)
            box["loop"] = tornado.ioloop.IOLoop.current()
            ready.set()
            box["loop"].start()

        threading.Thread(target=serve, daemon=True).start()
        ready.wait()
        try:
            row["browser_load_s"] = round(_browser_load_s(f"http://127.0.0.1:{box['port']}/static/", len(sizes)), 2)
        finally:
            box["loop"].add_callback(box["loop"].stop)
    if args.json:
        print(json.dumps(row))
    else:
        print(f"{row['plan']} ({row['plan_s']} s, {row['keys']} keys): scene built in {row['build_s']} s wall, "
              f"{row['build_cpu_s']} s CPU (the film {row['film_cpu_s']} s of it); {row['commands']} commands, "
              f"{row['scene_mb']} MB (animation {row['animation_mb']}, wall {row['wall_mb']}, the rest "
              f"{row['rest_mb']})"
              + (f"; headless chromium has it all {row['browser_load_s']} s after loading the page"
                 if "browser_load_s" in row else "; no chromedriver: browser load not measured"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
