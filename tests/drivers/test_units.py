"""Pure parts of the drivers: scaling, CiA 402 state machine, bus-load model, device files, the bus."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import canopen
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ductpaint.drivers import DriveFault, bus_load, frame_bits, open_bus
from ductpaint.drivers import cia402 as c4
from ductpaint.drivers.busload import DRIVE_EDS, GUN_EDS, share_pairs
from ductpaint.drivers.errors import emcy_text
from ductpaint.drivers.scaling import Scaling

DATA = Path(__file__).resolve().parents[1] / "data" / "eds"
CIA402_SLAVE, PRBT = DATA / "cia402_slave.eds", DATA / "prbt_0_1.dcf"

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


# --- scaling ------------------------------------------------------------------------------------------------


@given(
    counts=st.floats(1.0, 1e7),
    sign=st.sampled_from([-1, 1]),
    offset=st.integers(-(10**6), 10**6),
    x=st.floats(-100.0, 100.0),
)
def test_scaling_round_trips_within_one_count(counts, sign, offset, x):
    s = Scaling("j", counts, sign, offset)
    c = None
    try:
        c = s.to_counts(x)
    except DriveFault as exc:
        assert "outside INTEGER32" in str(exc)
        return
    assert abs(s.to_si(c) - x) <= 0.5 / counts + 1e-12 * abs(x)
    assert (c - offset) * sign >= 0 if x > 0.5 / counts else True


def test_scaling_sign_swaps_the_limits_and_rejects_nan():
    s = Scaling("j4", 1000.0, -1, 50)
    assert s.to_counts(0.25) == -200
    assert s.limits_to_counts(-1.0, 2.0) == (-1950, 1050)
    assert s.distance_to_counts(0.0011) == 2  # rounded up: a window never shrinks
    with pytest.raises(DriveFault, match="joint j4: position nan is not a number"):
        s.to_counts(float("nan"))
    with pytest.raises(DriveFault, match="outside INTEGER32"):
        Scaling("j1", 1e9, 1, 0).to_counts(3.0)


# --- CiA 402 ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("sw", "state"),
    [
        (0x0000, c4.NOT_READY),
        (0x0250, c4.SWITCH_ON_DISABLED),
        (0x0231, c4.READY),
        (0x0233, c4.SWITCHED_ON),
        (0x0237, c4.OPERATION_ENABLED),
        (0x1637, c4.OPERATION_ENABLED),
        (0x0217, c4.QUICK_STOP_ACTIVE),
        (0x021F, c4.FAULT_REACTION),
        (0x0218, c4.FAULT),
        (0x2238, c4.FAULT),
    ],
)
def test_statusword_decoding(sw, state):
    assert c4.decode_state(sw) == state


def test_enable_takes_one_transition_per_cycle_and_fault_reset_makes_an_edge():
    ax = c4.Axis(mode=c4.MODE_CSP)
    assert ax.update(None) == c4.CW_DISABLE_VOLTAGE  # nothing heard yet: ask nothing
    ax.ask(c4.ENABLE)
    assert [ax.update(sw) for sw in (0x0250, 0x0231, 0x0233, 0x0237)] == [0x06, 0x07, 0x0F, 0x0F]
    assert ax.enabled
    ip = c4.Axis(mode=c4.MODE_IP)
    ip.ask(c4.ENABLE)
    assert ip.update(0x0233) == 0x1F  # interpolation active bit
    ax.ask(c4.QUICK_STOP)
    assert ax.update(0x0237) == c4.CW_QUICK_STOP
    assert ax.update(0x0217) == c4.CW_QUICK_STOP
    assert ax.update(0x0250) == c4.CW_DISABLE_VOLTAGE and ax.request == c4.DISABLE
    ax.ask(c4.FAULT_RESET)
    assert [ax.update(0x0218), ax.update(0x0218)] == [0x00, 0x80]
    assert ax.update(0x0250) == 0x00 and ax.request == c4.DISABLE


# --- bus load -----------------------------------------------------------------------------------------------


def test_frame_bits_with_stuffing():
    assert frame_bits(8) == 135 and frame_bits(0) == 55 and frame_bits(6) == 115 and frame_bits(1) == 65
    with pytest.raises(ValueError):
        frame_bits(9)


def test_reference_cell_load_at_4_and_2_ms(cell):
    at4 = bus_load(cell)
    assert at4.bits_per_cycle == 10 * 115 + 10 * 115 + 85 + 55 + 32  # + 12 heartbeats per 100 ms, averaged
    assert at4.load == pytest.approx(0.618) and at4.ok
    at2 = bus_load(cell, period_s=0.002)
    assert at2.load > 1.0 and not at2.ok
    with pytest.raises(
        DriveFault, match=r"bus load 122.8% exceeds the budget 70% .*enable bus.frame_sharing"
    ):
        at2.check()
    shared = bus_load(cell, sharing=True, period_s=0.002)
    assert shared.pairs == (("j1", "j2"), ("j3", "j4"), ("j5", "j6"), ("j7", "j8"), ("j9", "j10"))
    assert shared.bits_per_cycle == 5 * 135 + 10 * 115 + 85 + 55 + 16
    assert not shared.ok  # the TPDOs cannot be shared: 2 ms needs CAN FD or fewer feedback frames


def test_only_drives_that_allow_dummy_mapping_share(cell):
    joints = list(cell.joints)
    joints[1] = dataclasses.replace(joints[1], eds=CIA402_SLAVE)  # Dummy0007 = 0
    joints[4] = dataclasses.replace(joints[4], eds=PRBT)  # Dummy0007 = 1
    mixed = dataclasses.replace(cell, joints=tuple(joints))
    assert share_pairs(mixed) == ((0, 2), (3, 4), (5, 6), (7, 8))
    load = bus_load(mixed, sharing=True)
    assert "j10" in load.notes[0] and "j2" in load.notes[0]


def test_check_prints_the_bus_load_and_refuses_a_config_above_the_budget(cell_yaml_text, tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [ROOT, os.environ.get("PYTHONPATH")])))
    ok = subprocess.run(
        [sys.executable, "-m", "ductpaint.cli", "check", "--cell", f"{ROOT}/config/cell.yaml"],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
        cwd=ROOT,
    )
    assert ok.returncode == 0 and "bus load 61.8%" in ok.stdout and "2472 worst-case" in ok.stdout
    js = subprocess.run(
        [sys.executable, "-m", "ductpaint.cli", "check", "--cell", f"{ROOT}/config/cell.yaml", "--json"],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
        cwd=ROOT,
    )
    assert json.loads(js.stdout)["cell"]["bus_load"]["bits_per_cycle"] == 2472
    fast = tmp_path / "cell.yaml"
    fast.write_text(cell_yaml_text.replace("period_s: 0.004", "period_s: 0.002"))
    r = subprocess.run(
        [sys.executable, "-m", "ductpaint.cli", "check", "--cell", str(fast)],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
        cwd=ROOT,
    )
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and "bus load 122.8% exceeds the budget 70%" in r.stderr
    assert str(fast) in r.stderr


# --- device files, EMCY, bus --------------------------------------------------------------------------------


@pytest.mark.parametrize("path", [DRIVE_EDS, GUN_EDS, CIA402_SLAVE, PRBT], ids=lambda p: p.name)
def test_device_files_parse(path):
    od = canopen.import_od(str(path), 5)
    assert 0x1017 in od and 0x1400 in od


def test_our_drive_file_offers_what_the_master_configures():
    od = canopen.import_od(str(DRIVE_EDS), 3)
    for index in (0x6007, 0x605A, 0x6065, 0x607D, 0x60C1, 0x60C2, 0x1016, 0x6502):
        assert index in od
    assert od[0x6502].default & 0x80  # CSP
    assert "Dummy0007" in od
    assert od[0x1400][1].default == 0x203 and od[0x1800][1].default == 0x183
    gun = canopen.import_od(str(GUN_EDS), 11)
    assert gun[0x6200][1].pdo_mappable and gun[0x6411][1].pdo_mappable and 0x6207 in gun


def test_emcy_text_names_code_class_and_register():
    assert emcy_text(0x8130, 0x11) == (
        "EMCY 0x8130 life guard error or heartbeat error (class Monitoring), "
        "error register 0x11 (generic, communication)"
    )
    assert emcy_text(0x5432, 0x80).startswith(
        "EMCY 0x5432 (class Device Hardware), error register 0x80 (manufacturer)"
    )


def test_open_bus_errors_name_the_bus(cell, vcell):
    bad = dataclasses.replace(cell.bus, interface="no-such-interface")
    with pytest.raises(DriveFault, match=r"bus no-such-interface/can0: cannot open"):
        open_bus(bad)
    missing = dataclasses.replace(cell.bus, channel="can-that-is-not-there")
    with pytest.raises(DriveFault, match=r"bus socketcan/can-that-is-not-there: cannot open: .*is the interface "
                                         r"up\? \(ip link set can-that-is-not-there up type can bitrate 1000000"):
        open_bus(missing)
    v = vcell(cell)
    bus = open_bus(v.bus, receive_own_messages=True)
    try:
        assert bus.channel_info.startswith("Virtual bus")
    finally:
        bus.shutdown()


def test_the_simulator_runs_as_a_program(cell_yaml_text, tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [ROOT, os.environ.get("PYTHONPATH")])))
    cfg = tmp_path / "cell.yaml"
    cfg.write_text(cell_yaml_text.replace("interface: socketcan", "interface: virtual"))
    r = subprocess.run([sys.executable, "-m", "ductpaint.drivers.sim", "--cell", str(cfg), "--seconds", "0.3"],
                       capture_output=True, text=True, env=env, timeout=60, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("simulating 10 drives and gun node 11 on virtual/can0")
    bad = subprocess.run([sys.executable, "-m", "ductpaint.drivers.sim", "--cell", str(tmp_path / "missing.yaml")],
                         capture_output=True, text=True, env=env, timeout=60, cwd=ROOT)
    assert bad.returncode == 2 and "missing.yaml: cannot read" in bad.stderr and bad.stdout == ""


def test_the_shipped_device_files_are_what_the_generator_makes():
    """drivers/eds/*.eds come from drivers/eds/generate.py; a hand edit of one without the other shows here."""
    from ductpaint.drivers.eds.generate import drive_od, gun_od

    for made, path in ((drive_od(), DRIVE_EDS), (gun_od(), GUN_EDS)):
        shipped = canopen.import_od(str(path), 0x21)
        assert sorted(i for i in made if i > 7) == sorted(i for i in shipped if i > 7)
        for index in (i for i in made if i > 7):
            a, b = made[index], shipped[index]
            subs_a = [a] if isinstance(a, canopen.objectdictionary.ODVariable) else [a[k] for k in a]
            subs_b = [b] if isinstance(b, canopen.objectdictionary.ODVariable) else [b[k] for k in b]
            assert [(v.subindex, v.data_type, v.access_type, bool(v.pdo_mappable)) for v in subs_a] == \
                   [(v.subindex, v.data_type, v.access_type, bool(v.pdo_mappable)) for v in subs_b], hex(index)
        assert ("Dummy0007" in made) == ("Dummy0007" in shipped)
