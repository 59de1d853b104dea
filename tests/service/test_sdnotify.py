"""sd_notify against a real datagram socket: path and abstract addresses, watchdog only on progress."""

from __future__ import annotations

import os
import socket

import pytest

from ductpaint.service.sdnotify import Notifier, Watchdog, watchdog_interval_s


def _receiver(addr: str) -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind("\0" + addr[1:] if addr.startswith("@") else addr)
    s.settimeout(2.0)
    return s


@pytest.fixture(params=["path", "abstract"])
def notify_socket(request, tmp_path):
    addr = str(tmp_path / "notify") if request.param == "path" else f"@ductpaint-test-{os.getpid()}-{id(tmp_path)}"
    s = _receiver(addr)
    yield addr, s
    s.close()


def test_ready_status_and_stopping_arrive_as_datagrams(notify_socket):
    addr, rx = notify_socket
    n = Notifier(addr)
    assert n.enabled
    assert n.ready("ready: idle, no plan")
    assert rx.recv(4096) == b"READY=1\nSTATUS=ready: idle, no plan"
    assert n.status("running ring 3\nof 8")  # a newline in a value would start a new assignment
    assert rx.recv(4096) == b"STATUS=running ring 3 of 8"
    assert n.stopping("stopping along the path")
    assert rx.recv(4096) == b"STOPPING=1\nSTATUS=stopping along the path"
    n.close()


def test_without_notify_socket_everything_is_a_quiet_no_op(monkeypatch):
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    n = Notifier()
    assert not n.enabled
    assert n.ready() is False and n.watchdog() is False


def test_a_socket_that_went_away_does_not_raise(tmp_path):
    addr = str(tmp_path / "gone")
    rx = _receiver(addr)
    rx.close()
    os.unlink(addr)
    assert Notifier(addr).status("x") is False


def test_watchdog_pings_only_while_the_counter_moves(notify_socket):
    addr, rx = notify_socket
    now = [0.0]
    wd = Watchdog(Notifier(addr), interval_s=1.0, clock=lambda: now[0])
    assert wd.beat(10)  # first beat
    assert rx.recv(64) == b"WATCHDOG=1"
    now[0] = 0.5
    assert not wd.beat(20)  # moved, but too soon
    now[0] = 1.2
    assert wd.beat(30)
    rx.recv(64)
    for t in (2.5, 4.0, 9.0):  # the loop hangs: the counter stays at 30, no ping however long we wait
        now[0] = t
        assert not wd.beat(30)
    rx.settimeout(0.05)
    with pytest.raises(TimeoutError):
        rx.recv(64)
    now[0] = 9.1
    assert wd.beat(31)  # progress again
    assert wd.pings == 3


def test_watchdog_interval_is_half_of_watchdog_usec_and_only_for_our_pid():
    assert watchdog_interval_s({"WATCHDOG_USEC": "3000000"}) == 1.5
    assert watchdog_interval_s({"WATCHDOG_USEC": "3000000", "WATCHDOG_PID": str(os.getpid())}) == 1.5
    assert watchdog_interval_s({"WATCHDOG_USEC": "3000000", "WATCHDOG_PID": "1"}) is None
    assert watchdog_interval_s({}) is None
    assert watchdog_interval_s({"WATCHDOG_USEC": "soon"}) is None
