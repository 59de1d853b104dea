"""cell.yaml's homing and jog keys: the values the drives get, and every refusal in one line naming the key."""

from __future__ import annotations

import copy

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from ductpaint.cell import ConfigError, parse_cell
from ductpaint.service.homing import homing_objects

HOMING = {"method": 17, "speed_search": 0.05, "speed_zero": 0.005, "acceleration": 0.5, "offset": -0.002}


@pytest.fixture(scope="module")
def base(cell_yaml_text):
    data = yaml.safe_load(cell_yaml_text)
    for j in data["joints"]:
        j.pop("absolute", None)
    return data


def _cell(data):
    return parse_cell(data, "cell.yaml")


def test_homing_block_gives_the_drive_its_objects_in_counts(base):
    d = copy.deepcopy(base)
    d["joints"][1]["homing"] = dict(HOMING, timeout_s=20)
    d["joints"][1]["offset_counts"] = 1000
    c = _cell(d)
    j2 = c.joint("j2")
    assert not j2.absolute and j2.homing.timeout_s == 20 and c.homing_order == ("j2",)
    j1 = c.joint("j1")
    assert not j1.absolute and j1.homing is None  # neither: undeclared (the cell loads; no job starts)
    assert homing_objects(c, "j2") == [(0x6098, 0, "i8", 17), (0x6099, 1, "u32", 50_000), (0x6099, 2, "u32", 5000),
                                       (0x609A, 0, "u32", 500_000), (0x607C, 0, "i32", -2000 + 1000),
                                       (0x6060, 0, "i8", 6)]


def test_default_order_is_boom_stages_first_and_cell_yaml_can_state_it(base):
    d = copy.deepcopy(base)
    for i in (9, 0, 2):
        d["joints"][i]["homing"] = dict(HOMING)
    assert _cell(d).homing_order == ("j1", "j3", "j10")
    d["homing_order"] = ["j3", "j10", "j1"]
    assert _cell(d).homing_order == ("j3", "j10", "j1")


@pytest.mark.parametrize(("mutate", "message"), [
    (lambda d: d["joints"][0].update(homing=dict(HOMING, method=36)),
     "cell.yaml: joints[0].homing.method: must be a CiA 402 homing method 1..35 or 37 (0x6098), got 36"),
    (lambda d: d["joints"][0].update(homing=dict(HOMING, speed_search=0.5)),
     "cell.yaml: joints[0].homing.speed_search: must be <= 0.3"),
    (lambda d: d["joints"][0].update(homing=dict(HOMING, speed_zero=0)), "joints[0].homing.speed_zero: must be > 0"),
    (lambda d: d["joints"][0].update(homing={k: v for k, v in HOMING.items() if k != "offset"}),
     "joints[0].homing.offset: missing key"),
    (lambda d: d["joints"][0].update(homing=dict(HOMING, speed=1)), "joints[0].homing.speed: unknown key"),
    (lambda d: d["joints"][0].update(homing=dict(HOMING), absolute=True),
     "joints[0].absolute: a joint has either homing (an incremental encoder) or absolute: true, not both"),
    (lambda d: d["joints"][0].update(absolute=False), "joints[0].absolute: false needs a homing block"),
    (lambda d: d["joints"][3].update(jog={"max_velocity": 2.0}), "joints[3].jog.max_velocity: must be <= 1.2"),
    (lambda d: d["joints"][3].update(jog={"speed": 0.1}), "joints[3].jog.speed: unknown key"),
    (lambda d: (d["joints"][0].update(homing=dict(HOMING)), d.update(homing_order=["j1", "j4"])),
     "cell.yaml: homing_order: 'j4' has no homing block (joints with homing: j1)"),
    (lambda d: (d["joints"][0].update(homing=dict(HOMING)), d.update(homing_order=[])),
     "cell.yaml: homing_order: does not name j1 (every joint with homing, once)"),
    (lambda d: (d["joints"][0].update(homing=dict(HOMING)), d.update(homing_order=["j1", "j1"])),
     "cell.yaml: homing_order: 'j1' named twice"),
])
def test_bad_homing_and_jog_keys_are_refused_in_one_line(base, mutate, message):
    d = copy.deepcopy(base)
    mutate(d)
    with pytest.raises(ConfigError) as exc:
        _cell(d)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_the_cli_refuses_a_bad_homing_block_with_exit_2(tmp_path, base, capsys):
    from ductpaint.cli import main

    d = copy.deepcopy(base)
    d["joints"][2]["homing"] = dict(HOMING, method="switch")
    f = tmp_path / "cell.yaml"
    f.write_text(yaml.safe_dump(d))
    assert main(["check", "--cell", str(f)]) == 2
    err = capsys.readouterr().err
    assert "joints[2].homing.method" in err and err.count("\n") == 1 and "Traceback" not in err


@settings(max_examples=60, deadline=None)
@given(v=st.floats(-10, 10, allow_nan=False), method=st.integers(-200, 200))
def test_homing_values_are_accepted_exactly_within_their_ranges(base, v, method):
    d = copy.deepcopy(base)
    d["joints"][0]["homing"] = dict(HOMING, speed_search=v, method=method)
    ok = 0 < v <= 0.3 and (1 <= method <= 35 or method == 37)
    try:
        c = _cell(d)
    except ConfigError as exc:
        assert not ok and "\n" not in str(exc)
    else:
        assert ok and c.joint("j1").homing.speed_search == v
