"""``ductpaint bus scan`` as a user runs it: exit 0 / 1 / 2, one JSON object, one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from ductpaint.cli import main

CELL_YAML = Path(__file__).resolve().parents[1] / "config" / "cell.yaml"


def _cell(tmp_path, change=None) -> str:
    data = yaml.safe_load(CELL_YAML.read_text())
    if change:
        change(data)
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_scan_of_the_simulated_cell_matches(tmp_path, capsys):
    def expect(data):
        data["joints"][0]["identity"] = {"vendor_id": 0xDC7, "product_code": 0x402, "revision_min": 0x10000}
    rc = main(["bus", "scan", "--cell", _cell(tmp_path, expect), "--sim", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["ok"] is True and out["unknown_nodes"] == []
    assert [n["name"] for n in out["nodes"]] == [f"j{i}" for i in range(1, 11)] + ["gun"]
    assert out["nodes"][0]["identity"]["vendor_id"] == 0xDC7


def test_an_identity_mismatch_exits_1_and_says_why(tmp_path, capsys):
    def expect(data):
        data["joints"][4]["identity"] = {"product_code": 0x1234}
    rc = main(["bus", "scan", "--cell", _cell(tmp_path, expect), "--sim"])
    out = capsys.readouterr().out
    assert rc == 1
    line = next(x for x in out.splitlines() if x.startswith("node   5"))
    assert "MISMATCH: product code 0x00000402, cell.yaml expects 0x00001234" in line
    assert out.splitlines()[-1] == "1 of 11 configured nodes do not match"


@pytest.mark.parametrize(("identity", "message"), [
    ({"vendor": 1}, "joints[1].identity.vendor: unknown key (did you mean 'vendor_id'?)"),
    ({"vendor_id": -1}, "joints[1].identity.vendor_id: must be in [0, 4294967295], got -1"),
    ({"revision_min": "1.2"}, "joints[1].identity.revision_min: expected an integer"),
    ("yes", "joints[1].identity"),
])
def test_bad_identity_keys_are_refused_before_the_bus(tmp_path, capsys, identity, message):
    def bad(data):
        data["joints"][1]["identity"] = identity
    rc = main(["bus", "scan", "--cell", _cell(tmp_path, bad), "--sim"])
    captured = capsys.readouterr()
    assert rc == 2 and captured.out == ""
    assert captured.err.count("\n") == 1 and message in captured.err and "Traceback" not in captured.err
