"""The cell configuration: round trip, and every refusal names the file, the key path and the reason."""

from __future__ import annotations

import copy
import os
from dataclasses import FrozenInstanceError
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ductpaint.cell import ConfigError, load_cell, parse_cell, yamlread
from ductpaint.cell.yamlread import MAX_BYTES, problems_of


def _data(text: str) -> dict:
    return yaml.safe_load(text)


def _load(tmp_path: Path, data) -> object:
    p = tmp_path / "cell.yaml"
    p.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return load_cell(p)


def test_reference_cell_loads(cell):
    assert cell.name == "cell1"
    assert [j.node_id for j in cell.joints] == list(range(1, 11))
    assert [j.kind for j in cell.joints] == ["prismatic"] * 3 + ["revolute"] * 7
    assert cell.gun.node_id == 11
    assert cell.heartbeat.master_node_id == 0x7F
    assert cell.period_s == pytest.approx(0.004)
    assert cell.zenoh.prefix == "ductpaint/cell1"
    assert all(ep.startswith("tcp/127.0.0.1:") for ep in cell.zenoh.listen)


def test_config_is_immutable(cell):
    with pytest.raises(FrozenInstanceError):
        cell.period_s = 0.001  # type: ignore[misc]


def test_round_trip_through_yaml(tmp_path, cell_yaml_text):
    data = _data(cell_yaml_text)
    again = _load(tmp_path, yaml.safe_dump(data))
    assert again.joints == load_cell(tmp_path / "cell.yaml").joints
    assert again.joint_names == tuple(j["name"] for j in data["joints"])


@pytest.mark.parametrize(
    ("mutate", "key", "reason"),
    [
        (lambda d: d.update(colour="red"), "colour", "unknown key"),
        (lambda d: d.pop("gun"), "gun", "missing key"),
        (lambda d: d["joints"][2].pop("velocity_max"), "joints[2].velocity_max", "missing key"),
        (lambda d: d["joints"][4].update(jerk_max="fast"), "joints[4].jerk_max", "expected a number"),
        (lambda d: d["joints"][4].update(jerk_max=-1.0), "joints[4].jerk_max", "must be >"),
        (lambda d: d["joints"][1].update(kind="linear"), "joints[1].kind", "must be one of"),
        (lambda d: d["joints"][1].update(node_id=200), "joints[1].node_id", "must be in [1, 127]"),
        (lambda d: d["joints"][1].update(node_id=1), "joints[1]", "node_id 1 already used"),
        (lambda d: d["joints"][3].update(name="j1"), "joints[3]", "used twice"),
        (lambda d: d["joints"][0].update(position_max=-1.0), "joints[0].position_max", "greater than"),
        (lambda d: d["joints"][0].update(sign=0), "joints[0].sign", "1 or -1"),
        (lambda d: d["joints"][0].update(counts_per_unit=1e9, position_max=3.0), "joints[0].counts_per_unit",
         "INTEGER32"),
        (lambda d: d["joints"][0].update(counts_per_unit=1e10), "joints[0].counts_per_unit", "must be <= 1e+09"),
        (lambda d: d["joints"][0].update(position_max=1e308), "joints[0].position_max", "must be <= 100"),
        (lambda d: d["joints"][5].update(velocity_max=1e6), "joints[5].velocity_max", "must be <= 100"),
        (lambda d: d["joints"][0].update(jerkmax=8.0), "joints[0].jerkmax", "did you mean 'jerk_max'?"),
        (lambda d: d.update(period_s=0.02), "period_s", "must be <= 0.01"),
        (lambda d: d["gun"].update(flux_max_l_min=0.01), "gun.flux_max_l_min", "greater than"),
        (lambda d: d["bus"].update(bitrate=True), "bus.bitrate", "expected an integer"),
        (lambda d: d["bus"].update(load_budget=1.5), "bus.load_budget", "must be <= 1"),
        (lambda d: d["zenoh"].update(listen=["127.0.0.1:7447"]), "zenoh.listen", "not a Zenoh endpoint"),
        (lambda d: d["zenoh"].update(prefix="ductpaint/*"), "zenoh.prefix", "plain key expression"),
        (lambda d: d["heartbeat"].update(consumer_timeout_s=0.05), "heartbeat.consumer_timeout_s", "exceed"),
        (lambda d: d["heartbeat"].update(master_node_id=11), "heartbeat", "used by gun"),
        (lambda d: d.update(joints=[]), "joints", "non-empty list"),
    ],
)
def test_refusals_name_the_key(tmp_path, cell_yaml_text, mutate, key, reason):
    data = _data(cell_yaml_text)
    mutate(data)
    with pytest.raises(ConfigError) as err:
        _load(tmp_path, data)
    msg = str(err.value)
    assert msg.startswith(str(tmp_path / "cell.yaml") + ": "), msg
    assert f": {key}" in msg, msg
    assert reason in msg, msg



@pytest.mark.parametrize("value", [0, 9, -1, 2.0, True, "2", [2]])
def test_quick_stop_option_must_stop_the_axis(tmp_path, cell_yaml_text, value):
    """0x605A per joint: 0 (the axis coasts), values CiA 402 does not define, manufacturer codes and non-integers
    are refused, naming the file, the key path and every allowed value."""
    data = _data(cell_yaml_text)
    data["joints"][5]["quick_stop_option"] = value
    with pytest.raises(ConfigError) as err:
        _load(tmp_path, data)
    msg = str(err.value)
    assert msg.startswith(f"{tmp_path / 'cell.yaml'}: joints[5].quick_stop_option: must be a CiA 402 quick stop "
                          f"option code (0x605A) that stops the axis, got {value!r}; allowed: 1 = slow down"), msg
    for code in range(1, 9):
        assert f"{code} = slow down on the " in msg, msg
    assert "0 = " not in msg


def test_quick_stop_option_per_joint_defaults_to_2(tmp_path, cell_yaml_text):
    data = _data(cell_yaml_text)
    data["joints"][3]["quick_stop_option"] = 6
    data["joints"][4]["quick_stop_option"] = 1
    cfg = _load(tmp_path, data)
    assert [j.quick_stop_option for j in cfg.joints] == [2, 2, 2, 6, 1, 2, 2, 2, 2, 2]

def test_unreadable_and_invalid_yaml(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_cell(tmp_path / "missing.yaml")
    with pytest.raises(ConfigError, match=r"cell\.yaml:2:\d+: not valid YAML: [^\n]+$"):
        _load(tmp_path, "name: a\n  joints: [\n")
    with pytest.raises(ConfigError, match=r"\(top level\): expected a mapping"):
        _load(tmp_path, "- 1\n- 2\n")


def test_relative_paths_resolve_against_the_file(tmp_path, cell_yaml_text):
    data = _data(cell_yaml_text)
    data["joints"][0]["eds"] = "drives/axis.eds"
    data["run_dir"] = "records"
    cfg = _load(tmp_path, data)
    assert cfg.joints[0].eds == tmp_path / "drives" / "axis.eds"
    assert cfg.run_dir == tmp_path / "records"


_leaves = st.one_of(st.none(), st.booleans(), st.integers(-(2**40), 2**40),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
                    st.lists(st.integers(), max_size=2),
                    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))


def _paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, (*prefix, i))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_configs_raise_only_config_error(cell_yaml_text, data):
    base = _data(cell_yaml_text)
    doc = copy.deepcopy(base)
    for _ in range(data.draw(st.integers(1, 3))):
        paths = [p for p in _paths(doc) if p]
        path = data.draw(st.sampled_from(paths))
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        action = data.draw(st.sampled_from(["drop", "replace"]))
        if action == "drop" and isinstance(parent, dict):
            del parent[path[-1]]
        else:
            parent[path[-1]] = data.draw(_leaves)
    try:
        parse_cell(doc, "mutated.yaml")
    except ConfigError as exc:
        assert str(exc).startswith("mutated.yaml: ")


# --- the one reader: files that are not what they should be, and documents too deep or too large ----------


def test_a_fifo_is_refused_without_waiting(tmp_path):
    os.mkfifo(tmp_path / "cell.yaml")
    with pytest.raises(ConfigError, match=r"cell\.yaml: the file is not a regular file \(a pipe, socket or device\)$"):
        load_cell(tmp_path / "cell.yaml")


@pytest.mark.parametrize(("make", "match"), [
    (lambda p: p.mkdir(), r"cell\.yaml: the file is a folder, not a file$"),
    (lambda p: p.write_bytes(b"name: caf\xe9\n"), r"cell\.yaml: the file is not UTF-8 text \(byte 9\)$"),
    (lambda p: p.write_bytes(b"#" * (MAX_BYTES + 1)), r"cell\.yaml: the file is 1048577 bytes, more than the 1048576"),
    (lambda p: p.write_text("name: a\x07\n"), r"cell\.yaml:1:8: not valid YAML: control characters are not allowed"),
    (lambda p: p.write_text("a: " + "[" * 20000 + "]" * 20000), r"cell\.yaml:1:\d+: not valid YAML: .*nesting depth"),
    (lambda p: p.write_text("a: " + "[" * 40 + "]" * 40), r"cell\.yaml: nested more than 32 levels deep$"),
    (lambda p: p.write_text("a: &x [*x]\n"), r"cell\.yaml: nested more than 32 levels deep$"),
    (lambda p: p.write_text("a: &a [1,1,1,1,1,1,1,1,1,1]\nb: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a,*a]\n"
                            "c: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b,*b]\nd: &d [*c,*c,*c,*c,*c,*c,*c,*c,*c,*c]\n"
                            "e: &e [*d,*d,*d,*d,*d,*d,*d,*d,*d,*d]\nf: &f [*e,*e,*e,*e,*e,*e,*e,*e,*e,*e]\n"
                            "g: [*f,*f,*f,*f,*f,*f,*f,*f,*f,*f]\n"), r"cell\.yaml: more than 2000000 values"),
    (lambda p: p.write_text("a: " + "9" * 5000), r"cell\.yaml: not valid YAML: a value that cannot be read"),
    (lambda p: p.write_text("a: 2020-13-45"), r"cell\.yaml: not valid YAML: a value that cannot be read"),
])
def test_files_that_cannot_be_a_cell_are_one_line(tmp_path, make, match):
    make(tmp_path / "cell.yaml")
    with pytest.raises(ConfigError, match=match) as err:
        load_cell(tmp_path / "cell.yaml")
    assert "\n" not in str(err.value)


def test_a_path_too_long_is_one_line(tmp_path):
    with pytest.raises(ConfigError, match=r"\(3\d{3} characters\): cannot read the file: the path is too long$"):
        load_cell(tmp_path / ("a" * 3000))


def test_deep_nesting_with_the_pure_python_loader(monkeypatch, tmp_path):
    """Without libyaml, PyYAML composes recursively: a RecursionError becomes the one-line refusal."""
    monkeypatch.setattr(yamlread, "_LOADER", yaml.SafeLoader)
    (tmp_path / "cell.yaml").write_text("a: " + "[" * 20000 + "]" * 20000)
    with pytest.raises(ConfigError, match=r"cell\.yaml: nested more than 32 levels deep$"):
        load_cell(tmp_path / "cell.yaml")


def test_several_faults_are_one_error_listing_them_all(tmp_path, cell_yaml_text):
    data = _data(cell_yaml_text)
    data["colour"] = "red"
    data["perod_s"] = 0.004
    del data["gun"]
    with pytest.raises(ConfigError) as err:
        _load(tmp_path, data)
    assert str(err.value) == f"{tmp_path / 'cell.yaml'}: colour: unknown key (allowed: bus, fixture, gun, " \
                             "heartbeat, homing_order, joints, name, period_s, plans_dir, run_dir, " \
                             "update_failure_cycles, zenoh) (and 2 more)"
    assert [p.split(": ", 1)[1] for p in problems_of(err.value)] == [
        "colour: unknown key (allowed: bus, fixture, gun, heartbeat, homing_order, joints, name, period_s, "
        "plans_dir, run_dir, update_failure_cycles, zenoh)",
        "perod_s: unknown key (did you mean 'period_s'?)", "gun: missing key"]
