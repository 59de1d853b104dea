"""The drivers' candump log of a boot and a few cycles: every line a valid frame, as many as the drivers
counted. During boot canopen's listener thread records received frames while the caller's thread records
the sent ones (SDO, NMT): both write the same file."""

from __future__ import annotations

import re

import can
import numpy as np
import pytest

from ductpaint.service.sim_rig import boot_sim
from tests.streamer.conftest import check_log, decode_log

_LINE = re.compile(r"^\(\d+\.\d+\) \S+ [0-9A-F]{3}#[0-9A-F]{0,16} [RT]$")
CYCLES = 50


@pytest.mark.parametrize("attempt", range(2))
def test_can_log_of_boot_and_cycles_parses_and_counts(cell, tmp_path, attempt):
    log = tmp_path / "can.log"
    rig = boot_sim(cell, can_log=log)
    try:
        drv, sim = rig.drivers, rig.sim
        q = None
        for k in range(CYCLES):
            t = k * rig.cell.period_s
            fb = drv.read(t)
            q = fb.positions if q is None else q
            drv.write(q, False, 0.0)
            drv.sync(t)
            sim.step(t)
    finally:
        rig.close()
    counters = dict(drv.counters)  # after close: its NMT pre-operational is logged and counted too
    text = log.read_text(encoding="ascii")  # garbage bytes would not even decode
    lines = text.splitlines()
    bad = [(i + 1, ln) for i, ln in enumerate(lines) if not _LINE.match(ln)]
    assert not bad, f"{len(bad)} damaged lines of {len(lines)}, first: {bad[:3]}"
    with can.CanutilsLogReader(str(log)) as reader:
        msgs = list(reader)
    assert len(msgs) == len(lines) == counters["frames_rx"] + counters["frames_tx"]
    assert sum(not m.is_rx for m in msgs) == counters["frames_tx"]
    assert sum(m.is_rx for m in msgs) == counters["frames_rx"]
    ids = [m.arbitration_id for m in msgs]
    assert ids.count(0x080) == CYCLES  # every SYNC of the cycles
    last_tx = [m for m in msgs if not m.is_rx][-1]
    assert (last_tx.arbitration_id, bytes(last_tx.data)) == (0x000, b"\x80\x00")  # close: every node pre-op
    assert any(0x600 <= i <= 0x67F for i in ids) and any(0x580 <= i <= 0x5FF for i in ids)  # boot's SDO
    assert np.all(np.diff([m.timestamp for m in msgs]) > -1.0)  # times in order (threads may swap by µs)


def test_a_damaged_line_in_a_log_fails_the_decoding_naming_line_and_content(cell, tmp_path):
    """The decoder of the streamer tests tolerates nothing: two writers' bytes interleaved on line 3."""
    log = tmp_path / "damaged.log"
    with can.CanutilsLogWriter(str(log)) as w:
        for cid in (0x080, 0x201, 0x080):
            w.on_message_received(can.Message(arbitration_id=cid, data=b"\x01\x02", is_extended_id=False,
                                              channel="vcan0"))
    assert check_log(log) == 3
    lines = log.read_bytes().splitlines()
    lines.insert(2, lines[1][:20] + lines[2])  # "(0.000000) vcan0 201(0.000000) vcan0 080#0102 R"
    log.write_bytes(b"\n".join(lines) + b"\n")
    with pytest.raises(pytest.fail.Exception, match=r"line 3 of 4 is not a candump line: b'\(") as failed:
        decode_log(log, cell)
    assert repr(lines[2]) in str(failed.value)
