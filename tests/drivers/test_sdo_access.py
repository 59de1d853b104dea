"""SDO access while the cycle runs (Drivers.sdo_client + the service's sdo verb): the transfer waits in its own
thread, the cycle keeps sending its SYNC every cycle; refusals by state and bad payloads touch no node."""

from __future__ import annotations

import json
import threading

import pytest

from ductpaint.service import sdo_verb


def _answer_while_cycling(rig, state, payload):
    box = {}
    done = threading.Event()

    def work():
        box["r"] = sdo_verb.answer(rig.drv, state, json.dumps(payload).encode())
        done.set()

    syncs = rig.drv._syncs
    th = threading.Thread(target=work)
    th.start()
    cycles = 0
    while not done.is_set():  # lock-step: each cycle the sim answers what reached it, the read hands it over
        rig.cycle()
        cycles += 1
    th.join()
    assert rig.drv._syncs - syncs == cycles  # one SYNC in every cycle the transfer took
    return box["r"]


def test_read_and_write_while_the_cycle_runs(rig):
    ok, error, extra = _answer_while_cycling(rig, "idle", {"op": "read", "node": 2, "index": 0x1018, "sub": 1,
                                                           "type": "u32"})
    assert (ok, error, extra["sdo"]["value"]) == (True, None, 0xDC7)
    ok, error, _ = _answer_while_cycling(rig, "stopped", {"op": "write", "node": 2, "index": 0x6065,
                                                          "type": "u32", "value": 1234})
    assert ok and error is None and rig.sim.drive(2).value(0x6065) == 1234
    ok, error, extra = _answer_while_cycling(rig, "idle", {"op": "read", "node": 2, "index": 0x2000})
    assert not ok and error == "reading node 2 0x2000:00: SDO abort 0x06020000: Object does not exist"
    assert extra["sdo"]["abort_code"] == 0x06020000
    assert "bad_frame" not in rig.kinds()  # every SDO answer went to the transfer that asked for it


@pytest.mark.parametrize(("state", "payload", "message"), [
    ("running", {"op": "write", "node": 2, "index": 0x6065, "type": "u32", "value": 1},
     "sdo refused while the job is running"),
    ("ready", {"op": "read", "node": 2, "index": 0x6041}, "sdo refused while the job is ready"),
    ("idle", {"op": "erase", "node": 2, "index": 0x6041}, "'op' must be \"read\" or \"write\""),
    ("idle", {"op": "read", "node": 200, "index": 0x6041}, "'node' must be an integer 1..127"),
    ("idle", {"op": "read", "node": 2, "index": 0x6041, "extra": 1}, "unknown key 'extra'"),
    ("idle", {"op": "write", "node": 2, "index": 0x6065, "value": 1}, "a write needs 'type' and 'value'"),
    ("idle", {"op": "write", "node": 2, "index": 0x6065, "type": "u8", "value": 300}, "outside 0..255"),
    ("idle", {"op": "read", "node": 12, "index": 0x6041}, "node 12 is not in the cell"),
])
def test_refusals_send_nothing(rig, state, payload, message):
    tx = rig.drv.counters["frames_tx"]
    ok, error, _ = sdo_verb.answer(rig.drv, state, json.dumps(payload).encode())
    assert not ok and message in error and "\n" not in error
    assert rig.drv.counters["frames_tx"] == tx and rig.sim.drive(2).value(0x6065) != 1


def test_a_faulted_drive_error_code_in_words_then_that_axis_alone_reset(rig):
    rig.enable()
    rig.sim.fault(5, 0x2310)
    rig.until(lambda fb: fb.axis_states[4] == "fault", 20)
    ok, _, extra = _answer_while_cycling(rig, "fault", {"op": "read", "node": 5, "index": 0x603F})
    assert ok and extra["sdo"]["value"] == 0x2310
    assert extra["sdo"]["meaning"] == "continuous over-current (class Current)"
    assert extra["sdo"]["last_emcy"].startswith("EMCY 0x2310 continuous over-current")
    held = rig.fb.positions.copy()
    # the job's per-axis reset: fault reset and enable of j5 in the same cycle; the enable must not cancel it
    rig.drv.fault_reset(["j5"])
    rig.drv.enable(["j5"])
    states = []
    fb = rig.until(lambda fb: (states.append(fb.axis_states), fb.enabled)[1], 20)
    assert all(s[i] == "operation_enabled" for s in states for i in range(10) if i != 4)  # never touched
    assert not fb.faulted and abs(fb.positions - held).max() < 1e-5  # no jump
    assert "emcy_reset" in rig.kinds(5)
