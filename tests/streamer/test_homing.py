"""Homing (CiA 402 mode 6) on the simulated cell, in virtual time: the service's SDO part (``Homer``) in its own
thread, the job in the cycle. Boom stages with incremental encoders, their home switches 0.2 m below where they
stand at power-on."""

from __future__ import annotations

import threading

import pytest
import yaml

from ductpaint.cell import parse_cell
from ductpaint.plans.planfile import load_plan
from ductpaint.service.homing import Homer
from ductpaint.service.runner import Streamer
from ductpaint.service.sim_rig import boot_sim
from ductpaint.streamer.interface import Command
from ductpaint.streamer.prepared import prepare_plan
from tests.conftest import CELL_YAML

OFF_M = 0.2  # the switch lies this far below the power-on position


def homing_cell(speed=0.1, timeout_s=30.0, order=None):
    data = yaml.safe_load(CELL_YAML.read_text())
    for j in data["joints"][:3]:
        j.pop("absolute", None)
        j["homing"] = {"method": 17, "speed_search": speed, "speed_zero": 0.01, "acceleration": 0.5,
                       "offset": 0.0, "timeout_s": timeout_s}
    if order:
        data["homing_order"] = order
    return parse_cell(data, "cell.yaml", CELL_YAML.parent)


def _rig(cell):
    zero = {}
    for j in cell.joints[:3]:
        start = round(0.5 * (j.position_min + j.position_max) * j.counts_per_unit)
        zero[j.node_id] = start - round(OFF_M * j.counts_per_unit)
    return boot_sim(cell, true_zero=zero)


def _home(rig, joint=None, script=None, max_s=60.0):
    """Runs the cycle in this thread while the homing's SDO thread works; returns the streamer and the reply."""
    st = Streamer(rig.cell, rig.drivers, sim=rig.sim, zenoh=False, script=script)
    homer = Homer(rig.cell, rig.drivers, st.port)
    reply, asked = {}, threading.Event()

    def ask():
        reply["r"] = homer.request({} if joint is None else {"joint": joint})
        asked.set()

    threading.Thread(target=ask, daemon=True).start()
    st.run(lambda job: asked.is_set() and (not reply["r"][0] or homer.done.is_set()) and job.state == "idle",
           max_job_s=max_s)
    st.io.flush()
    return st, reply["r"]


def test_home_all_homes_the_boom_stages_in_order_then_the_job_may_start(short_plan):
    cell = homing_cell()
    assert cell.homing_order == ("j1", "j2", "j3")  # boom stages first (the prismatic ones)
    rig = _rig(cell)
    try:
        d1 = rig.sim.drive(1)
        # not homed: the position the drive reports is 0.2 m off the true one
        assert (d1.reported_position - d1.true_zero) / 1e6 == pytest.approx(OFF_M, abs=1e-5)
        st, (ok, error, extra) = _home(rig)
        assert ok, error
        assert extra["homing"]["joints"] == ["j1", "j2", "j3"]
        job = st.job
        assert job.homing["j1"] == job.homing["j2"] == job.homing["j3"] == "homed"
        assert job.homing["j4"] == "absolute"
        for node in (1, 2, 3):
            d = rig.sim.drive(node)
            assert d.true_zero == 0 and d.mode == 8  # the switch reads the offset; back in CSP
            assert d.reported_position == pytest.approx(0, abs=3)
        hom = [e for e in st.io.events if e["kind"] == "homing"]
        assert [(e["action"], e.get("joint")) for e in hom] == [
            ("begin", None), ("start", "j1"), ("homed", "j1"), ("start", "j2"), ("homed", "j2"),
            ("start", "j3"), ("homed", "j3"), ("done", None)]
        snap = job.snapshot()
        assert snap["homing"]["j1"] == "homed" and snap["homing"]["j10"] == "absolute"
        # homed: the job takes a plan and starts
        folder, _ = short_plan
        prepared = prepare_plan(load_plan(folder, rig.cell), rig.cell, source=str(folder))
        st2 = st
        st2.port.post("load", {"prepared": prepared})
        st2.port.post("enable")
        st2.run(lambda j: j.state == "ready", max_job_s=10)
        r = st2.job._command(Command("start"))
        assert r.ok, r.error
    finally:
        rig.close()


def test_start_is_refused_until_homed_naming_the_joints(short_plan):
    cell = homing_cell()
    rig = _rig(cell)
    try:
        st = Streamer(rig.cell, rig.drivers, sim=rig.sim, zenoh=False)
        folder, _ = short_plan
        prepared = prepare_plan(load_plan(folder, rig.cell), rig.cell, source=str(folder))
        st.port.post("load", {"prepared": prepared})
        st.port.post("enable")
        st.run(lambda j: j.state == "ready", max_job_s=10)
        r = st.job._command(Command("start"))
        assert not r.ok
        assert r.error.startswith("not homed in this power cycle: j1 (unhomed), j2 (unhomed), j3 (unhomed)")
        assert st.job.state == "ready"  # nothing moved
    finally:
        rig.close()


def test_a_joint_declared_neither_absolute_nor_homed_refuses_start_and_check_names_it(short_plan, tmp_path, capsys):
    from ductpaint.cli import main
    from ductpaint.streamer.job import Job

    data = yaml.safe_load(CELL_YAML.read_text())
    data["joints"][3].pop("absolute")
    for j in data["joints"]:
        if j.get("eds"):
            j["eds"] = str((CELL_YAML.parent / j["eds"]).resolve())
    cell = parse_cell(data, "cell.yaml", CELL_YAML.parent)
    job = Job(cell)
    assert job.homing["j4"] == "undeclared" and job.homing["j1"] == "absolute"
    folder, _ = short_plan
    job._command(Command("load", {"prepared": prepare_plan(load_plan(folder, cell), cell, source=str(folder))}))
    job.state = "ready"  # as after enable: start is judged on the homing alone
    r = job._command(Command("start"))
    assert not r.ok and r.error.startswith("cell.yaml does not say how j4 find their zero")
    assert job.state == "ready"
    assert not job._command(Command("home", {"joint": "j4"})).ok
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(data))
    capsys.readouterr()
    assert main(["check", "--cell", str(path), "--json"]) == 0
    import json

    how = json.loads(capsys.readouterr().out)["cell"]["referencing"]
    assert how["j4"] == "undeclared" and how["j1"] == "absolute"


def test_a_stop_during_homing_halts_the_drive():
    cell = homing_cell(speed=0.05)  # 4 s to the switch
    rig = _rig(cell)
    sent = []

    def stop_once_moving(job, t):
        d = rig.sim.drive(1)
        if not sent and job.homing["j1"] == "homing" and d.homing is not None and abs(d.vel) > 40_000:
            sent.append((t, d.reported_position))
            return [Command("stop")]
        return []

    try:
        st, (ok, _, _) = _home(rig, script=stop_once_moving)
        assert ok and sent
        d1 = rig.sim.drive(1)
        assert st.job.homing["j1"] == "failed" and "stopped by the operator" in st.job.homing_reason["j1"]
        assert st.job.homing["j2"] == "unhomed"  # the others were not started
        assert d1.homing is None and not d1.homed and abs(d1.vel) < 1.0 and d1.mode == 8
        # halted on the way: well short of the switch (0.2 m below the start)
        travelled = sent[0][1] - d1.reported_position
        assert 0 <= travelled < 0.05 * 1e6
        assert d1.true_zero != 0  # never homed: the reference still reads where it did
    finally:
        rig.close()


def test_a_homing_that_takes_too_long_fails_and_halts():
    cell = homing_cell(speed=0.01, timeout_s=1.0)  # 20 s to the switch; 1 s allowed
    rig = _rig(cell)
    try:
        st, (ok, _, _) = _home(rig, joint="j2")
        assert ok
        assert st.job.homing["j2"] == "failed"
        assert st.job.homing_reason["j2"] == "not homed within 1 s (homing.timeout_s): halted"
        d2 = rig.sim.drive(2)
        assert d2.homing is None and d2.mode == 8
    finally:
        rig.close()


def test_home_refuses_an_absolute_joint_and_an_unknown_one():
    cell = homing_cell()
    rig = _rig(cell)
    try:
        st, reply = _home(rig, joint="j5")
        assert reply == (False, "home j5: no homing block in cell.yaml (absolute: nothing to home)", {})
        st, reply = _home(rig, joint="j99")
        assert reply[1].startswith("home j99: no such joint (joints: j1, j2")
        assert st.job.state == "idle" and set(st.job.homing.values()) == {"unhomed", "absolute"}
        refused = [e for e in st.io.events if e["kind"] == "command"]
        assert refused[-1]["verb"] == "home" and not refused[-1]["ok"]
    finally:
        rig.close()


def test_a_restored_job_does_not_resume_on_unhomed_stages(cell_yaml_text, short_plan):
    """After a restart the drives may have lost power: an interrupted job resumes only once homed."""
    from ductpaint.streamer.interface import Inputs
    from ductpaint.streamer.job import Job

    cell = homing_cell()
    folder, _ = short_plan
    prepared = prepare_plan(load_plan(folder, cell), cell, source=str(folder))
    job = Job(cell)
    job.restore(prepared, 3.0, [], {"run_dir": "x"})
    q = prepared.traj.position(3.0)
    z = q * 0
    job.update(Inputs(0.0, q, z, False, False, (), [Command("enable")]))
    for k in range(1, 5):
        job.update(Inputs(k * 0.004, q, z, True, False))
    assert job.state == "stopped"
    r = job.update(Inputs(0.02, q, z, True, False, (), [Command("resume", {}, 3)])).replies[0]
    assert not r.ok and r.error.startswith("not homed in this power cycle: j1 (unhomed)")
    assert job.state == "stopped"
