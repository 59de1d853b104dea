"""``ductpaint sdo read|write`` on the simulated cell (no service: straight on the bus); bad input exits 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ductpaint.cli import main

CELL = str(Path(__file__).resolve().parents[1] / "config" / "cell.yaml")


def test_read_types_come_from_the_device_file(capsys):
    assert main(["sdo", "read", "11", "0x1008", "--cell", CELL, "--sim", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["value"] == "ductpaint spray gun" and out["type"] == "str" and out["via"] == "bus"
    assert main(["sdo", "read", "1", "1018:2", "--cell", CELL, "--sim"]) == 0
    assert capsys.readouterr().out == "node 1 0x1018:02 = 1026 (0x402) [u32]\n"


def test_an_abort_prints_code_and_meaning(capsys):
    assert main(["sdo", "write", "1", "0x6502", "1", "--cell", CELL, "--sim"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("ductpaint: sdo write: writing node 1 0x6502:00 = 01000000: SDO abort 0x0601000")
    assert err.count("\n") == 1


@pytest.mark.parametrize(("argv", "message"), [
    (["read", "0", "6041"], "sdo: node 0 is outside 1..127"),
    (["read", "x", "6041"], "sdo: node 'x' is not a number"),
    (["read", "1", "zz"], "sdo: index '0xzz' is not a number"),
    (["read", "1", "0x6041:300"], "sdo: sub-index 300 is outside 0..255"),
    (["write", "1", "0x2000", "5"], "not in the node's device file: give --type"),
    (["write", "1", "0x6060", "300"], "value for type i8 300 is outside -128..127"),
    (["write", "1", "0x6065", "1", "--type", "q"], "argument --type: invalid choice: 'q'"),
])
def test_bad_input_is_one_line_and_exit_2(capsys, argv, message):
    rc = main(["sdo", *argv, "--cell", CELL, "--sim"])
    captured = capsys.readouterr()
    assert rc == 2 and message in captured.err and captured.err.count("\n") == 1 and captured.out == ""
