"""``ductpaint cmd home`` through a live service (``run --sim``): the operator's verb, progress until the end, the
state's homing per joint, and the refusals."""

from __future__ import annotations

import subprocess
import time

import pytest
import yaml
from svc_harness import CMD_TIMEOUT_S, PY, env

HOMING = {"method": 35, "speed_search": 0.05, "speed_zero": 0.01, "acceleration": 0.5, "offset": 0.6}


def test_cmd_home_all_homes_the_boom_and_the_state_shows_it(cell_dir, start_service):
    data = yaml.safe_load(cell_dir.cell_file.read_text())
    for j in data["joints"][:3]:
        j.pop("absolute", None)
        j["homing"] = dict(HOMING)
    cell_dir.cell_file.write_text(yaml.safe_dump(data))
    _, watch = start_service(cell_dir)
    first = watch.states[-1]
    assert first["homing"]["j1"] == "unhomed" and first["homing"]["j4"] == "absolute"
    code, out, err = cell_dir.cmd("load", str(cell_dir.plan))
    assert code == 0, err
    code, out, err = cell_dir.cmd("home", "j4")
    assert code == 1 and out["error"] == "home j4: no homing block in cell.yaml (absolute: nothing to home)"
    code, out, err = cell_dir.cmd("home", who="monitor")  # cmd/ is the operator's only: no reply
    assert code == 3
    code, out, err = cell_dir.cmd("home", timeout=30)
    assert code == 0, err
    assert out["homing"]["j1"] == out["homing"]["j2"] == out["homing"]["j3"] == "homed"
    watch.wait(lambda w: w.states and (w.states[-1].get("homing") or {}).get("j3") == "homed", 30, "homed state")
    hom = [(e["action"], e.get("joint")) for e in watch.events if e.get("kind") == "homing"]
    assert hom[0] == ("begin", None) and hom[-1] == ("done", None)
    assert [j for a, j in hom if a == "homed"] == ["j1", "j2", "j3"]
    # method 35: the position where each stage stands now reads the offset
    q = watch.states[-1]["q_act"]
    assert all(abs(x - 0.6) < 1e-5 for x in q[:3])


def test_cmd_home_text_shows_the_progress(cell_dir, start_service):
    data = yaml.safe_load(cell_dir.cell_file.read_text())
    data["joints"][1].pop("absolute", None)
    data["joints"][1]["homing"] = dict(HOMING)
    cell_dir.cell_file.write_text(yaml.safe_dump(data))
    start_service(cell_dir)
    argv = [PY, "-m", "ductpaint.cli", "cmd", "home", "--cell", str(cell_dir.cell_file), "--credentials",
            str(cell_dir.cred["operator"])]
    p = subprocess.run(argv, capture_output=True, text=True, timeout=CMD_TIMEOUT_S, env=env(), cwd=cell_dir.folder)
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert lines[0] == "home: j2 homing" and lines[1].startswith("home: j2 homed at 0.6")
    assert lines[-1] == "home: ok (state idle)"


def test_cmd_jog_is_bad_input_pointing_at_the_pendant(cell_dir):
    argv = [PY, "-m", "ductpaint.cli", "cmd", "jog", "--cell", str(cell_dir.cell_file)]
    p = subprocess.run(argv, capture_output=True, text=True, timeout=CMD_TIMEOUT_S, env=env(), cwd=cell_dir.folder)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "ductpaint jog --cell CELL" in p.stderr
    assert "Traceback" not in p.stderr


def test_jog_through_the_live_service_stops_when_the_repeats_stop(cell_dir, start_service):
    from svc_harness import Watcher

    from ductpaint.service.operator import send_command

    _, watch = start_service(cell_dir)
    q0 = watch.state["q_act"][5]
    op = Watcher(cell_dir, who="operator")
    try:
        body = {"joint": "j6", "direction": 1, "speed_percent": 100}
        mark = watch.mark()
        replies = []
        for _ in range(15):  # the client's side of hold-to-run: a repeat every 0.1 s
            replies.append(send_command(op.session, cell_dir.prefix, "jog", body, 5.0))
            time.sleep(0.1)
        assert replies[0]["ok"] and replies[-1]["ok"], replies[-1]
        assert replies[-1]["jog"]["joint"] == "j6" and replies[-1]["jog"]["velocity"] == pytest.approx(0.12)
        ev = watch.wait_entered("ready", mark + 1, 30)
        assert ev["reason"].startswith("jog released")
        assert watch.entered(mark)[:3] == ["enabling", "jogging", "ready"]
        assert watch.wait(lambda w: w.state.get("q_act") and w.state["q_act"][5] > q0 + 0.05, 10, "j6 moved")
        assert all(not s["gun"]["on"] for s in watch.states)
    finally:
        op.close()


def test_cmd_home_of_an_unknown_joint_is_bad_input_and_sends_nothing(cell_dir):
    code, out, err = cell_dir.cmd("home", "j99")  # no service runs: refused before any session opens
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("ductpaint: cmd home: no joint 'j99' in ") and out["ok"] is False
