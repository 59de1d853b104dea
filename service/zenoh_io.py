"""The Zenoh interface: state, events, commands and liveliness under the cell's key prefix.

Keys (``<prefix>`` = the cell's ``zenoh.prefix``, ``ductpaint/<cell>``):

- ``<prefix>/state``: JSON snapshot at 25 Hz (best effort, congestion control DROP: a late subscriber loses
  old states, never the cycle's time);
- ``<prefix>/event``: every event once, in order (reliable, congestion control BLOCK: from this module's own
  thread, never from the cycle);
- ``<prefix>/cmd/<verb>``: queryables; the query payload is a JSON object (empty = ``{}``), the reply JSON
  ``{"ok": bool, "state": str, "error": str|null}`` (``status`` adds ``"status"``: the snapshot);
- ``<prefix>/alive``: a liveliness token while the streamer runs.

The verb is the last segment of the query's key after ``cmd/``, whatever the segments before it matched
with: ``ductpaint/*/cmd/stop`` stops every cell that hears it. A payload key the verb does not take is refused,
naming it.

The session is opened before the control thread raises its priority (threads inherit it), and nothing here
runs in the cycle: queries are handed from Zenoh's callback to a command thread, which parses and waits on
the :class:`CommandPort` for the cycle's reply. Every failure of a handler becomes the error of its reply; the
thread goes on. A plan to ``load`` is read by :class:`PlanReader` in a thread of its own, bounded in time,
after its path was checked (length, NUL bytes) and its files were found to be regular files (a FIFO would
block the read).
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import stat
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from ductpaint.cell import CellConfig
from ductpaint.plans.errors import PlanError
from ductpaint.plans.planfile import load_plan
from ductpaint.service import sdo_verb
from ductpaint.service.homing import Homer
from ductpaint.streamer.errors import StreamerError
from ductpaint.streamer.interface import VERBS
from ductpaint.streamer.mailbox import STOP_LANE, CommandPort
from ductpaint.streamer.prepared import prepare_plan

MAX_PAYLOAD = 4096  # bytes of a command's JSON body
REPLY_TIMEOUT_S = 5.0
# the keys a verb's payload may have (others: none)
ARG_KEYS = {"load": ("plan",), "speed": ("percent",), "reset": ("joint",), "home": ("joint",),
            "jog": ("joint", "axis", "direction", "speed_percent")}
MAX_PLAN_PATH = 1024  # bytes of a plan path in a load command (PATH_MAX is 4096: far more than a plan needs)
MAX_NAME = 255  # bytes of one path component (NAME_MAX)
PLAN_READ_TIMEOUT_S = 10.0  # a plan that takes longer to read (a hung network file system) is refused
# Commands outside the stop lane, per session: a steady rate and a burst. An operator's tool sends a few a
# second (an HMI polling status: 2-10); a session above this gets "busy" at once, from Zenoh's callback.
SESSION_RATE_HZ = 20.0
SESSION_BURST = 40
BUSY = f"busy: more than {SESSION_RATE_HZ:g} commands a second from this session; try again"
MAX_QUEUED_PER_SESSION = 8  # of the command thread's queue: one session's flood cannot fill it for the others
MAX_SESSIONS = 256  # sessions tracked; more (spoofed source ids) share one bucket
ANONYMOUS = "anonymous"  # queries without source info (raw Zenoh gets) share one bucket


class RateLimit:
    """A token bucket per session: ``allow(session)`` is True while the session keeps to the rate."""

    def __init__(self, rate_hz: float = SESSION_RATE_HZ, burst: int = SESSION_BURST,
                 clock=time.monotonic) -> None:
        self.rate_hz, self.burst, self._clock = rate_hz, burst, clock
        self._buckets: dict[str, list[float]] = {}
        self._lock = threading.Lock()

    def allow(self, session: str) -> bool:
        now = self._clock()
        with self._lock:
            b = self._buckets
            if session not in b and len(b) >= MAX_SESSIONS:
                for k in [k for k, (tokens, t) in b.items() if tokens + (now - t) * self.rate_hz >= self.burst]:
                    del b[k]  # full again: as good as new
                if len(b) >= MAX_SESSIONS:
                    session = "others"
            tokens, t = b.get(session, (float(self.burst), now))
            tokens = min(float(self.burst), tokens + (now - t) * self.rate_hz)
            ok = tokens >= 1.0
            b[session] = [tokens - 1.0 if ok else tokens, now]
            return ok


def session_of(query: Any) -> str:
    """Who sent a query: the Zenoh id of the querier's session when it sends source info (``ductpaint cmd``
    does), else :data:`ANONYMOUS`. zenoh-python 1.10 gives a queryable no other trace of the querier."""
    try:
        info = query.source_info
        return str(info.source_id.zid) if info is not None else ANONYMOUS
    except Exception:
        return ANONYMOUS


def zenoh_config(cell: CellConfig, listen: list[str] | None = None, connect: list[str] | None = None
                 ) -> zenoh.Config:
    """The session config from the cell: mode, endpoints, multicast scouting off, plus the cell's JSON5 file."""
    z = cell.zenoh
    conf = zenoh.Config.from_file(str(z.config_file)) if z.config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(z.mode))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(False))
    conf.insert_json5("scouting/gossip/enabled", json.dumps(False))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen if listen is not None else z.listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect if connect is not None else z.connect)))
    return conf


def open_control(cell: CellConfig) -> str | None:
    """Why anyone who reaches the cell's endpoints may send commands, or None when the cell's Zenoh config
    (``zenoh.config_file``) has user/password authentication and access control that denies by default."""
    f = cell.zenoh.config_file
    if f is None:
        return "the cell names no zenoh.config_file: no authentication, no access control"
    try:
        conf = zenoh.Config.from_file(str(f))
    except (zenoh.ZError, OSError, ValueError) as exc:
        raise StreamerError(f"{f}: not a Zenoh configuration: {str(exc).splitlines()[0]}") from None

    def get(key: str) -> Any:
        return json.loads(conf.get_json(key))

    if get("access_control/enabled") is not True:
        return f"{f}: access_control is not enabled"
    if get("access_control/default_permission") != "deny":
        return f"{f}: access_control's default_permission is not \"deny\""
    if not get("transport/auth/usrpwd/dictionary_file"):
        return f"{f}: no user/password authentication (transport/auth/usrpwd/dictionary_file)"
    return None


def reply_json(ok: bool, state: str, error: str | None, extra: dict[str, Any] | None = None) -> str:
    return json.dumps({"ok": ok, "state": state, "error": error, **(extra or {})}, separators=(",", ":"))


def verb_of(key: str) -> str:
    """The verb of a query's key expression: its last segment, after ``cmd/``, whatever the segments before it
    were (``ductpaint/*/cmd/stop`` is a stop); "" when the key does not end in ``cmd/<verb>``."""
    head, _, verb = key.rpartition("/")  # cheaper than split: every query of a flood comes through here
    return verb if head == "cmd" or head.endswith("/cmd") else ""


def parse_payload(verb: str, payload: bytes | None) -> tuple[dict[str, Any] | None, str | None]:
    """The payload of a command as a JSON object with only the keys its verb takes, or an error."""
    if verb not in VERBS:
        return None, f"unknown command {verb!r}; commands: {', '.join(VERBS)}"
    raw = payload or b""
    if len(raw) > MAX_PAYLOAD:
        return None, f"payload of {len(raw)} bytes is larger than the {MAX_PAYLOAD} bytes a command may have"
    args: Any = {}
    if raw.strip():
        try:
            args = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
            return None, f"payload is not valid JSON ({exc}); send a JSON object such as {{\"percent\": 50}}"
        if not isinstance(args, dict):
            return None, f"payload must be a JSON object, got {type(args).__name__}"
    allowed = ARG_KEYS.get(verb, ())
    unknown = [k for k in args if k not in allowed]
    if unknown:
        takes = f"takes only {', '.join(repr(k) for k in allowed)}" if allowed else "takes no arguments"
        return None, f"{verb}: unknown key {unknown[0]!r} in the payload ({verb} {takes})"
    return args, None


def plan_path(text: Any, root: Path | None) -> Path:
    """The plan folder a load names, checked before anything touches the file system: a string of bounded
    length without NUL bytes; with a plans folder ``root``, relative paths resolve against it and a path that
    leads out of it (``..``, a symlink) is refused. Raises :class:`PlanError` with the reason."""
    if not isinstance(text, str) or not text:
        raise PlanError("load needs {\"plan\": \"<plan folder>\"}")
    if "\0" in text:
        raise PlanError("load: the plan path contains a NUL byte")
    size = len(text.encode("utf-8", "surrogatepass"))
    if size > MAX_PLAN_PATH:
        raise PlanError(f"load: the plan path is {size} bytes long; at most {MAX_PLAN_PATH}")
    if any(len(part.encode("utf-8", "surrogatepass")) > MAX_NAME for part in text.split("/")):
        raise PlanError(f"load: a name in the plan path is longer than {MAX_NAME} bytes")
    p = Path(text)
    if root is None:
        return p
    try:
        real_root = Path(os.path.realpath(root))
        full = Path(os.path.realpath(root / p))  # an absolute p replaces root
    except (OSError, ValueError) as exc:  # a name the file system cannot encode (a lone surrogate), a loop
        raise PlanError(f"load: {text!r}: not a usable path ({exc})") from None
    if not full.is_relative_to(real_root):
        raise PlanError(f"load: {text}: outside the plans folder {root} (plans are loaded only from there)")
    return full


def check_plan_files(folder: Path) -> None:
    """Every entry of a plan folder is a regular file or a folder: a FIFO or a device would block the read."""
    try:
        st = os.stat(folder)
    except OSError as exc:
        raise PlanError(f"{folder}: not a plan folder ({exc.strerror or exc})") from None
    if not stat.S_ISDIR(st.st_mode):
        raise PlanError(f"{folder}: not a plan folder (not a directory)")
    try:
        entries = list(os.scandir(folder))
    except OSError as exc:
        raise PlanError(f"{folder}: cannot list: {exc.strerror or exc}") from None
    for entry in entries:
        try:
            mode = os.stat(entry.path).st_mode  # stat never opens: it does not block on a FIFO
        except OSError:
            continue  # a dangling link: load_plan says so if the plan needs it
        if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
            raise PlanError(f"{entry.path}: not a regular file (a FIFO, device or socket): refused")


class PlanReader:
    """Reads and prepares the plan of a ``load`` in a thread of its own, bounded in time: a plan on a hung file
    system costs that load, never the command thread. One read at a time."""

    def __init__(self, cell: CellConfig, root: Path | None, timeout_s: float = PLAN_READ_TIMEOUT_S) -> None:
        self.cell, self.root, self.timeout_s = cell, root, timeout_s
        self._stuck: threading.Thread | None = None

    def read(self, text: Any) -> tuple[dict[str, Any] | None, str | None]:
        try:
            path = plan_path(text, self.root)
        except PlanError as exc:
            return None, str(exc)
        if self._stuck is not None and self._stuck.is_alive():
            return None, "a previous load is still reading its plan; try again later"
        box: dict[str, Any] = {}
        th = threading.Thread(target=self._work, args=(path, box), name="ductpaint-planread", daemon=True)
        th.start()
        th.join(self.timeout_s)
        if th.is_alive():
            self._stuck = th
            return None, f"reading the plan {path} took longer than {self.timeout_s:g} s: refused"
        if "error" in box:
            return None, box["error"]
        return {"prepared": box["prepared"], "path": str(path)}, None

    def _work(self, path: Path, box: dict[str, Any]) -> None:
        try:
            check_plan_files(path)
            plan = load_plan(path, self.cell)
            box["prepared"] = prepare_plan(plan, self.cell, source=str(path))
        except PlanError as exc:
            box["error"] = str(exc).replace("\n", "; ")
        except Exception as exc:  # any other failure of the reader is this load's, reported in its reply
            box["error"] = f"cannot read the plan {path}: {type(exc).__name__}: {exc}"


class ZenohIO:
    """The embedded session: publishes what the cycle posts, serves commands, holds the liveliness token."""

    def __init__(self, cell: CellConfig, port: CommandPort, listen: list[str] | None = None,
                 connect: list[str] | None = None, drivers: Any = None) -> None:
        self.prefix = cell.zenoh.prefix.rstrip("/")
        self.port = port
        self.drivers = drivers  # for the sdo verb (ductpaint.service.sdo_verb); None: the verb is unknown
        self.homer = Homer(cell, drivers, port) if drivers is not None else None  # the home verb's SDO part
        self.plans = PlanReader(cell, cell.plans_dir)
        endpoints = list(listen if listen is not None else cell.zenoh.listen)
        try:
            self.session = zenoh.open(zenoh_config(cell, listen, connect))
        except zenoh.ZError as exc:
            why = str(exc).split(" at /")[0]
            raise StreamerError(f"cannot open the Zenoh session listening on {', '.join(endpoints) or '(none)'}: "
                                f"{why}; is another streamer running? (choose another endpoint, e.g. --listen "
                                f"tcp/127.0.0.1:7448)") from None
        s = self.session
        self._pub_state = s.declare_publisher(f"{self.prefix}/state", encoding=zenoh.Encoding.APPLICATION_JSON,
                                              congestion_control=zenoh.CongestionControl.DROP,
                                              reliability=zenoh.Reliability.BEST_EFFORT)
        self._pub_event = s.declare_publisher(f"{self.prefix}/event", encoding=zenoh.Encoding.APPLICATION_JSON,
                                              congestion_control=zenoh.CongestionControl.BLOCK,
                                              reliability=zenoh.Reliability.RELIABLE)
        self._queries: queue.Queue[tuple[Any, str]] = queue.Queue(64)
        self._queued: dict[str, int] = {}  # queries in that queue per session (only the callback adds)
        self._queued_lock = threading.Lock()
        self._stop_replies: queue.SimpleQueue[tuple[Any, str, Any, float]] = queue.SimpleQueue()
        self.limit = RateLimit()
        self._keys = {v: f"{self.prefix}/cmd/{v}" for v in (*VERBS, "sdo")}  # reply keys, made once
        self._busy_replies: dict[str, bytes] = {}  # the rate limit's refusal per job state, made once each
        self._queryable = s.declare_queryable(f"{self.prefix}/cmd/*", self._on_query)
        self._token = s.liveliness().declare_token(f"{self.prefix}/alive")
        self._stop = threading.Event()
        self.beats = {"ductpaint-cmd": time.monotonic(), "ductpaint-stoplane": time.monotonic()}  # last rounds
        self._threads = [threading.Thread(target=self._serve_commands, name="ductpaint-cmd", daemon=True),
                         threading.Thread(target=self._serve_stop_lane, name="ductpaint-stoplane", daemon=True)]
        for th in self._threads:
            th.start()

    # --- commands ------------------------------------------------------------------------------------------
    def _reply(self, query: zenoh.Query, verb: str, text: str) -> None:
        """Reply on the concrete key of this cell's verb (the query's key may hold wildcards); never raises:
        a querier that went away costs its reply, not the thread that answers."""
        key = self._keys.get(verb) or query.key_expr
        with contextlib.suppress(Exception):
            query.reply(key, text)
        with contextlib.suppress(Exception):
            query.drop()

    def _on_query(self, query: zenoh.Query) -> None:  # Zenoh's thread: hand over, never wait
        """Every query comes through here, holding the GIL the cycle needs: a stop-lane verb goes to the cycle at
        once; a query over its session's rate is refused right here with a reply made once per job state (no
        JSON work, no lock the cycle takes), so a flood costs as little Python as a reply can."""
        verb = ""
        try:
            verb = verb_of(str(query.key_expr))
            if verb in STOP_LANE:
                self._stop_lane(query, verb)
                return
            who = session_of(query)
            if not self.limit.allow(who) or self._queued.get(who, 0) >= MAX_QUEUED_PER_SESSION:
                state = self.port.last_state
                text = self._busy_replies.get(state)
                if text is None:
                    text = self._busy_replies[state] = reply_json(False, state, BUSY).encode()
                try:
                    query.reply(self._keys.get(verb) or query.key_expr, text)
                finally:
                    query.drop()
                return
            with self._queued_lock:
                self._queued[who] = self._queued.get(who, 0) + 1
            try:
                self._queries.put_nowait((query, who))
            except queue.Full:
                self._done_with(who)
                raise
        except queue.Full:
            self._reply(query, verb, reply_json(False, self.port.last_state, "busy: too many queries"))
        except Exception as exc:
            self._reply(query, verb, reply_json(False, self.port.last_state,
                                                f"{verb or 'command'} failed: {type(exc).__name__}: {exc}"))

    def _stop_lane(self, query: zenoh.Query, verb: str) -> None:
        """Straight from Zenoh's callback into the cycle's stop lane (no thread in between, never refused as
        busy); the reply goes out from the stop-lane thread once the cycle acted on it."""
        args, error = parse_payload(verb, query.payload.to_bytes() if query.payload is not None else None)
        if error is not None:
            self._reply(query, verb, reply_json(False, self.port.last_state, error))
            return
        waiter = self.port.urgent(verb, args)
        self._stop_replies.put((query, verb, waiter, time.monotonic() + REPLY_TIMEOUT_S))

    def _serve_stop_lane(self) -> None:
        while not self._stop.is_set():
            self.beats["ductpaint-stoplane"] = time.monotonic()
            try:
                query, verb, w, deadline = self._stop_replies.get(timeout=0.05)
            except queue.Empty:
                continue
            try:
                if w.event.wait(max(0.0, deadline - time.monotonic())) and w.reply is not None:
                    r = w.reply
                    lane = {"queued_cycle": w.queued, "taken_cycle": w.taken}
                    text = reply_json(r.ok, r.state, r.error, {**(r.extra or {}), "stop_lane": lane})
                else:
                    self.port.forget(w)
                    text = reply_json(False, self.port.last_state,
                                      f"no reply from the control cycle within {REPLY_TIMEOUT_S:g} s")
            except Exception as exc:
                text = reply_json(False, self.port.last_state, f"{verb} failed: {type(exc).__name__}: {exc}")
            self._reply(query, verb, text)

    def _serve_commands(self) -> None:
        while not self._stop.is_set():
            self.beats["ductpaint-cmd"] = time.monotonic()
            try:
                query, who = self._queries.get(timeout=0.05)
            except queue.Empty:
                continue
            self._done_with(who)
            verb = ""
            try:
                verb = verb_of(str(query.key_expr))
                text = self._answer(verb, query.payload.to_bytes() if query.payload is not None else None)
            except Exception as exc:  # a handler's bug is its reply's error, never the end of this thread
                text = reply_json(False, self.port.last_state,
                                  f"{verb or 'command'} failed: {type(exc).__name__}: {exc}")
            self._reply(query, verb, text)

    def _done_with(self, who: str) -> None:
        with self._queued_lock:
            n = self._queued.get(who, 1) - 1
            if n > 0:
                self._queued[who] = n
            else:
                self._queued.pop(who, None)

    def _answer(self, verb: str, payload: bytes | None) -> str:
        if verb == "sdo" and self.drivers is not None:  # in this thread, never the cycle's (ductpaint.service.sdo_verb)
            ok, error, extra = sdo_verb.answer(self.drivers, self.port.last_state, payload)
            return reply_json(ok, self.port.last_state, error, extra)
        args, error = parse_payload(verb, payload)
        if error is None and verb == "load":
            args, error = self.plans.read(args.get("plan"))
        if error is not None:
            return reply_json(False, self.port.last_state, error)
        if verb == "home" and self.homer is not None:  # SDO in its own thread, never the cycle's
            ok, error, extra = self.homer.request(args)
            return reply_json(ok, self.port.last_state, error, extra)
        r = self.port.submit(verb, args, REPLY_TIMEOUT_S)
        return reply_json(r.ok, r.state, r.error, r.extra)

    # --- publishing (called from the I/O thread) --------------------------------------------------------------
    def publish_state(self, snap: dict[str, Any]) -> None:
        self._pub_state.put(json.dumps(snap, separators=(",", ":")))

    def publish_event(self, ev: dict[str, Any]) -> None:
        self._pub_event.put(json.dumps(ev, separators=(",", ":")))

    def close(self) -> None:
        self._stop.set()
        for th in self._threads:
            th.join(timeout=2.0)
        try:
            self._token.undeclare()
            self._queryable.undeclare()
            self._pub_state.undeclare()
            self._pub_event.undeclare()
        finally:
            self.session.close()
