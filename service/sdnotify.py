"""sd_notify(3) without libsystemd: READY=1, STATUS=…, WATCHDOG=1, STOPPING=1 over ``$NOTIFY_SOCKET``.

systemd passes the path of a datagram socket in ``NOTIFY_SOCKET``: a file path (``/run/systemd/notify``) or,
when it starts with ``@``, a socket in the abstract namespace (the ``@`` stands for the leading NUL byte).
Each notification is one datagram of newline-separated ``KEY=VALUE`` assignments. Without the variable (run
from a shell, in tests) every call does nothing and returns False, so the service code needs no branches.

The watchdog rule (DESIGN.md §3): send ``WATCHDOG=1`` only when the control cycle has made progress since the
last ping; :class:`Watchdog` keeps that bookkeeping and the interval (half of ``WATCHDOG_USEC``).
"""

from __future__ import annotations

import os
import socket
import time


class Notifier:
    """A connection to the service manager's notification socket (or nothing, outside systemd)."""

    def __init__(self, address: str | None = None) -> None:
        addr = os.environ.get("NOTIFY_SOCKET") if address is None else address
        self.address = addr or None
        self._sock: socket.socket | None = None
        if self.address:
            target = "\0" + self.address[1:] if self.address.startswith("@") else self.address
            self._target = target
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def notify(self, **fields: object) -> bool:
        """Send one datagram, e.g. ``notify(READY=1, STATUS="ready")``. False if there is no socket or it failed.

        A failure never raises: the service keeps running without its manager rather than crash on a ping.
        """
        if self._sock is None:
            return False
        lines = []
        for key, value in fields.items():
            text = str(value).replace("\n", " ")
            lines.append(f"{key}={text}")
        try:
            self._sock.sendto("\n".join(lines).encode("utf-8"), self._target)
        except OSError:
            return False
        return True

    def ready(self, status: str = "") -> bool:
        return self.notify(READY=1, **({"STATUS": status} if status else {}))

    def status(self, text: str) -> bool:
        return self.notify(STATUS=text)

    def stopping(self, status: str = "") -> bool:
        return self.notify(STOPPING=1, **({"STATUS": status} if status else {}))

    def watchdog(self) -> bool:
        return self.notify(WATCHDOG=1)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def watchdog_interval_s(env: dict[str, str] | None = None) -> float | None:
    """Half the watchdog timeout systemd asks for (``WATCHDOG_USEC``), or None when there is no watchdog.

    ``WATCHDOG_PID`` names the process the watchdog is meant for; another process (a child) must not ping.
    """
    env = os.environ if env is None else env
    usec = env.get("WATCHDOG_USEC")
    if not usec:
        return None
    pid = env.get("WATCHDOG_PID")
    if pid and pid.isdigit() and int(pid) != os.getpid():
        return None
    try:
        value = int(usec)
    except ValueError:
        return None
    return value / 2e6 if value > 0 else None


class Watchdog:
    """Pings only on progress: ``beat(counter)`` sends WATCHDOG=1 when the counter moved and the interval passed.

    ``counter`` is the control cycle's cycle count (or anything that grows only while the loop runs): a hung
    loop stops growing it, the pings stop, and systemd kills and restarts the service after ``WatchdogSec=``.
    """

    def __init__(self, notifier: Notifier, interval_s: float | None, clock=time.monotonic) -> None:
        self.notifier = notifier
        self.interval_s = interval_s
        self._clock = clock
        self._last_value: int | None = None
        self._last_ping = -float("inf")
        self.pings = 0

    def beat(self, counter: int) -> bool:
        if self.interval_s is None:
            return False
        now = self._clock()
        moved = self._last_value is None or counter != self._last_value
        if not moved or now - self._last_ping < self.interval_s:
            return False
        self._last_value = counter
        self._last_ping = now
        if self.notifier.watchdog():
            self.pings += 1
            return True
        return False
