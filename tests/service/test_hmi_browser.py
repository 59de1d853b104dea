"""``ductpaint hmi`` in a real browser: Debian's headless chromium driven by selenium through /usr/bin/chromedriver
(never selenium-manager, nothing downloaded), against ``ductpaint run --sim`` on a free loopback port. The job's
states are waited on in the service's reliable ``…/event`` stream (the harness's Watcher), the page's by
WebDriverWait on what it shows.

Screenshots of the running job go to ``$DUCTPAINT_TEST_ARTEFACTS`` when set (CI keeps that folder), else to
the test's tmp_path; the test prints where.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from svc_harness import PY, ServiceProcess, Watcher, env, free_port

CHROMEDRIVER = Path("/usr/bin/chromedriver")
CHROMIUM = Path("/usr/bin/chromium")
pytestmark = pytest.mark.skipif(not (CHROMEDRIVER.exists() and CHROMIUM.exists()),
                                reason="needs Debian's chromium and chromium-driver (/usr/bin/chromedriver)")
WAIT_S = 60.0


def artefacts(tmp_path: Path) -> Path:
    d = Path(os.environ.get("DUCTPAINT_TEST_ARTEFACTS") or tmp_path)
    d.mkdir(parents=True, exist_ok=True)
    return d


class Screen:
    """``ductpaint hmi`` as a separate process on a free loopback port."""

    def __init__(self, cell, who: str) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = open(cell.folder / f"hmi-{who}.log", "w")  # noqa: SIM115
        self.proc = subprocess.Popen([PY, "-m", "ductpaint.cli", "hmi", "--cell", str(cell.cell_file), "--listen",
                                      f"127.0.0.1:{self.port}", "--credentials", str(cell.cred[who])],
                                     stdout=self.log, stderr=subprocess.STDOUT, env=env(), cwd=cell.folder,
                                     start_new_session=True)

    def api(self) -> dict:
        with urllib.request.urlopen(self.url + "/api/state", timeout=5) as r:
            return json.load(r)

    def post(self, verb: str, body: dict, headers: dict | None = None) -> tuple[int, dict]:
        req = urllib.request.Request(self.url + f"/api/cmd/{verb}", data=json.dumps(body).encode(), method="POST",
                                     headers={"Content-Type": "application/json", **(headers or {})})
        try:
            with urllib.request.urlopen(req, timeout=20) as r:
                return r.status, json.load(r)
        except urllib.error.HTTPError as exc:
            return exc.code, json.load(exc)

    def wait_role(self, watcher: Watcher, role: str) -> dict:
        def ready(_):
            try:
                st = self.api()
            except OSError:
                return None
            return st if st["connected"] and st["role"] == role else None
        return watcher.wait(ready, WAIT_S, f"the screen connected as {role}")

    def output(self) -> str:
        self.log.flush()
        return Path(self.log.name).read_text()

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        self.log.close()


@pytest.fixture
def screens():
    made: list[Screen] = []

    def make(cell, who: str) -> Screen:
        s = Screen(cell, who)
        made.append(s)
        return s

    yield make
    for s in made:
        s.close()


@pytest.fixture
def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = str(CHROMIUM)
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1400,1250",
              "--no-first-run", "--disable-extensions"):
        opts.add_argument(a)
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=opts)
    yield driver
    driver.quit()


def wait_page(driver, pred, what: str, timeout: float = WAIT_S):
    from selenium.webdriver.support.ui import WebDriverWait

    try:
        return WebDriverWait(driver, timeout, poll_frequency=0.1).until(lambda d: pred(d))
    except Exception as exc:
        raise AssertionError(f"the page did not show {what} within {timeout:g} s") from exc


def text(driver, element_id: str) -> str:
    return driver.find_element("id", element_id).text


def click(driver, verb: str) -> None:
    driver.find_element("css selector", f"#controls button[data-verb={verb}]").click()


def shown(driver) -> list[float]:
    return driver.execute_script("return hmi.shown.slice()")


def assert_nothing_reached_the_job(cell, w: Watcher, mark: int) -> None:
    """No command reached the job since event ``mark``: a command of ``ductpaint cmd`` after the refused ones
    marks the end of the reliable, ordered event stream to look at."""
    code, _reply, err = cell.cmd("speed", "90")
    assert code == 0, err
    end = w.wait(lambda w: next((i for i, e in enumerate(w.events) if i >= mark and e.get("kind") == "command"
                                 and e.get("verb") == "speed" and e.get("ok")), None) is not None and len(w.events),
                 WAIT_S, "the marker command's event")
    commands = [e for e in w.events[mark:end] if e.get("kind") == "command"]
    assert [e["verb"] for e in commands] == ["speed"], f"a refused request reached the job: {commands}"


def test_the_operator_runs_a_job_from_the_page(cell_dir, start_service, screens, browser, tmp_path):
    _svc, w = start_service(cell_dir, extra=("--plan", str(cell_dir.plan)))
    scr = screens(cell_dir, "operator")
    scr.wait_role(w, "operator")
    browser.get(scr.url + "/")
    assert browser.find_element("id", "btn-stop").text == "STOP"
    wait_page(browser, lambda d: text(d, "link") == "connected", "connected")
    wait_page(browser, lambda d: text(d, "plan") == "short", "the loaded plan")

    mark = w.mark()
    click(browser, "enable")
    w.wait_entered("ready", mark)
    wait_page(browser, lambda d: text(d, "reply").startswith("enable: ok"), "the reply to enable")
    mark = w.mark()
    click(browser, "start")
    w.wait_entered("running", mark)
    wait_page(browser, lambda d: text(d, "job-state").lower() == "running", "running")

    # the state updates at least 10 times a second, counted on the service's clock: the distinct state times
    # the page showed over a span of them, against those the service published in the same span
    base = len(shown(browser))
    wait_page(browser, lambda d: len(s := shown(d)) > base + 5 and s[-1] - s[base] >= 2.0,
              "2 s of service time")
    page_t = shown(browser)[base:]
    t0, t1 = page_t[0], page_t[-1]
    with w._lock:
        published = [s["t"] for s in w.states if t0 <= s["t"] <= t1]
    rate = (len(page_t) - 1) / (t1 - t0)
    assert rate >= 10.0, f"{len(page_t)} states shown over {t1 - t0:.2f} s of service time: {rate:.1f} a second"
    assert len(page_t) <= len(published) + 1  # never more than the service published: each a state of its own
    out = artefacts(tmp_path) / "hmi-running.png"
    browser.save_screenshot(str(out))
    print(f"screenshot of the running job: {out} ({len(page_t)} states shown of {len(published)} published, "
          f"{rate:.1f}/s)")
    assert text(browser, "gun") in ("off",) or text(browser, "gun").startswith("ON")
    assert "override 100 %" in text(browser, "speed")

    # speed from the slider (a change event), then pause, resume and stop from the page
    mark = w.mark()
    browser.execute_script("const s = document.getElementById('speed-slider'); s.value = 60;"
                           "s.dispatchEvent(new Event('change'));")
    w.wait(lambda w: any(e.get("kind") == "speed" and e.get("percent") == 60.0 for e in w.events[mark:]),
           WAIT_S, "the speed event")
    mark = w.mark()
    click(browser, "pause")
    w.wait_entered("paused", mark)
    wait_page(browser, lambda d: text(d, "job-state").lower() == "paused", "paused")
    # a command that does not fit the state is refused with the service's reason, on the page
    click(browser, "start")
    wait_page(browser, lambda d: text(d, "reply").startswith("start refused:"), "the refusal of start")
    assert "paused" in text(browser, "reply")
    mark = w.mark()
    click(browser, "resume")
    w.wait_entered("running", mark)
    mark = w.mark()
    browser.find_element("id", "btn-stop").click()
    w.wait_entered("stopped", mark)
    wait_page(browser, lambda d: text(d, "job-state").lower() == "stopped", "stopped")
    events = browser.find_element("id", "events").text
    assert "command verb=stop, ok=true" in events

    # a page elsewhere cannot command through the operator's browser: another origin is refused
    mark = w.mark()
    code, reply = scr.post("retract", {}, {"Origin": "http://evil.example"})
    assert code == 403 and "another origin" in reply["error"]
    code, reply = scr.post("retract", {}, {"Host": "evil.example", "Origin": "http://evil.example"})  # DNS rebinding
    assert code == 403 and "not a name of this machine" in reply["error"]
    # a bad body is refused by the screen before anything is sent
    code, reply = scr.post("speed", {"percent": 500})
    assert code == 400 and "10 to 120" in reply["error"]
    code, reply = scr.post("load", {"plan": "/etc"})
    assert code == 400 and "unknown command 'load'" in reply["error"]
    code, _ = scr.post("status", {})  # a verb the screen does not send: the page has no use for it
    assert code == 400
    assert_nothing_reached_the_job(cell_dir, w, mark)


def test_a_monitor_only_page_has_no_controls_and_cannot_command(cell_dir, start_service, screens, browser):
    _svc, w = start_service(cell_dir, extra=("--plan", str(cell_dir.plan)))
    scr = screens(cell_dir, "monitor")
    scr.wait_role(w, "monitor")
    browser.get(scr.url + "/")
    wait_page(browser, lambda d: text(d, "link") == "connected", "connected")
    wait_page(browser, lambda d: len(shown(d)) >= 3, "states")
    html = browser.page_source
    assert browser.find_elements("id", "controls") == []
    assert browser.find_elements("css selector", "button") == []  # not greyed out: absent
    assert "STOP" not in html and "speed-slider" not in html
    assert text(browser, "role") == "monitor"

    mark = w.mark()
    code, reply = scr.post("start", {})  # a forged request, as a script would send it
    assert code == 403 and "monitor-only" in reply["error"]
    status = browser.execute_async_script(
        "const done = arguments[arguments.length - 1];"
        "fetch('/api/cmd/enable', {method: 'POST', headers: {'Content-Type': 'application/json'}, body: '{}'})"
        ".then(r => done(r.status));")
    assert status == 403
    refused = browser.execute_async_script(  # a command forged on the page's WebSocket
        "const done = arguments[arguments.length - 1];"
        "const ws = new WebSocket('ws://' + location.host + '/ws');"
        "ws.onopen = () => ws.send(JSON.stringify({verb: 'start', cmd: 'start'}));"
        "ws.onmessage = (m) => { const j = JSON.parse(m.data); if (j.refused) { ws.close(); done(j.refused); } };")
    assert "takes no commands" in refused
    assert_nothing_reached_the_job(cell_dir, w, mark)
    assert not [e for e in w.events[mark:] if e.get("kind") == "state"], "nothing may move"


def test_the_page_survives_a_service_restart(cell_dir, start_service, screens, browser):
    svc, w = start_service(cell_dir)
    scr = screens(cell_dir, "monitor")
    scr.wait_role(w, "monitor")
    browser.get(scr.url + "/")
    wait_page(browser, lambda d: text(d, "link") == "connected", "connected")
    svc.kill(signal.SIGKILL)
    svc.wait(30)
    wait_page(browser, lambda d: text(d, "link").startswith("disconnected"), "disconnected")
    before = shown(browser)
    svc2 = ServiceProcess(cell_dir)
    try:
        wait_page(browser, lambda d: text(d, "link") == "connected", "connected again", timeout=90)
        n = len(before)
        wait_page(browser, lambda d: len(shown(d)) >= n + 10, "states of the new service")
        after = shown(browser)[n:]
        assert len(set(after)) == len(after) and after != before[-len(after):]
    finally:
        svc2.close()


@pytest.mark.slow
def test_the_page_shows_the_rings_and_the_film_of_a_planned_duct(cell_dir, tiny_plan, start_service, screens,
                                                                 browser, tmp_path):
    import shutil

    import yaml

    name = yaml.safe_load((tiny_plan / "manifest.yaml").read_text())["name"]
    plan = cell_dir.folder / "plans" / name  # the screen finds it in the cell's plans folder by its name
    shutil.copytree(tiny_plan, plan)
    _svc, w = start_service(cell_dir, extra=("--plan", str(plan)))
    scr = screens(cell_dir, "operator")
    scr.wait_role(w, "operator")
    browser.get(scr.url + "/")
    wait_page(browser, lambda d: d.execute_script("return hmi.layout && hmi.layout.duct !== null"),
              "the unrolled duct")
    layout = browser.execute_script("return hmi.layout")
    from ductpaint.plans.planfile import load_plan

    n = len(load_plan(plan).rings)
    assert layout["plan"] == name and len(layout["rings"]) == n >= 5 and layout["duct"]["length_m"] == 0.35
    assert all(len(r["pts"]) > 10 and 0 <= r["pts"][0][0] <= 0.35 for r in layout["rings"])
    mark = w.mark()
    click(browser, "enable")
    w.wait_entered("ready", mark)
    click(browser, "start")
    w.wait_entered("running", mark)
    wait_page(browser, lambda d: d.execute_script("return hmi.status['0']") == "in progress", "ring 0 in progress")
    w.wait(lambda w: any(e.get("kind") == "ring_done" and e.get("ring") == 0 for e in w.events[mark:]), 120,
           "ring 0 done")
    wait_page(browser, lambda d: d.execute_script("return hmi.status['0']") == "painted", "ring 0 painted")
    wait_page(browser, lambda d: d.execute_script("return hmi.film && hmi.film.version >= 1"), "the film of ring 0")
    assert browser.execute_script("return hmi.status['4']") == "to do"
    film = browser.execute_script("return hmi.film")
    assert film["image"]["rows"] > 10 and film["image"]["cols"] > 10
    out = artefacts(tmp_path) / "hmi-film.png"
    browser.save_screenshot(str(out))
    print(f"screenshot of the film after ring 0: {out}")
    # the whole job, at 120 %: every ring painted, and the film judged where both passes painted
    browser.execute_script("const s = document.getElementById('speed-slider'); s.value = 120;"
                           "s.dispatchEvent(new Event('change'));")
    w.wait_entered("done", mark, timeout=300)
    wait_page(browser, lambda d: d.execute_script("return hmi.film && hmi.film.band_m !== null"), "a judged band")
    status = browser.execute_script("return hmi.status")
    assert status == {str(r): "painted" for r in range(n)}, status
    film = browser.execute_script("return hmi.film")
    assert 0.9 < film["spots"]["thinnest"]["film"] <= film["spots"]["thickest"]["film"] < 1.1, film["spots"]
    assert "in tolerance" in text(browser, "film-figures")
    out = artefacts(tmp_path) / "hmi-film-done.png"
    browser.save_screenshot(str(out))
    print(f"screenshot of the film at the end of the job: {out}")
