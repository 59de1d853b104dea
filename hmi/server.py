"""The web server of the operator's screen (``ductpaint hmi``): starlette on uvicorn, a separate process that is
a Zenoh client of the cell service (:mod:`ductpaint.hmi.bridge`).

- ``GET /``: the page (``static/index.html``). The controls are cut out of it unless the service answered this
  screen's identity as one that may command (:class:`ductpaint.hmi.bridge.Role`): a monitor-only page has no
  controls in it at all, and reloads itself when the role changes.
- ``GET /ws``: a WebSocket that pushes what changed: the link (connected or not, the role), the newest state
  (every state the screen received, at most one per wake-up: a slow browser gets the newest, never a queue),
  the events since the last message, the rings and the film.
- ``POST /api/cmd/<verb>``: one command (JSON body, as ``…/cmd/<verb>`` takes it); the reply is the service's
  ``{"ok", "state", "error"}``. Refused with 403 when the screen is monitor-only, 400 for a bad verb or body,
  403 for a request from another origin (a page elsewhere must not drive the cell through this browser), 503
  when the service does not answer.
- ``GET /api/state``: the link and the newest state, as JSON.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import json
import math
import socket
from pathlib import Path
from typing import Any

import anyio
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from ductpaint.hmi.bridge import Bridge, Role
from ductpaint.service.operator import NoService

STATIC = Path(__file__).with_name("static")
CONTROLS = ("<!--controls-->", "<!--/controls-->")
VERBS = ("enable", "start", "pause", "resume", "stop", "retract", "reset", "speed")  # what the page sends
COMMAND_TIMEOUT_S = 8.0
LINK_EVERY_S = 0.5  # the page hears from the server at least this often (its "disconnected" needs no timer)
MAX_BODY = 4096


def page(role: str, prefix: str) -> str:
    """The page for ``role``: the controls block is removed unless the screen may command."""
    html = (STATIC / "index.html").read_text(encoding="utf-8")
    a, b = CONTROLS
    if role != Role.OPERATOR:
        i, j = html.index(a), html.index(b) + len(b)
        html = html[:i] + html[j:]
    return html.replace("{{role}}", role).replace("{{prefix}}", prefix)


def own_host(host: str) -> bool:
    """The Host of a request names this machine: an address, localhost, or its host name. Another name (one
    that a web page's own DNS points here: DNS rebinding) would make another site this page's origin."""
    name = host.rsplit(":", 1)[0] if not host.endswith("]") else host
    name = name.strip("[]").lower()
    try:
        ipaddress.ip_address(name)
        return True
    except ValueError:
        pass
    return name in {"localhost", socket.gethostname().lower(), socket.getfqdn().lower()}


def command_args(verb: str, body: bytes) -> dict[str, Any]:
    """The JSON body of a command from the page, checked here (raises ValueError with the reason)."""
    if verb not in VERBS:
        raise ValueError(f"unknown command {verb!r}; this screen sends {', '.join(VERBS)}")
    if len(body) > MAX_BODY:
        raise ValueError(f"the body is larger than {MAX_BODY} bytes")
    args = json.loads(body.decode("utf-8")) if body.strip() else {}
    if not isinstance(args, dict):
        raise ValueError("the body must be a JSON object")
    allowed = {"speed": ("percent",), "reset": ("joint",)}.get(verb, ())
    if unknown := [k for k in args if k not in allowed]:
        raise ValueError(f"{verb}: unknown key {unknown[0]!r}")
    if verb == "speed":
        pct = args.get("percent")
        if isinstance(pct, bool) or not isinstance(pct, int | float) or not math.isfinite(pct) \
                or not 10 <= pct <= 120:
            raise ValueError(f"speed: percent must be a number from 10 to 120, got {pct!r}")
    if verb == "reset" and "joint" in args and not isinstance(args["joint"], str):
        raise ValueError("reset: joint must be a joint name")
    return args


class Screen:
    """The web app around one :class:`Bridge`."""

    def __init__(self, bridge: Bridge) -> None:
        self.bridge = bridge
        self.loop: asyncio.AbstractEventLoop | None = None
        self.clients: set[asyncio.Event] = set()
        bridge.notify = self._notify
        self.app = Starlette(routes=[
            Route("/", self.index),
            Route("/api/state", self.api_state),
            Route("/api/cmd/{verb}", self.api_cmd, methods=["POST"]),
            WebSocketRoute("/ws", self.ws),
            Mount("/static", StaticFiles(directory=STATIC), name="static"),
        ], lifespan=self._lifespan)

    @contextlib.asynccontextmanager
    async def _lifespan(self, app):
        self.loop = asyncio.get_running_loop()
        self.bridge.start()
        try:
            yield
        finally:
            self.loop = None
            await anyio.to_thread.run_sync(self.bridge.close)

    def _notify(self) -> None:  # any thread: wake the clients, never wait
        loop = self.loop
        if loop is not None:
            with contextlib.suppress(RuntimeError):  # the loop is closing
                loop.call_soon_threadsafe(self._wake)

    def _wake(self) -> None:
        for ev in self.clients:
            ev.set()

    def link(self) -> dict[str, Any]:
        b = self.bridge
        return {"connected": b.connected, "why": None if b.connected else b.problem, "role": b.role,
                "prefix": b.prefix}

    async def index(self, request: Request) -> HTMLResponse:
        return HTMLResponse(page(self.bridge.role, self.bridge.prefix), headers={"Cache-Control": "no-store"})

    async def api_state(self, request: Request) -> JSONResponse:
        return JSONResponse({**self.link(), "states": self.bridge.state_seq, "state": self.bridge.state})

    async def api_cmd(self, request: Request) -> JSONResponse:
        verb = request.path_params["verb"]
        host = request.headers.get("host", "")
        origin = request.headers.get("origin")
        if origin is not None and origin.split("://", 1)[-1] != host:
            return JSONResponse({"ok": False, "error": f"refused: a request from another origin ({origin})"}, 403)
        if not own_host(host):
            return JSONResponse({"ok": False, "error": f"refused: {host!r} is not a name of this machine"}, 403)
        if self.bridge.role != Role.OPERATOR:
            return JSONResponse({"ok": False, "state": None, "error": "refused: this screen is monitor-only (no "
                                 "operator credentials: start ductpaint hmi with --credentials of the operator)"},
                                403)
        if request.headers.get("content-type", "").split(";")[0].strip() != "application/json":
            return JSONResponse({"ok": False, "error": "refused: the body must be application/json"}, 400)
        try:
            args = command_args(verb, await request.body())
        except (ValueError, UnicodeDecodeError, RecursionError) as exc:
            return JSONResponse({"ok": False, "state": None, "error": str(exc)}, 400)
        try:
            reply = await anyio.to_thread.run_sync(self.bridge.command, verb, args, COMMAND_TIMEOUT_S)
        except NoService as exc:
            return JSONResponse({"ok": False, "state": None, "error": str(exc)}, 503)
        except Exception as exc:  # the session closed under the query (the service went away)
            return JSONResponse({"ok": False, "state": None, "error": f"{verb}: {type(exc).__name__}: {exc}"}, 503)
        return JSONResponse({**reply, "verb": verb})

    async def ws(self, websocket: WebSocket) -> None:
        await websocket.accept()
        wake = asyncio.Event()
        self.clients.add(wake)
        gone = asyncio.Event()
        refusals: list[str] = []
        reader = asyncio.create_task(self._ws_read(websocket, wake, gone, refusals))
        b = self.bridge
        sent = {"state": -1, "event": 0, "film": -1}
        last_link = None
        try:
            while not gone.is_set():
                msg: dict[str, Any] = {}
                link = self.link()
                if link != last_link:
                    msg["link"] = last_link = link
                if b.state_seq != sent["state"] and b.state is not None:
                    sent["state"] = b.state_seq
                    msg["state"] = b.state
                if evs := b.events_after(sent["event"]):
                    sent["event"] = evs[-1][0]
                    msg["events"] = [e for _, e in evs]
                if b.film_seq != sent["film"] and b.film_data is not None:
                    sent["film"] = b.film_seq
                    msg["film"] = b.film_data
                if refusals:
                    msg["refused"], refusals[:] = refusals[-1], []
                if msg:
                    await websocket.send_text(json.dumps(msg, separators=(",", ":"), allow_nan=False))
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(wake.wait(), LINK_EVERY_S)
                wake.clear()
        except (WebSocketDisconnect, RuntimeError, OSError):
            pass  # the browser went away
        finally:
            self.clients.discard(wake)
            reader.cancel()

    @staticmethod
    async def _ws_read(websocket: WebSocket, wake: asyncio.Event, gone: asyncio.Event, refusals: list[str]) -> None:
        """The page sends nothing on its WebSocket; whatever comes is read (so it cannot pile up), answered with a
        refusal and dropped: commands go by POST only, where the role and the origin are checked."""
        try:
            while True:
                await websocket.receive_text()
                refusals.append("refused: this WebSocket takes no commands (they go by POST /api/cmd/<verb>)")
                wake.set()
        except (WebSocketDisconnect, RuntimeError, KeyError, OSError):
            gone.set()
            wake.set()
