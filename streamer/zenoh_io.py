"""The Zenoh interface: state, events, commands and liveliness under the cell's key prefix.

Keys (``<prefix>`` = the cell's ``zenoh.prefix``, ``ductpaint/<cell>``):

- ``<prefix>/state``: JSON snapshot at 25 Hz (best effort, congestion control DROP: a late subscriber loses
  old states, never the cycle's time);
- ``<prefix>/event``: every event once, in order (reliable, congestion control BLOCK: from this module's own
  thread, never from the cycle);
- ``<prefix>/cmd/<verb>``: queryables; the query payload is a JSON object (empty = ``{}``), the reply JSON
  ``{"ok": bool, "state": str, "error": str|null}`` (``status`` adds ``"status"``: the snapshot);
- ``<prefix>/alive``: a liveliness token while the streamer runs.

The session is opened before the control thread raises its priority (threads inherit it), and nothing here
runs in the cycle: queries are handed from Zenoh's callback to a command thread, which parses, loads plans
from disk, and waits on the :class:`CommandPort` for the cycle's reply.
"""

from __future__ import annotations

import json
import queue
import threading
from pathlib import Path
from typing import Any

import zenoh

from cell import CellConfig
from plans.errors import PlanError
from plans.planfile import load_plan
from streamer.errors import StreamerError
from streamer.job import VERBS, prepare_plan
from streamer.mailbox import CommandPort

MAX_PAYLOAD = 4096  # bytes of a command's JSON body
REPLY_TIMEOUT_S = 5.0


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


def reply_json(ok: bool, state: str, error: str | None, extra: dict[str, Any] | None = None) -> str:
    return json.dumps({"ok": ok, "state": state, "error": error, **(extra or {})}, separators=(",", ":"))


class CommandParser:
    """Turns a query (verb + payload bytes) into a command for the cycle, or an error reply.

    Loading a plan reads and validates it here, outside the cycle; the cycle receives the prepared plan.
    """

    def __init__(self, cell: CellConfig) -> None:
        self.cell = cell

    def parse(self, verb: str, payload: bytes | None) -> tuple[dict[str, Any] | None, str | None]:
        if verb not in VERBS:
            return None, f"unknown command {verb!r}; commands: {', '.join(VERBS)}"
        raw = payload or b""
        if len(raw) > MAX_PAYLOAD:
            return None, f"payload of {len(raw)} bytes is larger than the {MAX_PAYLOAD} bytes a command may have"
        args: Any = {}
        if raw.strip():
            try:
                args = json.loads(raw.decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                return None, f"payload is not valid JSON ({exc}); send a JSON object such as {{\"percent\": 50}}"
            if not isinstance(args, dict):
                return None, f"payload must be a JSON object, got {type(args).__name__}"
        if verb == "load":
            path = args.get("plan")
            if not isinstance(path, str) or not path:
                return None, "load needs {\"plan\": \"<plan folder>\"}"
            try:
                plan = load_plan(Path(path), self.cell)
            except PlanError as exc:
                return None, str(exc).replace("\n", "; ")
            args = {"prepared": prepare_plan(plan, self.cell, source=path), "path": path}
        return args, None


class ZenohIO:
    """The embedded session: publishes what the cycle posts, serves commands, holds the liveliness token."""

    def __init__(self, cell: CellConfig, port: CommandPort, listen: list[str] | None = None,
                 connect: list[str] | None = None) -> None:
        self.prefix = cell.zenoh.prefix.rstrip("/")
        self.port = port
        self.parser = CommandParser(cell)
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
        self._queries: queue.Queue[Any] = queue.Queue(64)
        self._queryable = s.declare_queryable(f"{self.prefix}/cmd/*", self._on_query)
        self._token = s.liveliness().declare_token(f"{self.prefix}/alive")
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._serve_commands, name="ductpaint-cmd", daemon=True)]
        for th in self._threads:
            th.start()
        self.published_states = 0
        self.published_events = 0

    # --- commands ------------------------------------------------------------------------------------------
    def _on_query(self, query: zenoh.Query) -> None:  # Zenoh's thread: hand over, never wait
        try:
            self._queries.put_nowait(query)
        except queue.Full:
            query.reply(query.key_expr, reply_json(False, self.port.last_state, "busy: too many queries"))
            query.drop()

    def _serve_commands(self) -> None:
        while not self._stop.is_set():
            try:
                query = self._queries.get(timeout=0.05)
            except queue.Empty:
                continue
            try:
                self._answer(query)
            finally:
                query.drop()

    def _answer(self, query: zenoh.Query) -> None:
        key = str(query.key_expr)
        verb = key[len(self.prefix) + len("/cmd/"):]
        payload = query.payload.to_bytes() if query.payload is not None else None
        args, error = self.parser.parse(verb, payload)
        if error is not None:
            text = reply_json(False, self.port.last_state, error)
        else:
            r = self.port.submit(verb, args, REPLY_TIMEOUT_S)
            text = reply_json(r.ok, r.state, r.error, r.extra)
        query.reply(query.key_expr, text)

    # --- publishing (called from the I/O thread) --------------------------------------------------------------
    def publish_state(self, snap: dict[str, Any]) -> None:
        self._pub_state.put(json.dumps(snap, separators=(",", ":")))
        self.published_states += 1

    def publish_event(self, ev: dict[str, Any]) -> None:
        self._pub_event.put(json.dumps(ev, separators=(",", ":")))
        self.published_events += 1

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
