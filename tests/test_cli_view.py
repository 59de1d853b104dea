"""``ductpaint view``: the 3-D look at a plan, in a real browser (Debian's headless chromium through
/usr/bin/chromedriver, never selenium-manager), and its refusals of bad input.

The plan is a tiny straight duct (0.35 m, 5 rings) planned once for the module by ``ductpaint plan``. The page
is waited on through meshcat's own scene graph in the page (``viewer.scene_tree``), polled with a bound.
A screenshot goes to ``$DUCTPAINT_TEST_ARTEFACTS`` when set (CI keeps that folder), else to the test's
tmp_path; the test prints where.
"""

from __future__ import annotations

import math
import os
import queue
import socket
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.plans.p1_ducts import straight_doc

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
CHROMEDRIVER = Path("/usr/bin/chromedriver")
CHROMIUM = Path("/usr/bin/chromium")
WAIT_S = 120.0  # a bound for a loaded machine, not a timing claim
needs_browser = pytest.mark.skipif(not (CHROMEDRIVER.exists() and CHROMIUM.exists()),
                                   reason="needs Debian's chromium and chromium-driver (/usr/bin/chromedriver)")


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    return env


def _ductpaint(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([PY, "-m", "ductpaint.cli", *args], capture_output=True, text=True, timeout=timeout,
                          env=_env(), cwd=ROOT)


@pytest.fixture(scope="module")
def tiny_plan(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("view")
    (d / "tiny.yaml").write_text(yaml.safe_dump(straight_doc(0.3, 0.35)))
    (d / "process.yaml").write_text(yaml.safe_dump({"rings": {"samples_per_ring": 120},
                                                    "coating": {"edge_band_m": 0.05}}))
    p = _ductpaint("plan", "--duct", str(d / "tiny.yaml"), "--process", str(d / "process.yaml"), "--cell",
                   "config/cell.yaml", "-o", str(d / "plan"), "--json")
    assert p.returncode == 0, p.stderr
    return d / "plan"


class View:
    """``ductpaint view PLAN --port 0`` as a process; its URL from the line it prints once it serves."""

    def __init__(self, plan: Path, *extra: str) -> None:
        self.proc = subprocess.Popen([PY, "-m", "ductpaint.cli", "view", str(plan), *extra], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, env=_env(), cwd=ROOT, start_new_session=True)
        self.lines: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.put(line)
        self.lines.put(None)

    def url(self) -> str:
        try:
            line = self.lines.get(timeout=WAIT_S)
        except queue.Empty:
            raise AssertionError("ductpaint view printed no URL") from None
        assert line is not None, f"ductpaint view ended: {self.proc.wait()} {self.proc.stderr.read()}"
        return line.split(" at ", 1)[1].split()[0]

    def close(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


@pytest.fixture
def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = str(CHROMIUM)
    for a in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1280,800",
              "--enable-unsafe-swiftshader", "--use-angle=swiftshader"):  # WebGL without a GPU
        opts.add_argument(a)
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=opts)
    driver.set_script_timeout(WAIT_S)
    yield driver
    driver.quit()


# meshcat's scene graph in the page, read without creating nodes (scene_tree.find would make missing ones)
_NODE = """
function node(path) {
    let n = viewer.scene_tree;
    for (const name of path.split('/').filter(x => x)) {
        n = n.children[name];
        if (n === undefined) return null;
    }
    return n;
}
"""
_SCENE = _NODE + """
const arm = node('meshcat/ductpaint/arm/visuals');
const wall = node('meshcat/ductpaint/wall/<object>');
const done = node('meshcat/ductpaint/path_done');
if (!arm || !wall || !done || viewer.animator.duration === 0) return null;
const links = {};
for (const [name, n] of Object.entries(arm.children)) {
    const o = n.children['<object>'];
    if (o && o.object.isMesh) links[name] = o.object.geometry.type;
}
const c = wall.object.geometry.attributes.color;
return {links: links, wall_vertices: wall.object.geometry.attributes.position.count,
        wall_colours: c ? Array.from(c.array).filter((_, i) => Math.floor(i / 3) % 7 === 0) : null,
        chunks: Object.keys(done.children).length,
        duration: viewer.animator.duration};
"""
# each link's pose relative to the scene's folder (which the view moves to put the duct's middle at the origin)
_POSES = _NODE + """
const root = node('meshcat/ductpaint').object;
root.updateMatrixWorld(true);
const inv = new root.matrixWorld.constructor().copy(root.matrixWorld).invert();
const out = {};
for (const [name, n] of Object.entries(node('meshcat/ductpaint/arm/visuals').children)) {
    out[name] = new inv.constructor().multiplyMatrices(inv, n.object.matrixWorld).toArray();
}
const shown = Object.values(node('meshcat/ductpaint/path_done').children).filter(n => n.object.visible).length;
return {time: viewer.animator.time, poses: out, shown: shown};
"""


def _wait(driver, script: str, what: str):
    from selenium.webdriver.support.ui import WebDriverWait

    return WebDriverWait(driver, WAIT_S, poll_frequency=0.2).until(lambda d: d.execute_script(script),
                                                                  message=f"the page never showed {what}")


def _fk(plan_dir: Path, t: float) -> dict[str, np.ndarray]:
    """Each visual's pose (4×4, duct frame) at plan time ``t``: pinocchio's FK of the plan's spline."""
    import pinocchio as pin

    from ductpaint.plans.planfile import load_plan
    from ductpaint.plans.provenance import rebuild

    plan = load_plan(plan_dir)
    robot = rebuild(plan.made_by)[2]
    visual = pin.buildGeomFromUrdf(robot.model, str(robot.urdf), pin.VISUAL)
    data, vdata = robot.model.createData(), visual.createData()
    pin.forwardKinematics(robot.model, data, plan.trajectory().position(t))
    pin.updateGeometryPlacements(robot.model, data, visual, vdata)
    return {g.name: vdata.oMg[i].homogeneous for i, g in enumerate(visual.geometryObjects)}


@pytest.mark.slow  # a browser and a page of the tiny plan: about 25 s (the plan's fixture is shared)
@needs_browser
def test_the_view_shows_duct_film_and_arm_and_the_slider_moves_the_arm(tiny_plan, browser, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    from ductpaint.cli.view import PATH_CHUNKS_MAX, WALL_AROUND, WALL_DS_M, film_colours, key_times
    from ductpaint.plans.planfile import load_plan

    plan = load_plan(tiny_plan)
    view = View(tiny_plan, "--port", "0")
    try:
        url = view.url()
        assert url.startswith("http://127.0.0.1:")
        browser.get(url)
        scene = _wait(browser, "return " + "(function(){" + _SCENE + "})()", "the arm, the wall and the animation")
        urdf_links = set(_fk(tiny_plan, 0.0))
        assert set(scene["links"]) == urdf_links, scene["links"]  # every link of the URDF, as a mesh
        assert scene["duration"] == pytest.approx(plan.duration_s, rel=1e-6)
        assert scene["chunks"] == min(PATH_CHUNKS_MAX, key_times(plan.duration_s).size - 1)
        # the wall carries the film's colours (RdBu_r about the design film), not one flat colour
        rgb = np.array(scene["wall_colours"]).reshape(-1, 3)
        assert scene["wall_vertices"] == (math.ceil(0.35 / WALL_DS_M) + 1) * WALL_AROUND
        assert rgb.std(axis=0).max() > 0.05
        palette = film_colours(np.linspace(0.5, 1.5, 2001))
        assert np.min(np.linalg.norm(rgb[:, None] - palette[None], axis=-1), axis=1).max() < 0.01

        # the user's way: pause, open the controls, click the time slider at 60 % of the plan
        browser.execute_script("viewer.animator.pause()")
        before = browser.execute_script("return (function(){" + _POSES + "})()")
        browser.find_element(By.XPATH, "//*[text()='Open Controls']").click()
        slider = browser.execute_script("return viewer.animator.time_scrubber.domElement.querySelector('.slider')")
        width = slider.size["width"]
        ActionChains(browser).move_to_element_with_offset(slider, int(0.1 * width), 0).click().perform()
        after = _wait(browser, "const r = (function(){" + _POSES + "})(); return r.time > 0 ? r : null;",
                      "a time set by the slider")
        t = after["time"]
        assert 0.45 * plan.duration_s < t < 0.75 * plan.duration_s, t
        # the arm stands where the plan's spline puts it at that time (keys every 0.1 s, lerp/slerp between)
        want = _fk(tiny_plan, t)
        moved = 0.0
        for name, m in after["poses"].items():
            got = np.array(m).reshape(4, 4).T  # three.js matrices are column-major
            assert np.abs(got[:3, 3] - want[name][:3, 3]).max() < 2e-3, name
            assert np.abs(got[:3, :3] - want[name][:3, :3]).max() < 1e-2, name
            moved = max(moved, float(np.abs(got[:3, 3] - np.array(before["poses"][name]).reshape(4, 4).T[:3, 3]).max()))
        assert moved > 0.05  # and it moved from where it was
        # the nozzle path up to that time: the chunks that start at or before it
        ts = key_times(plan.duration_s)
        n = min(PATH_CHUNKS_MAX, ts.size - 1)
        starts = ts[np.linspace(0, ts.size - 1, n + 1).round().astype(int)[:-1]]
        assert after["shown"] == int(np.sum(starts <= t + 1e-9))

        out = Path(os.environ.get("DUCTPAINT_TEST_ARTEFACTS") or tmp_path)
        out.mkdir(parents=True, exist_ok=True)
        browser.save_screenshot(str(out / "view.png"))
        print(f"screenshot: {out / 'view.png'}")
    finally:
        view.close()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_port_in_use_is_refused_in_one_line(tiny_plan):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        p = _ductpaint("view", str(tiny_plan), "--port", str(port), timeout=120)
    assert p.returncode == 2, p.stderr
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr
    assert f"127.0.0.1:{port} is in use" in p.stderr and p.stdout == ""


@pytest.mark.parametrize("damage", ["missing", "manifest", "arrays", "synthetic"])
def test_a_missing_or_damaged_plan_is_refused_in_one_line(tiny_plan, tmp_path, damage, cell):
    import shutil

    plan = tmp_path / "plan"
    if damage != "missing":
        shutil.copytree(tiny_plan, plan)
    if damage == "manifest":
        (plan / "manifest.yaml").write_text("format: ductpaint-plan\nversion: [1\n")
    elif damage == "arrays":
        arrays = next(plan.glob("arrays-*.npz"))
        arrays.write_bytes(arrays.read_bytes()[:-100])
    elif damage == "synthetic":  # a valid plan that records no duct: nothing to draw the wall from
        from ductpaint.plans.planwrite import save_plan
        from ductpaint.plans.synthetic import synthetic_plan

        shutil.rmtree(plan)
        save_plan(synthetic_plan(cell, duration_s=10.0, rings=1), plan)
    port = _free_port()
    p = _ductpaint("view", str(plan), "--port", str(port), timeout=120)
    assert p.returncode == 2, p.stderr
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr and p.stderr.startswith("ductpaint: ")
    assert {"missing": "not a plan folder", "manifest": "manifest.yaml", "arrays": "checksum mismatch",
            "synthetic": "does not record the duct"}[damage] in p.stderr
    with socket.socket() as s:  # nothing was left listening
        s.bind(("127.0.0.1", port))


@pytest.mark.parametrize("port", ["-1", "65536", "http"])
def test_a_bad_port_is_refused_in_one_line(tiny_plan, port):
    p = _ductpaint("view", str(tiny_plan), "--port", port, timeout=60)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "--port" in p.stderr and "Traceback" not in p.stderr


def _listening(port: int) -> set[str]:
    """The local addresses of the sockets that listen on ``port`` (the kernel's tables: IPv4 and IPv6)."""
    import ipaddress

    out = set()
    for table, size in (("/proc/net/tcp", 4), ("/proc/net/tcp6", 16)):
        if not Path(table).exists():
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, hexport = local.split(":")
            if state != "0A" or int(hexport, 16) != port:  # 0A: LISTEN
                continue
            raw = bytes.fromhex(addr)
            words = b"".join(raw[i:i + 4][::-1] for i in range(0, size, 4))  # the kernel's byte order
            out.add(str(ipaddress.ip_address(words)))
    return out


def test_the_view_listens_on_loopback_only_and_stops_on_ctrl_c(tiny_plan):
    import signal

    view = View(tiny_plan, "--port", "0")
    try:
        port = int(view.url().rsplit(":", 1)[1].split("/")[0])
        assert _listening(port) == {"127.0.0.1"}  # meshcat's own server would add 0.0.0.0 and ::
        view.proc.send_signal(signal.SIGINT)
        assert view.proc.wait(timeout=WAIT_S) == 0
        assert view.proc.stderr.read() == "ductpaint view: stopped\n"
        assert _listening(port) == set()
    finally:
        view.close()


def test_the_wall_takes_the_film_averaged_over_each_vertex_band():
    from ductpaint.cli.view import film_colours, wall_film
    from ductpaint.plans.coating import Coating, WallGrid
    from tests.plans.p1_ducts import straight

    duct = straight(0.3, 0.35)
    grid = WallGrid.for_duct(duct, 0.002)
    s, th = grid.s[:, None], grid.theta[None, :]
    smooth = 1.0 + 0.05 * np.sin(2 * np.pi * s / duct.length_m) * np.cos(th)
    stripes = np.where(np.arange(grid.s.size) % 2 == 0, 1.08, 0.92)[:, None]  # a 4 mm ripple: under the mesh
    k, m = 36, 256
    got = wall_film(Coating(grid, smooth * stripes * 1e-5, 1e-5), k, m)
    sv = np.linspace(0.0, duct.length_m, k)[:, None]
    tv = np.linspace(0.0, 2 * np.pi, m, endpoint=False)[None, :]
    want = 1.0 + 0.05 * np.sin(2 * np.pi * sv / duct.length_m) * np.cos(tv)
    assert got.shape == (k, m)
    # the ripple averaged out to what an odd count of 2 mm rows in a 1 cm band leaves (0.08 / 5; one cell
    # would give 0.08), the smooth film kept
    assert np.abs(got[1:-1] - want[1:-1]).max() < 0.02
    rgb = film_colours(np.array([0.9, 1.0, 1.1]))
    assert rgb[0, 2] > rgb[0, 0] and rgb[2, 0] > rgb[2, 2] and rgb[1].min() > 0.9  # blue thin, white, red thick


@pytest.fixture(scope="module")
def tiny_grid():
    from ductpaint.plans.coating import WallGrid
    from tests.plans.p1_ducts import straight

    return WallGrid.for_duct(straight(0.3, 0.35), 0.002)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(k=st.integers(2, 400), m=st.integers(8, 2000),  # also finer than the 2 mm grid
       seed=st.integers(0, 2**32 - 1))
def test_every_vertex_takes_a_mean_of_the_film_near_it(tiny_grid, k, m, seed):
    from ductpaint.cli.view import wall_film
    from ductpaint.plans.coating import Coating

    film = np.random.default_rng(seed).uniform(0.5, 1.5, (tiny_grid.s.size, tiny_grid.theta.size))
    got = wall_film(Coating(tiny_grid, film, 1.0), k, m)
    assert got.shape == (k, m) and np.isfinite(got).all()
    assert film.min() - 1e-9 <= got.min() and got.max() <= film.max() + 1e-9  # (cumulative sums round)
    flat = wall_film(Coating(tiny_grid, np.full_like(film, 0.7), 1.0), k, m)
    assert np.allclose(flat, 0.7)
