"""The drivers' candump log reads like a sniffer's: every frame in causal order, so an SDO reply never comes
before the request that caused it, and the timestamps never go backwards."""

from __future__ import annotations

import can
import numpy as np

from ductpaint.service.sim_rig import boot_sim


def test_no_sdo_reply_precedes_its_request_over_a_whole_boot_and_job_log(cell, tmp_path):
    log = tmp_path / "can.log"
    rig = boot_sim(cell, can_log=log)
    try:
        for k in range(50):  # some cycles after the boot
            rig.drivers.read(k * cell.period_s)
            rig.drivers.write(rig.drivers.read(k * cell.period_s).positions, False, 0.0)
            rig.drivers.sync(k * cell.period_s)
            rig.sim.step(k * cell.period_s)
    finally:
        rig.close()
    check_causal(list(can.CanutilsLogReader(str(log))))


def check_causal(msgs: list[can.Message]) -> None:
    assert len(msgs) > 200
    requests: dict[int, int] = {}
    replies: dict[int, int] = {}
    for n, m in enumerate(msgs):
        cob = m.arbitration_id
        if 0x600 < cob < 0x680:
            requests[cob - 0x600] = requests.get(cob - 0x600, 0) + 1
        elif 0x580 < cob < 0x600:
            node = cob - 0x580
            replies[node] = replies.get(node, 0) + 1
            assert replies[node] <= requests.get(node, 0), f"line {n + 1}: node {node}'s SDO reply before its request"
    assert sum(replies.values()) > 20 and replies.keys() == requests.keys()
    stamps = [m.timestamp for m in msgs]
    assert np.all(np.diff(stamps) >= 0), "timestamps go backwards"

