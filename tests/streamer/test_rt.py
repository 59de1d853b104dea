"""The control thread's real-time settings: what is granted is reported, what is refused says why and how to
get it, and the CPU idle-latency request is held exactly while the settings stand."""

from __future__ import annotations

import os
import struct
import threading

import pytest

from ductpaint.streamer import rt

DEVICE = rt.CPU_LATENCY_DEVICE


def _in_thread(fn):
    out = {}

    def run():
        out["value"] = fn()

    th = threading.Thread(target=run)
    th.start()
    th.join()
    return out["value"]


def test_latency_request_is_written_and_held_until_undo(tmp_path):
    dev = tmp_path / "cpu_dma_latency"
    dev.write_bytes(b"")

    def job():
        rep = rt.make_realtime(latency_device=str(dev))
        held = rt._latency_fd is not None
        written = dev.read_bytes()
        rt.undo_realtime()
        return rep, held, written, rt._latency_fd

    rep, held, written, after = _in_thread(job)
    assert "CPU idle latency 0" in rep.granted, rep.line()
    assert held and written == struct.pack("=i", 0)  # a binary s32: 0 µs
    assert after is None  # closed by undo: the kernel drops the request with the file


def test_latency_refused_says_why_and_how_and_the_rest_is_unchanged(tmp_path):
    missing = tmp_path / "no" / "cpu_dma_latency"
    plain = _in_thread(lambda: (rt.make_realtime(cpu_latency=False), rt.undo_realtime())[0])
    rep = _in_thread(lambda: (rt.make_realtime(latency_device=str(missing)), rt.undo_realtime())[0])
    assert not [g for g in rep.granted if "latency" in g]
    line = rep.line()
    assert "not granted" in line and "CPU idle latency 0 (No such file or directory" in line
    assert "90-ductpaint-cpu-latency.rules" in line  # how to get it
    assert [g.split(" ")[0] for g in rep.granted] == [g.split(" ")[0] for g in plain.granted]  # the others
    assert rt._latency_fd is None


def test_two_threads_share_one_request(tmp_path):
    dev = tmp_path / "cpu_dma_latency"
    dev.write_bytes(b"")
    first_in, second_done = threading.Event(), threading.Event()
    seen = {}

    def first():
        rt.make_realtime(latency_device=str(dev))
        first_in.set()
        second_done.wait(10)
        seen["held_after_second_undo"] = rt._latency_fd is not None
        rt.undo_realtime()

    def second():
        first_in.wait(10)
        seen["second"] = rt.make_realtime(latency_device=str(dev))
        rt.undo_realtime()
        second_done.set()

    threads = [threading.Thread(target=first), threading.Thread(target=second)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(20)
    assert "CPU idle latency 0" in seen["second"].granted
    assert seen["held_after_second_undo"]  # the first thread's request still stands
    assert rt._latency_fd is None


@pytest.mark.skipif(not (os.path.exists(DEVICE) and os.access(DEVICE, os.R_OK | os.W_OK)),
                    reason=f"no read/write access to {DEVICE} here")
def test_the_kernel_takes_the_request():
    def current() -> int:
        with open(DEVICE, "rb") as f:
            return struct.unpack("=i", f.read(4))[0]

    before = current()

    def job():
        rep = rt.make_realtime()
        during = current()
        rt.undo_realtime()
        return rep, during

    rep, during = _in_thread(job)
    assert "CPU idle latency 0" in rep.granted
    assert during == 0
    assert current() == before


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="one CPU: nothing to move")
def test_the_control_cpu_is_left_to_the_control_thread(tmp_path):
    """Every other thread of the process is moved off the control thread's CPU while it runs, and gets its
    CPUs back after; a second control thread never moves the first."""
    dev = tmp_path / "cpu_dma_latency"
    dev.write_bytes(b"")
    cpus = os.sched_getaffinity(0)
    stop = threading.Event()
    bystander = threading.Thread(target=stop.wait, args=(30,))
    bystander.start()
    first_in, second_done, first_done = threading.Event(), threading.Event(), threading.Event()
    seen = {}

    def first():
        seen["first"] = rt.make_realtime(cpu=max(cpus), latency_device=str(dev))
        seen["first_cpus"] = os.sched_getaffinity(0)
        seen["bystander_during"] = os.sched_getaffinity(bystander.native_id)
        seen["main_during"] = os.sched_getaffinity(threading.main_thread().native_id)
        first_in.set()
        second_done.wait(10)
        seen["first_after_second"] = os.sched_getaffinity(0)
        rt.undo_realtime()
        first_done.set()

    def second():
        first_in.wait(10)
        rt.make_realtime(cpu=min(cpus), latency_device=str(dev))
        rt.undo_realtime()
        second_done.set()

    threads = [threading.Thread(target=first), threading.Thread(target=second)]
    try:
        for th in threads:
            th.start()
        for th in threads:
            th.join(20)
        after = os.sched_getaffinity(bystander.native_id)
    finally:
        stop.set()
        bystander.join(5)
    control = max(cpus)
    assert seen["first_cpus"] == {control}
    assert "other threads moved off it" in seen["first"].line()
    assert control not in seen["bystander_during"] and control not in seen["main_during"]
    assert seen["first_after_second"] == {control}  # the second control thread left the first alone
    assert after == cpus  # given back
    assert os.sched_getaffinity(0) == cpus
