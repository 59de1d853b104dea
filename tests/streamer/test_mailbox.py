"""The hand-over between the cycle and the I/O thread: never waiting on the cycle's side, nothing lost."""

from __future__ import annotations

import threading

import numpy as np

from ductpaint.service.runner import IoThread
from ductpaint.streamer.cycle import snapshot_dict
from ductpaint.streamer.job import Job
from ductpaint.streamer.mailbox import Mailbox, Outbox


def test_doorbell_wakes_the_reader_once_per_ring():
    box = Outbox()
    assert not box.wait(0.01)  # nothing rung: the timeout
    box.ring()
    box.ring()  # one ring pending at most: the second adds nothing
    assert box.wait(1.0)
    assert not box.wait(0.01)
    box.ring()  # after the reader took the last one, a new ring wakes it again
    assert box.wait(1.0)


def test_posts_before_a_ring_are_there_when_the_reader_wakes():
    box = Outbox()
    got, done = [], threading.Event()

    def reader():
        while len(got) < 1000:
            box.wait(1.0)
            got.extend(box.drain())
        done.set()

    th = threading.Thread(target=reader)
    th.start()
    for i in range(1000):
        box.post(i)
        box.ring()
    assert done.wait(10)
    th.join(5)
    assert got == list(range(1000))  # in order, none lost, none twice


def test_the_io_thread_publishes_what_the_cycle_hands_over(cell):
    """The cycle hands over a raw sample; the I/O thread makes the …/state dict of it."""
    job = Job(cell)
    job.q_cmd = np.arange(len(cell.joints), dtype=float)
    sample = (job.sample(), (7, 1, 0.00012346, 0.00002))
    mailbox, outbox = Mailbox(), Outbox()
    io = IoThread(outbox, mailbox)
    try:
        mailbox.put(sample)
        outbox.ring()
        for _ in range(200):
            if io.last_state is not None:
                break
            outbox.wait(0.01)
    finally:
        io.close()
    state = io.last_state
    assert state == snapshot_dict(sample)
    assert state["state"] == "idle" and state["q_cmd"] == list(range(len(cell.joints)))
    assert state["cycle"] == {"cycles": 7, "overruns": 1, "compute_ms": 0.1235, "lateness_ms": 0.02}
    assert state == {**job.snapshot(), "cycle": state["cycle"]}  # the status reply's dict, the same
