"""The plan file: round trip, every refusal with the right joint/time/key, and fuzzed inputs."""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import hashlib
import re

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ductpaint.cell.yamlread import problems_of
from ductpaint.plans.errors import PlanError
from ductpaint.plans.planfile import MANIFEST, GunEvent, Plan, load_plan
from ductpaint.plans.planwrite import arrays_path, save_plan
from ductpaint.plans.synthetic import synthetic_plan


@pytest.fixture(scope="module")
def plan(cell) -> Plan:
    return synthetic_plan(cell, duration_s=30.0, rate_hz=50.0, rings=3)


def _save(tmp_path, plan, name="p"):
    return save_plan(plan, tmp_path / name)


def _edit_manifest(folder, edit):
    m = yaml.safe_load((folder / MANIFEST).read_text())
    edit(m)
    (folder / MANIFEST).write_text(yaml.safe_dump(m, sort_keys=False))


def test_round_trip(tmp_path, plan, cell):
    folder = _save(tmp_path, plan)
    back = load_plan(folder, cell)
    assert back.name == plan.name
    assert back.joints == plan.joints
    np.testing.assert_array_equal(back.t, plan.t)
    np.testing.assert_array_equal(back.q, plan.q)
    np.testing.assert_array_equal(back.qd, plan.qd)
    assert back.segments == plan.segments
    assert back.gun_events == plan.gun_events
    assert back.made_by == plan.made_by
    assert len(back.rings) == 3
    assert back.gun_on_s() == pytest.approx(plan.gun_on_s())


def test_saving_is_reproducible(tmp_path, plan):
    a = arrays_path(_save(tmp_path, plan, "a")).read_bytes()
    b = arrays_path(_save(tmp_path, plan, "b")).read_bytes()
    assert a == b


def test_manifest_is_human_readable_with_checksum(tmp_path, plan):
    folder = _save(tmp_path, plan)
    m = yaml.safe_load((folder / MANIFEST).read_text())
    assert m["format"] == "ductpaint-plan" and m["version"] == 1
    assert m["arrays"]["sha256"] == hashlib.sha256(arrays_path(folder).read_bytes()).hexdigest()
    assert [j["name"] for j in m["joints"]] == list(plan.joint_names)
    assert m["joints"][0]["unit"] == "m" and m["joints"][5]["unit"] == "rad"


def test_trajectory_interpolates_the_knots(plan):
    traj = plan.trajectory()
    for k in (0, 7, 500, len(plan.t) - 2):
        q, v, _, _ = traj.sample(float(plan.t[k]))
        np.testing.assert_allclose(q, plan.q[k], atol=1e-12)
        np.testing.assert_allclose(v, plan.qd[k], atol=1e-9)
    # between knots the derivative is consistent with the positions
    t, h = 12.345, 1e-6
    dq = (traj.sample(t + h)[0] - traj.sample(t - h)[0]) / (2 * h)
    np.testing.assert_allclose(dq, traj.sample(t)[1], atol=1e-6)
    q_many, _, _ = traj.sample_many(np.array([t, t + 1]))
    np.testing.assert_allclose(q_many[0], traj.sample(t)[0])


def test_trajectory_peaks_find_the_largest_speed(plan):
    (v, tv), (a, _), _ = plan.trajectory().peaks()
    dense = np.linspace(0, plan.duration_s, 20001)
    _, vd, ad = plan.trajectory().sample_many(dense)
    np.testing.assert_allclose(v, np.abs(vd).max(axis=0), rtol=1e-4)
    np.testing.assert_allclose(a, np.abs(ad).max(axis=0), rtol=2e-2)
    assert np.all((tv >= 0) & (tv <= plan.duration_s))


# --- refusals ------------------------------------------------------------------------------------------------


def test_missing_folder_and_files(tmp_path, plan):
    with pytest.raises(PlanError, match="not a plan folder"):
        load_plan(tmp_path / "nope")
    folder = _save(tmp_path, plan)
    arrays_path(folder).unlink()
    with pytest.raises(PlanError, match=r"arrays-[0-9a-f]{16}\.npz: cannot read"):
        load_plan(folder)
    (folder / MANIFEST).unlink()
    with pytest.raises(PlanError, match=r"manifest\.yaml: cannot read"):
        load_plan(folder)


def test_bad_checksum(tmp_path, plan):
    folder = _save(tmp_path, plan)
    data = bytearray(arrays_path(folder).read_bytes())
    data[len(data) // 2] ^= 0x01
    arrays_path(folder).write_bytes(bytes(data))
    with pytest.raises(PlanError, match="checksum mismatch"):
        load_plan(folder)


def _with(plan, **changes):
    return dataclasses.replace(plan, **changes)


def test_non_finite_value_names_array_and_index(tmp_path, plan):
    q = plan.q.copy()
    q[40, 3] = np.nan
    with pytest.raises(PlanError, match=r"array q has a non-finite value at index \(40, 3\)"):
        load_plan(_save(tmp_path, _with(plan, q=q)))


def test_times_not_increasing(tmp_path, plan):
    t = plan.t.copy()
    t[100] = t[99]
    with pytest.raises(PlanError, match="times not strictly increasing at sample 100"):
        load_plan(_save(tmp_path, _with(plan, t=t)))


def test_wrong_shape(tmp_path, plan):
    with pytest.raises(PlanError, match=r"qd has shape \(\d+, 9\), expected \(\d+, 10\)"):
        load_plan(_save(tmp_path, _with(plan, qd=plan.qd[:, :9])))


def test_other_joints_are_refused(tmp_path, plan, cell):
    joints = tuple(dataclasses.replace(j, name=f"axis{i}") for i, j in enumerate(plan.joints))
    with pytest.raises(PlanError, match=r"made for joints axis0, .*the cell 'cell1' has j1"):
        load_plan(_save(tmp_path, _with(plan, joints=joints)), cell)


def test_looser_limits_are_refused(tmp_path, plan, cell):
    joints = list(plan.joints)
    joints[4] = dataclasses.replace(joints[4], velocity_max=joints[4].velocity_max * 2)
    with pytest.raises(PlanError, match=r"joint j5: the plan assumed velocity_max = 2\.4 rad, the cell allows 1\.2"):
        load_plan(_save(tmp_path, _with(plan, joints=tuple(joints))), cell)


def test_velocity_beyond_the_cell_names_joint_time_and_value(tmp_path, plan, cell):
    qd = plan.qd.copy()
    k = 300
    qd[k, 6] = 3.0  # j7, limit 1.2 rad/s
    with pytest.raises(PlanError) as err:
        load_plan(_save(tmp_path, _with(plan, qd=qd)), cell)
    # the peak lies at the knot or just after it, where the spline overshoots
    assert re.search(r"joint j7 at t = 6\.0[0-2]\d s: velocity 3(\.\d+)? rad/s exceeds the cell's limit 1\.2 rad/s",
                     str(err.value)), str(err.value)


def test_position_beyond_the_cell(tmp_path, plan, cell):
    q = plan.q.copy()
    q[250, 0] = 1.5  # j1 stroke is [0, 1.25] m
    with pytest.raises(PlanError, match=r"joint j1 at t = 5\.000 s: position 1\.5 m outside its limits \[0, 1\.25\]"):
        load_plan(_save(tmp_path, _with(plan, q=q)), cell)


def test_all_problems_are_reported(tmp_path, plan, cell):
    q = plan.q.copy()
    q[250, 0] = 1.5
    q[260, 1] = -0.5
    with pytest.raises(PlanError) as err:
        load_plan(_save(tmp_path, _with(plan, q=q)), cell)
    msg = str(err.value)
    problems = problems_of(err.value)
    assert "\n" not in msg and msg == f"{problems[0]} (and {len(problems) - 1} more)", msg
    assert any("joint j1" in p for p in problems) and any("joint j2" in p for p in problems)


def test_gun_events_outside_and_out_of_order(tmp_path, plan):
    ev = list(plan.gun_events)
    ev[1] = dataclasses.replace(ev[1], t=ev[0].t - 1.0)
    with pytest.raises(PlanError, match=r"gun_events\[1\]\.t: gun events out of order"):
        load_plan(_save(tmp_path, _with(plan, gun_events=tuple(ev)), "a"))
    late = (*plan.gun_events[:-1], GunEvent(plan.duration_s + 5, False, 0.0, 2))
    with pytest.raises(PlanError, match=r"outside the plan"):
        load_plan(_save(tmp_path, _with(plan, gun_events=late), "b"))
    left_on = plan.gun_events[:-1]
    with pytest.raises(PlanError, match="gun is left on"):
        load_plan(_save(tmp_path, _with(plan, gun_events=left_on), "c"))


def test_flux_outside_the_gun_range(tmp_path, plan, cell):
    ev = list(plan.gun_events)
    ev[2] = dataclasses.replace(ev[2], flux_l_min=0.9)
    with pytest.raises(PlanError, match=r"ring 1\): flux 0\.9 L/min outside the gun's range"):
        load_plan(_save(tmp_path, _with(plan, gun_events=tuple(ev))), cell)


def test_unsupported_version(tmp_path, plan):
    folder = _save(tmp_path, plan)
    _edit_manifest(folder, lambda m: m.update(version=2))
    with pytest.raises(PlanError, match="version 2 is not supported"):
        load_plan(folder)


def test_arrays_file_must_stay_inside_the_folder(tmp_path, plan):
    folder = _save(tmp_path, plan)
    _edit_manifest(folder, lambda m: m["arrays"].update(file="../elsewhere.npz"))
    with pytest.raises(PlanError, match=r"arrays\.file: must be a file name inside the plan folder"):
        load_plan(folder)


@pytest.mark.parametrize(("edit", "match"), [
    (lambda m: m.update(segments=[]), r"manifest\.yaml: segments: expected at least 1 item, got 0$"),
    (lambda m: m.update(segments=[s for s in m["segments"] if s["kind"] != "ring"]),
     r"manifest\.yaml: segments: the plan paints no ring"),
    (lambda m: m["joints"][0].update(unit="mm"),
     r"manifest\.yaml: joints\[0\]\.unit: a prismatic joint is in m, got a string \('mm'\)"),
    (lambda m: m["joints"][5].update(unit="deg"), r"joints\[5\]\.unit: a revolute joint is in rad"),
    (lambda m: m.update(duration=1.0), r"manifest\.yaml: duration: unknown key \(did you mean 'duration_s'\?\)"),
    (lambda m: m["segments"][0].update(t_stat=0.0), r"segments\[0\]\.t_stat: unknown key \(did you mean 't_start'"),
    (lambda m: m["joints"][0].update(velocity_max=1e308), r"joints\[0\]\.velocity_max: must be within"),
])
def test_manifest_refusals(tmp_path, plan, edit, match):
    """A plan that paints nothing, a unit that is not the joint's SI unit, an unknown key: refused, one line."""
    folder = _save(tmp_path, plan)
    _edit_manifest(folder, edit)
    with pytest.raises(PlanError, match=match) as err:
        load_plan(folder)
    assert "\n" not in str(err.value)


def test_several_unknown_keys_are_one_line(tmp_path, plan):
    folder = _save(tmp_path, plan)
    _edit_manifest(folder, lambda m: m.update(a=1, b=2, c=3))
    with pytest.raises(PlanError, match=r": a: unknown key \(allowed: .*\) \(and 2 more\)$") as err:
        load_plan(folder)
    assert len(problems_of(err.value)) == 3


# --- property tests ------------------------------------------------------------------------------------------

_leaf = st.one_of(st.none(), st.booleans(), st.integers(-5, 10**6), st.floats(allow_nan=True),
                  st.text(max_size=5), st.lists(st.integers(), max_size=2))


def _paths(obj, prefix=()):
    if prefix:
        yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, (*prefix, i))


@pytest.fixture(scope="module")
def small_plan(cell):
    return synthetic_plan(cell, duration_s=20.0, rate_hz=10.0, rings=2)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_manifests_raise_only_plan_error(tmp_path_factory, small_plan, cell, data):
    folder = save_plan(small_plan, tmp_path_factory.mktemp("m"))
    manifest = yaml.safe_load((folder / MANIFEST).read_text())
    doc = copy.deepcopy(manifest)
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(list(_paths(doc))))
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        if data.draw(st.booleans()) and isinstance(parent, dict):
            del parent[path[-1]]
        else:
            parent[path[-1]] = data.draw(_leaf)
    (folder / MANIFEST).write_text(yaml.safe_dump(doc))
    with contextlib.suppress(PlanError):  # refusing is fine; any other exception fails the test
        load_plan(folder, cell)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_arrays_raise_only_plan_error(tmp_path_factory, small_plan, cell, data):
    t, q, qd = small_plan.t.copy(), small_plan.q.copy(), small_plan.qd.copy()
    arrays = {"t": t, "q": q, "qd": qd}
    kind = data.draw(st.sampled_from(["nan", "inf", "shuffle", "shape", "big"]))
    # a huge last time is a valid (long, slow) plan; a huge position or velocity is not
    name = data.draw(st.sampled_from(["q", "qd"] if kind == "big" else sorted(arrays)))
    arr = arrays[name]
    idx = data.draw(st.integers(0, arr.size - 1))
    if kind in ("nan", "inf", "big"):
        arr.flat[idx] = {"nan": np.nan, "inf": -np.inf, "big": 1e6}[kind]
    elif kind == "shuffle":
        np.random.default_rng(idx).shuffle(arr)
    else:
        arrays[name] = arr[: max(1, len(arr) // 2)]
    plan = dataclasses.replace(small_plan, **arrays)
    folder = save_plan(plan, tmp_path_factory.mktemp("a"))
    with pytest.raises(PlanError):
        load_plan(folder, cell)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.floats(0.0, 0.999))
def test_truncated_files_raise_plan_error(tmp_path_factory, small_plan, cut):
    folder = save_plan(small_plan, tmp_path_factory.mktemp("t"))
    for path in (arrays_path(folder), folder / MANIFEST):
        data = path.read_bytes()
        path.write_bytes(data[: int(len(data) * cut)])
        with pytest.raises(PlanError):
            load_plan(folder)
        path.write_bytes(data)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(duration=st.floats(2.0, 120.0), rings=st.integers(1, 6))
def test_synthetic_plans_stay_within_the_cell_limits(cell, duration, rings):
    plan = synthetic_plan(cell, duration_s=duration, rate_hz=100.0, rings=rings, fraction=0.9)
    (v, _), (a, _), (j, _) = plan.trajectory().peaks()
    for i, jc in enumerate(cell.joints):
        assert v[i] <= jc.velocity_max and a[i] <= jc.acceleration_max and j[i] <= jc.jerk_max * 1.01
