"""The operator's side of the Zenoh interface: a client session to the cell service, commands, credentials.

Used by ``ductpaint cmd`` and ``ductpaint monitor``. The client connects to the endpoints the service listens
on (the cell configuration's ``zenoh.listen``, or ``--connect``), in client mode, with multicast and gossip
scouting off. Credentials for the service's user/password authentication come from a file holding one line
``user:password`` (the same format as Zenoh's dictionary file); like an ssh key, the file must not be
readable by group or others.
"""

from __future__ import annotations

import json
import os
import socket
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ductpaint.cell.yamlread import read_text
from ductpaint.cli import UsageError

EXIT_OK, EXIT_REFUSED, EXIT_USAGE, EXIT_NO_SERVICE = 0, 1, 2, 3
DEFAULT_CREDENTIALS = Path("~/.config/ductpaint/credentials")
CREDENTIALS_ENV = "DUCTPAINT_CREDENTIALS"


class NoService(Exception):
    """No service answered: nothing listens, no liveliness token, or no reply in time (exit status 3)."""


class SessionRefused(Exception):
    """The service's Zenoh refused the session: missing or wrong user/password (exit status 1)."""


@dataclass(frozen=True)
class Credentials:
    user: str
    password: str
    source: Path


def read_credentials(path: str | Path | None) -> Credentials | None:
    """The credentials file named on the command line, in ``$DUCTPAINT_CREDENTIALS``, or the default one.

    Returns None when no file is named and the default does not exist (then the session opens without
    credentials, which a service with authentication refuses).
    """
    explicit = path is not None or os.environ.get(CREDENTIALS_ENV)
    p = Path(path or os.environ.get(CREDENTIALS_ENV) or DEFAULT_CREDENTIALS).expanduser()
    if not p.exists():
        if explicit:
            raise UsageError(f"credentials file {p}: does not exist")
        return None
    text = read_text(p, UsageError, "the credentials file", max_bytes=4096)  # a FIFO is refused, not waited on
    try:
        st = p.stat()
    except OSError as exc:
        raise UsageError(f"credentials file {p}: cannot read: {exc.strerror or exc}") from None
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise UsageError(f"credentials file {p}: readable by others (mode {stat.S_IMODE(st.st_mode):04o}); "
                         f"chmod 600 {p}")
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.strip().startswith("#")]
    if len(lines) != 1 or ":" not in lines[0] or lines[0].startswith(":") or lines[0].endswith(":"):
        raise UsageError(f"credentials file {p}: expected one line 'user:password'")
    user, password = lines[0].split(":", 1)
    return Credentials(user, password, p)


def client_config(connect: list[str], credentials: Credentials | None, timeout_ms: int = 2000):
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("client"))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("connect/timeout_ms", json.dumps(timeout_ms))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(False))
    conf.insert_json5("scouting/gossip/enabled", json.dumps(False))
    if credentials is not None:
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(credentials.user))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(credentials.password))
    return conf


def _tcp_reachable(endpoint: str, timeout_s: float = 0.5) -> bool:
    proto, _, addr = endpoint.partition("/")
    if proto not in ("tcp", "tls") or ":" not in addr:
        return False
    host, _, port = addr.rpartition(":")
    host = host.strip("[]")
    try:
        with socket.create_connection((host, int(port.split("#")[0])), timeout=timeout_s):
            return True
    except (OSError, ValueError):
        return False


def open_session(connect: list[str], credentials: Credentials | None, timeout_ms: int = 2000):
    """A client session, or :class:`NoService` / :class:`SessionRefused` with a message saying why."""
    import zenoh

    try:
        return zenoh.open(client_config(connect, credentials, timeout_ms))
    except zenoh.ZError as exc:
        eps = ", ".join(connect)
        if any(_tcp_reachable(ep) for ep in connect):
            who = f"user {credentials.user!r} from {credentials.source}" if credentials else "no credentials"
            raise SessionRefused(f"the service at {eps} refused the session ({who}): check the user and password "
                                 f"(--credentials FILE with one line 'user:password')") from exc
        raise NoService(f"no ductpaint service at {eps}: nothing listens there "
                        f"(is ductpaint.service running? systemctl status ductpaint)") from exc


def service_alive(session: Any, prefix: str, timeout_s: float = 1.0) -> bool:
    replies = session.liveliness().get(f"{prefix}/alive", timeout=timeout_s)
    return any(r.ok is not None for r in replies)


def send_command(session: Any, prefix: str, verb: str, args: dict[str, Any], timeout_s: float) -> dict[str, Any]:
    """One query on ``<prefix>/cmd/<verb>``; the reply object, or :class:`NoService` when none came."""
    import zenoh

    payload = json.dumps(args) if args else None
    # the source info names this session: the service rate-limits commands per session by it
    replies = session.get(f"{prefix}/cmd/{verb}", payload=payload, timeout=timeout_s,
                          source_info=zenoh.SourceInfo(session.id, 0))
    for r in replies:
        if r.ok is not None:
            try:
                obj = json.loads(r.ok.payload.to_bytes().decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise NoService(f"the reply to {verb} is not JSON ({exc})") from None
            if not isinstance(obj, dict) or "ok" not in obj:
                raise NoService(f"the reply to {verb} is not a ductpaint reply: {obj!r:.200}")
            return obj
        # the service never replies with an error: this one is Zenoh's own (a timeout): no reply came
        err = r.err.payload.to_string() if r.err is not None else "no reply"
        raise NoService(f"the service is alive but sent no reply to {verb} within {timeout_s:g} s ({err})")
    raise NoService(f"the service is alive but sent no reply to {verb} within {timeout_s:g} s (a monitor-only "
                    f"identity may not send commands; or the service is busy)")
