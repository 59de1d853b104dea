"""The unit and network files: systemd-analyze verify is clean; the settings the cell relies on are there."""

from __future__ import annotations

import configparser
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
UNITS = ROOT / "systemd"


def _ini(path: Path) -> configparser.ConfigParser:
    cp = configparser.ConfigParser(strict=False, interpolation=None, delimiters=("=",))
    cp.optionxform = str
    cp.read(path)
    return cp


@pytest.mark.skipif(shutil.which("systemd-analyze") is None,
                    reason="systemd-analyze not installed (Debian package: systemd)")
def test_systemd_analyze_verify_is_clean(tmp_path):
    # verify checks that ExecStart exists: point it at this interpreter, keep every other line as shipped
    text = (UNITS / "ductpaint.service").read_text()
    assert "ExecStart=/opt/ductpaint/venv/bin/ductpaint run --cell /etc/ductpaint/cell.yaml" in text
    unit = tmp_path / "ductpaint.service"
    unit.write_text(text.replace("/opt/ductpaint/venv/bin/ductpaint", sys.executable))
    p = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert p.stderr.strip() == "", p.stderr  # warnings (unknown keys, bad values) go to stderr with status 0


@pytest.mark.skipif(shutil.which("systemd-analyze") is None,
                    reason="systemd-analyze not installed (Debian package: systemd)")
def test_verify_would_catch_a_mistake(tmp_path):
    text = (UNITS / "ductpaint.service").read_text().replace("/opt/ductpaint/venv/bin/ductpaint", sys.executable)
    unit = tmp_path / "ductpaint.service"
    unit.write_text(text.replace("WatchdogSec=3s", "WatchdogSec=3s\nWatchdogSecs=3s"))
    p = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60)
    assert "WatchdogSecs" in p.stderr


def test_service_settings():
    s = _ini(UNITS / "ductpaint.service")["Service"]
    assert s["Type"] == "notify"
    assert s["WatchdogSec"] and s["Restart"] == "on-failure"
    assert s["LimitMEMLOCK"] == "infinity" and int(s["LimitRTPRIO"]) > 0
    assert "CPUSchedulingPolicy" not in s  # would make every thread real-time
    assert s["User"] == "ductpaint"
    for key, value in (("NoNewPrivileges", "yes"), ("ProtectSystem", "strict"), ("ProtectHome", "yes")):
        assert s[key] == value
    assert "/var/lib/ductpaint/runs" in s["ReadWritePaths"]
    assert "--cell /etc/ductpaint/cell.yaml" in s["ExecStart"]
    sysusers = (UNITS / "ductpaint.sysusers").read_text().split("\n")
    assert any(line.split()[:2] == ["u", "ductpaint"] for line in sysusers if line and not line.startswith("#"))


def test_can_network_and_link_files():
    net = _ini(UNITS / "80-can0.network")
    assert net["Match"]["Name"] == "can0"
    assert net["CAN"]["BitRate"] == "1000000"  # = bus.bitrate of config/cell.yaml
    assert net["CAN"]["RestartSec"]
    link = _ini(UNITS / "80-can0.link")
    assert int(link["Link"]["TransmitQueueLength"]) >= 100
    import yaml

    cell = yaml.safe_load((ROOT / "config" / "cell.yaml").read_text())
    assert cell["bus"]["bitrate"] == int(net["CAN"]["BitRate"]) and cell["bus"]["channel"] == "can0"


def test_cpu_latency_device_reaches_the_service():
    """The control thread asks for CPU idle latency 0 (streamer/rt.py): the unit binds the device into its
    private /dev and allows it, and the udev rule gives the service's group write access."""
    s = _ini(UNITS / "ductpaint.service")["Service"]
    assert s["PrivateDevices"] == "yes"  # still: only this one device is added
    assert s["BindPaths"] == "-/dev/cpu_dma_latency"  # "-": a kernel without it does not fail the start
    assert s["DeviceAllow"] == "/dev/cpu_dma_latency rw"
    rule = [line for line in (UNITS / "90-ductpaint-cpu-latency.rules").read_text().splitlines()
            if line and not line.startswith("#")]
    assert rule == ['KERNEL=="cpu_dma_latency", GROUP="ductpaint", MODE="0660"']
    from ductpaint.streamer.rt import CPU_LATENCY_DEVICE

    assert CPU_LATENCY_DEVICE == "/dev/cpu_dma_latency"
