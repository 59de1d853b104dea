"""``ductpaint sdo`` through a live service (its ``sdo`` verb): operator identity only, outside the cycle."""

from __future__ import annotations

import json

from ductpaint.cli import main


def test_sdo_through_the_live_service(cell_dir, start_service, capsys):
    start_service(cell_dir)
    base = ["--cell", str(cell_dir.cell_file), "--json"]
    op = ["--credentials", str(cell_dir.cred["operator"])]
    assert main(["sdo", "read", "3", "0x1018:2", *base, *op]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["via"] == "service" and out["value"] == 0x402  # our drive's product code
    assert main(["sdo", "write", "3", "0x6065", "4000", *base, *op]) == 0
    capsys.readouterr()
    assert main(["sdo", "read", "3", "6065", *base, *op]) == 0
    assert json.loads(capsys.readouterr().out)["value"] == 4000
    # a bus scan would put SDO requests to every node id under the service's cycle: refused
    assert main(["bus", "scan", "--cell", str(cell_dir.cell_file)]) == 2
    err = capsys.readouterr().err
    assert "bus scan: the cell's service runs at" in err and err.count("\n") == 1
    assert main(["sdo", "read", "3", "0x2000", *base, *op]) == 1
    captured = capsys.readouterr()
    assert json.loads(captured.out)["abort_code"] == 0x06020000
    assert "SDO abort 0x06020000: Object does not exist" in captured.err
    # the monitor identity may not use cmd/: no reply, nothing read or written
    assert main(["sdo", "write", "3", "0x6065", "1", *base, "--credentials", str(cell_dir.cred["monitor"])]) == 1
    capsys.readouterr()
    assert main(["sdo", "read", "3", "6065", *base, *op]) == 0
    assert json.loads(capsys.readouterr().out)["value"] == 4000


def test_sdo_is_refused_while_the_job_is_enabled(cell_dir, start_service, capsys):
    _, watch = start_service(cell_dir)
    base = ["--cell", str(cell_dir.cell_file), "--credentials", str(cell_dir.cred["operator"])]
    assert main(["cmd", "enable", *base]) == 0
    watch.wait(lambda w: w.states and w.states[-1].get("state") == "ready", 60, "ready")
    capsys.readouterr()
    assert main(["sdo", "write", "3", "0x6065", "1", *base]) == 1
    err = capsys.readouterr().err
    assert "sdo refused while the job is ready: only in idle, stopped, done, fault" in err
    assert main(["cmd", "disable", *base]) == 0
    watch.wait(lambda w: w.states and w.states[-1].get("state") in ("idle", "stopped"), 60, "disabled")
    capsys.readouterr()
    assert main(["sdo", "read", "3", "6065", *base, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["value"] != 1  # the refused write never reached the drive
