"""``ductpaint view PLAN [--port P]``: a 3-D look at a plan in the browser.

The scene is meshcat's (the viewer of the pinocchio world): the duct wall coloured by the film the plan would
leave, the arm from its URDF (pinocchio's ``MeshcatVisualizer`` on the plan's own robot model, placed as
planned), the nozzle path, and an animation of the plan's joint spline whose time slider (meshcat's
"Animations" panel) moves the arm and shows the nozzle path up to that time.

The film is :func:`ductpaint.plans.planfilm.predicted_film`, the model behind the plan's own
``film_from_joints`` figures: the 1-D stroke model on the FK of the plan's knots with its gun events.

meshcat's own server binds its web port on every interface and talks to its Python side over a ZeroMQ socket.
Neither is used here: the scene is static once built, so the meshcat commands are packed once in this process
and a tornado server on 127.0.0.1 only hands them to each browser that connects (meshcat's page and
JavaScript, meshcat's wire format); there is no ZeroMQ socket at all.
"""

from __future__ import annotations

import argparse
import asyncio
import html
import math
import sys
from dataclasses import dataclass

import numpy as np

from ductpaint.cli import COMMANDS, UsageError

PORT = 7000  # meshcat's own default
HOST = "127.0.0.1"  # never another interface: the plan and the cell's geometry stay on this machine
FILM_SPAN = 0.10  # colours over 1 ± 10 % of the design film, as coating.png draws it
KEYS_MAX = 4000  # animation keys per link: 10 per second up to 400 s of plan, fewer beyond
KEY_DT_MIN_S = 0.1
PATH_CHUNKS_MAX = 400  # the nozzle path appears chunk by chunk as the slider moves
WALL_DS_M = 0.01  # the wall mesh: a station every 1 cm, 256 vertices around
WALL_AROUND = 256
ROOT = "ductpaint"  # the scene's folder under meshcat's root: /meshcat/ductpaint/{wall,arm,path,path_done}
ARM = f"{ROOT}/arm"
GUN_LINK = "gun"  # the URDF's link of the spray gun
GUN_ON_RGB = (0.95, 0.35, 0.05)
GUN_OFF_RGB = (0.55, 0.55, 0.6)


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"a port is 0..65535, got {port}")
    return port


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help=COMMANDS["view"])
    p.add_argument("plan", help="plan folder (manifest.yaml + arrays), as ductpaint plan writes it")
    p.add_argument("--port", type=_port, default=PORT,
                   help=f"port on {HOST} to serve the view on (default {PORT}; 0: any free port)")
    p.set_defaults(func=run)


# --- the scene -----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Scene:
    """What the browser gets: meshcat commands (msgpack, in order), and what the page says about them."""

    commands: tuple[bytes, ...]
    caption: str
    key_times: np.ndarray  # animation key times [s]


class _Recorder:
    """A meshcat "window" that keeps the packed commands instead of sending them to meshcat's ZeroMQ server."""

    def __init__(self) -> None:
        self.commands: list[bytes] = []

    def send(self, command) -> None:
        import umsgpack

        self.commands.append(umsgpack.packb(command.lower()))


def film_colours(film: np.ndarray, span: float = FILM_SPAN) -> np.ndarray:
    """RGB in [0, 1] of film/design values: matplotlib's RdBu_r over 1 ± ``span`` (blue thin, white design,
    red thick), the colours of the plan's coating.png."""
    from matplotlib import colormaps

    x = np.clip((np.asarray(film, float) - (1.0 - span)) / (2.0 * span), 0.0, 1.0)
    return colormaps["RdBu_r"](x)[..., :3]


def wall_film(coating, k: int, m: int) -> np.ndarray:
    """The film (film/design) of ``coating`` at the vertices of ``Duct.mesh``: k stations evenly from s = 0 to
    the duct's end, m angles evenly from θ = 0, each the mean over the grid cells nearest to it (a vertex stands
    for a 1 cm band: the mean, not one 2 mm cell, so that the ripple under the mesh's spacing does not alias)."""
    g = coating.grid
    f = coating.film
    # rows: each station takes the grid rows halfway to its neighbours
    edges = np.linspace(g.s[0], g.s[-1], 2 * k - 1)[1::2]
    cut = np.concatenate([[0], np.searchsorted(g.s, edges), [g.s.size]])
    lo = np.minimum(cut[:-1], g.s.size - 1)
    hi = np.maximum(cut[1:], lo + 1)  # a band narrower than a grid row takes the row it falls in
    cs = np.concatenate([np.zeros((1, f.shape[1])), np.cumsum(f, axis=0)])
    rows = (cs[hi] - cs[lo]) / (hi - lo)[:, None]
    # columns, periodic: angle j takes the columns within half a mesh step of it
    nt = g.theta.size
    centre = np.rint(np.arange(m) * nt / m).astype(int)
    half = max(0, int(nt / m) // 2)
    cc = np.concatenate([np.zeros((k, 1)), np.cumsum(np.concatenate([rows, rows, rows], axis=1), axis=1)], axis=1)
    lo, hi = centre + nt - half, centre + nt + half + 1
    return (cc[:, hi] - cc[:, lo]) / (hi - lo)


def key_times(duration_s: float) -> np.ndarray:
    """Animation key times: every ``KEY_DT_MIN_S`` (or coarser, at most ``KEYS_MAX``), both ends included."""
    n = max(2, min(KEYS_MAX, math.ceil(duration_s / KEY_DT_MIN_S) + 1))
    return np.linspace(0.0, duration_s, n)


def gun_on_at(plan, ts: np.ndarray) -> np.ndarray:
    """Whether the plan's gun is on at each time of ``ts`` (from its alternating on/off events)."""
    on = np.zeros(ts.size, bool)
    events = list(plan.gun_events)
    for a, b in zip(events[::2], events[1::2], strict=False):
        on |= (ts >= a.t) & (ts < b.t)
    return on


def build_scene(plan, duct, process, robot, design_m: float, notes: list[str]) -> Scene:
    """The meshcat scene of ``plan`` on ``duct`` with ``robot`` (rebuilt from the plan's made_by)."""
    import meshcat
    import meshcat.geometry as mg
    import pinocchio as pin
    from meshcat.animation import Animation, AnimationClip, AnimationTrack
    from meshcat.commands import SetAnimation
    from pinocchio.visualize import MeshcatVisualizer

    from ductpaint.plans.planfilm import predicted_film

    rec = _Recorder()
    vis = meshcat.Visualizer(window=rec)
    root = vis[ROOT]

    # the wall, coloured by the film
    coating = predicted_film(plan, duct, process, robot, design_m)
    k = max(2, math.ceil(duct.length_m / WALL_DS_M) + 1)
    verts, tris = duct.mesh(ds_m=duct.length_m / (k - 1), m=WALL_AROUND)
    colours = film_colours(wall_film(coating, k, WALL_AROUND).reshape(-1))
    # front faces only: the mesh's faces look into the duct, so from outside the near wall is not drawn and
    # the arm shows against the inside of the far wall (a cut-away for free)
    root["wall"].set_object(mg.TriangularMeshGeometry(verts, tris, colours),
                            mg.MeshLambertMaterial(vertexColors=True, side=0))

    # the arm: pinocchio's meshcat visualizer on the plan's robot model (its URDF, its base placement)
    visual = pin.buildGeomFromUrdf(robot.model, str(robot.urdf), pin.VISUAL)
    viz = MeshcatVisualizer(robot.model, None, visual)
    viz.initViewer(viewer=vis)
    viz.loadViewerModel(rootNodeName=ARM, visual_color=[0.78, 0.79, 0.82, 1.0])
    for g in visual.geometryObjects:  # the gun in orange: where the paint comes from
        if robot.model.frames[g.parentFrame].name == GUN_LINK:
            vis[viz.getViewerNodeName(g, pin.GeometryType.VISUAL)].set_property("color", [0.95, 0.55, 0.1, 1.0])
    traj = plan.trajectory()
    ts = key_times(plan.duration_s)
    qs = traj.sample_many(ts)[0]
    viz.display(qs[0])

    # the arm's animation (meshcat keys, fps 1: key frames are plan seconds) and the nozzle path
    model, data, vdata = robot.model, robot.model.createData(), viz.visual_data
    paths = [viz.getViewerNodeName(g, pin.GeometryType.VISUAL) for g in visual.geometryObjects]
    pos = {p: [] for p in paths}
    quat = {p: [] for p in paths}
    nozzle = np.empty((ts.size, 3))
    for i, q in enumerate(qs):
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        pin.updateGeometryPlacements(model, data, visual, vdata)
        for g, p in enumerate(paths):
            M = vdata.oMg[g]
            pos[p].append(M.translation.tolist())
            quat[p].append(pin.Quaternion(M.rotation).coeffs().tolist())  # x, y, z, w as three.js
        nozzle[i] = data.oMf[robot.nozzle_id].translation
    frames = ts.tolist()
    clips = {vis[p].path: AnimationClip({"position": AnimationTrack("position", "vector3", frames, pos[p]),
                                         "quaternion": AnimationTrack("quaternion", "quaternion", frames, quat[p])},
                                        fps=1) for p in paths}

    on = gun_on_at(plan, ts)
    rgb = np.where(on[:, None], GUN_ON_RGB, GUN_OFF_RGB).astype(np.float32)
    root["path"].set_object(mg.Line(mg.PointsGeometry(nozzle.T.astype(np.float32), np.full_like(nozzle.T, 0.8,
                                                                                                np.float32)),
                                    mg.LineBasicMaterial(vertexColors=True, transparent=True, opacity=0.35)))
    n_chunks = min(PATH_CHUNKS_MAX, ts.size - 1)
    bounds = np.linspace(0, ts.size - 1, n_chunks + 1).round().astype(int).tolist()
    for c in range(n_chunks):
        a, b = bounds[c], bounds[c + 1]
        node = root[f"path_done/{c:03d}"]
        node.set_object(mg.Line(mg.PointsGeometry(nozzle[a:b + 1].T.astype(np.float32), rgb[a:b + 1].T),
                                mg.LineBasicMaterial(vertexColors=True)))
        node.set_property("visible", bool(a == 0))
        # shown from the chunk's first key on: the path done so far, whatever way the slider moved
        keys = [(0.0, False), (frames[a], True), (frames[-1], True)] if a else [(0.0, True), (frames[-1], True)]
        clips[node.path] = AnimationClip({"visible": AnimationTrack("visible", "boolean", [t for t, _ in keys],
                                                                    [v for _, v in keys])}, fps=1)
    rec.send(SetAnimation(Animation(clips), play=True))

    # the view: meshcat orbits its world origin, so the scene is moved to put the duct's middle there
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    centre = 0.5 * (lo + hi)
    root.set_transform(_translation(-centre))
    extent = hi - lo
    dist = max(0.7 * extent[0], 1.6 * max(extent[1], extent[2]), 0.8)
    eye = dist * np.array([-0.35, -1.0, 0.45]) / np.linalg.norm([-0.35, -1.0, 0.45])
    # the camera's parent is y-up (three.js): world (x, y, z) is (x, z, −y) there
    vis["/Cameras/default/rotated/<object>"].set_property("position", [eye[0], eye[2], -eye[1]])
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)

    st = coating.stats["whole"]
    dev = ("no paint" if st["dev_pos"] is None
           else f"+{100 * st['dev_pos']:.1f} % / −{100 * st['dev_neg']:.1f} % about its mean {st['mean']:.3f}")
    caption = (f"plan {plan.name}: {plan.duration_s:.1f} s, {len(plan.rings)} rings; duct {duct.name} "
               f"({duct.length_m:g} m). Film on the wall (the plan's predicted film, 1-D stroke model on its FK): "
               f"{dev}. Blue {1 - FILM_SPAN:.2f}, white 1.00, red {1 + FILM_SPAN:.2f} of the design film "
               f"{design_m * 1e6:.1f} µm. Nozzle path: orange gun on, grey off. Time: Open Controls → Animations"
               + "".join(f". Note: {n}" for n in notes))
    return Scene(tuple(rec.commands), caption, ts)


def _translation(p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


# --- the server ----------------------------------------------------------------------------------------------

_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>ductpaint view: {title}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#caption {{ position: absolute; left: 0; bottom: 0; max-width: 60em; padding: 6px 10px; font: 13px sans-serif;
            color: #fff; background: rgba(0, 0, 0, 0.55); }}
</style></head>
<body>
<div id="meshcat-pane"></div>
<div id="caption">{caption}</div>
<script src="main.min.js"></script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
viewer.connect();
</script>
</body>
</html>
"""


class Served:
    """What the server hands out: the scene, set once built (the loop that serves it starts after)."""

    scene: Scene
    title: str = ""


def make_app(served: Served):
    """The tornado application: the page at /static/, meshcat's JavaScript beside it, the scene on the
    websocket at / (where meshcat's page connects); a plain GET of / goes to the page."""
    import tornado.web
    import tornado.websocket
    from meshcat.servers.zmqserver import VIEWER_ROOT

    class Page(tornado.web.RequestHandler):
        def get(self) -> None:
            self.set_header("Content-Type", "text/html; charset=utf-8")
            self.write(_PAGE.format(title=html.escape(served.title), caption=html.escape(served.scene.caption)))

    class Socket(tornado.websocket.WebSocketHandler):
        async def get(self, *args, **kwargs) -> None:
            if self.request.headers.get("Upgrade", "").lower() != "websocket":
                self.redirect("/static/")
                return
            await super().get(*args, **kwargs)

        def open(self, *args, **kwargs) -> None:
            for cmd in served.scene.commands:  # the whole scene, in order; nothing changes after
                self.write_message(cmd, binary=True)

    class NoIcon(tornado.web.RequestHandler):
        def get(self) -> None:  # the browser asks for one; a 404 would be logged on stderr every time
            self.set_status(204)

    return tornado.web.Application([
        (r"/favicon.ico", NoIcon),
        (r"/static/", Page),
        (r"/static/(main\.min\.js)", tornado.web.StaticFileHandler, {"path": VIEWER_ROOT}),
        (r"/", Socket),
    ])


def listen(app, port: int) -> int:
    """Bind ``app`` to 127.0.0.1:``port`` (0: a free one) on the running event loop; the port it got. A port
    that cannot be had (in use, not allowed) is bad input."""
    import errno

    import tornado.httpserver

    from ductpaint.cell.yamlread import os_reason

    server = tornado.httpserver.HTTPServer(app)
    try:
        server.listen(port, address=HOST)
    except OSError as exc:
        why = "is in use (another ductpaint view?)" if exc.errno == errno.EADDRINUSE else f"refused: {os_reason(exc)}"
        raise UsageError(f"--port {port}: {HOST}:{port} {why}: choose another port") from None
    return next(iter(server._sockets.values())).getsockname()[1]


async def _serve(served: Served, port: int, build) -> None:
    port = listen(make_app(served), port)  # before the scene is built: a port in use is refused at once
    served.scene = build()  # nothing is served before it is done: this holds the loop
    print(f"ductpaint view: {served.title} at http://{HOST}:{port}/static/ (Ctrl-C to stop)", flush=True)
    # Ctrl-C and a service manager's SIGTERM end the loop here, not by a KeyboardInterrupt raised wherever the
    # interpreter happens to be (seen on a loaded machine: the view did not end within 2 min of its SIGINT)
    import signal

    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    await stop.wait()
    print("ductpaint view: stopped", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    from ductpaint.plans.errors import PlanError
    from ductpaint.plans.planfile import load_plan
    from ductpaint.plans.provenance import rebuild

    plan = load_plan(args.plan)
    try:
        duct, process, robot, design_m, notes = rebuild(plan.made_by or {})
    except PlanError as exc:
        raise PlanError(f"{args.plan}: cannot show it: {exc}") from None
    served = Served()
    served.title = plan.name
    try:
        asyncio.run(_serve(served, args.port, lambda: build_scene(plan, duct, process, robot, design_m, notes)))
    except KeyboardInterrupt:  # Ctrl-C while the scene was still being built, before the loop took signals
        print("ductpaint view: stopped", file=sys.stderr)
    return 0


__all__ = ["Scene", "Served", "build_scene", "film_colours", "make_app", "wall_film"]
