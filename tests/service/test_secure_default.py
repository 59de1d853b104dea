"""Secure by default: the service refuses to run on the bus with control open, says so whenever control is
open, ``credentials init`` writes the secrets with random passwords and mode 0600, and ``load`` over Zenoh
takes plans only from the plans folder."""

from __future__ import annotations

import json
import shutil
import stat
import subprocess
import threading

import pytest
import yaml
from svc_harness import PY, ROOT, Cell, _die_with_parent, env, free_port

from ductpaint.cell import load_cell
from ductpaint.cli import main
from ductpaint.cli.credentials import TEMPLATE
from ductpaint.plans.planwrite import save_plan
from ductpaint.plans.synthetic import synthetic_plan
from ductpaint.service.zenoh_io import open_control


def _run(capsys, argv):
    rc = main(argv)
    out = capsys.readouterr()
    return rc, out.out, out.err


def _open_cell(tmp_path, zenoh_extra=None):
    """The shipped cell file, open control (no zenoh.config_file), or with a Zenoh file of our own."""
    data = yaml.safe_load((ROOT / "config" / "cell.yaml").read_text())
    data["run_dir"] = "runs"
    if zenoh_extra is not None:
        (tmp_path / "z.json5").write_text(json.dumps(zenoh_extra))
        data["zenoh"]["config_file"] = "z.json5"
    f = tmp_path / "cell.yaml"
    f.write_text(yaml.safe_dump(data))
    return f


def test_run_on_the_bus_refuses_open_control(tmp_path, capsys):
    f = _open_cell(tmp_path)
    rc, _out, err = _run(capsys, ["run", "--cell", str(f)])
    assert rc == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert "access control is off (the cell names no zenoh.config_file" in err
    assert "--insecure-open-control" in err and "ductpaint credentials init" in err
    assert not (tmp_path / "runs").exists()  # refused before anything started: no bus, no record
    f = _open_cell(tmp_path, {"access_control": {"enabled": False}})
    rc, _out, err = _run(capsys, ["run", "--cell", str(f)])
    assert rc == 2 and "z.json5: access_control is not enabled" in err
    f = _open_cell(tmp_path, {"access_control": {"enabled": True, "default_permission": "allow"}})
    rc, _out, err = _run(capsys, ["run", "--cell", str(f)])
    assert rc == 2 and "default_permission is not \"deny\"" in err


def test_run_sim_and_demo_say_when_control_is_open(tmp_path, capsys):
    f = _open_cell(tmp_path)
    data = yaml.safe_load(f.read_text())
    data["zenoh"]["listen"] = [f"tcp/127.0.0.1:{free_port()}"]
    f.write_text(yaml.safe_dump(data))
    proc = subprocess.Popen([PY, "-m", "ductpaint.cli", "run", "--cell", str(f), "--sim"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env=env(), cwd=tmp_path, start_new_session=True,
                            preexec_fn=_die_with_parent)
    lines = []
    guard = threading.Timer(120, proc.kill)  # a service that never says it ends the read (EOF), not the test
    guard.start()
    try:
        for line in proc.stderr:  # the service logs it once its session is open
            lines.append(line)
            if "control is OPEN" in line or len(lines) > 50:
                break
    finally:
        guard.cancel()
        proc.kill()
        proc.wait(10)
        proc.stderr.close()
    assert "control is OPEN (the cell names no zenoh.config_file" in lines[-1], lines
    plan = save_plan(synthetic_plan(load_cell(f), duration_s=6.0, rings=1, name="tiny"), tmp_path / "tiny")
    base = ["demo", "--cell", str(f), "--plan", str(plan), "--until", "0.5", "--json", "--run-dir",
            str(tmp_path / "runs")]
    rc, _out, err = _run(capsys, [*base, "--listen", f"tcp/127.0.0.1:{free_port()}"])
    assert rc == 0 and "demo: control is OPEN" in err, err
    rc, _out, err = _run(capsys, [*base, "--no-zenoh"])
    assert rc == 0 and "control is OPEN" not in err  # no Zenoh, nothing to control
    cell = Cell(tmp_path / "closed")
    assert open_control(cell.cell) is None  # what credentials init writes holds


def test_check_says_whether_control_is_open(tmp_path, capsys):
    f = _open_cell(tmp_path)
    rc, out, _err = _run(capsys, ["check", "--cell", str(f), "--json"])
    ctl = json.loads(out)["cell"]["control"]
    assert rc == 0 and ctl["open"] and "no zenoh.config_file" in ctl["why"]
    rc, out, _err = _run(capsys, ["check", "--cell", str(f)])
    assert rc == 0 and "control is OPEN" in out
    cell = Cell(tmp_path / "closed")
    rc, out, _err = _run(capsys, ["check", "--cell", str(cell.cell_file), "--json"])
    assert rc == 0 and json.loads(out)["cell"]["control"] == {"open": False, "why": None}


def _mode(p) -> int:
    return stat.S_IMODE(p.stat().st_mode)


def test_credentials_init_writes_private_random_secrets(tmp_path, capsys):
    d = tmp_path / "etc"
    rc, out, _err = _run(capsys, ["credentials", "init", "--dir", str(d), "--json"])
    assert rc == 0
    got = json.loads(out)
    users = d / "credentials" / "zenoh-users"
    assert got["dictionary"] == str(users) and got["config_file"] == str(d / "zenoh-cell.json5")
    files = [users, d / "zenoh-cell.json5", *(d / "credentials" / u for u in ("operator", "monitor"))]
    assert all(_mode(f) == 0o600 for f in files) and _mode(d / "credentials") == 0o700
    lines = users.read_text().splitlines()
    assert [ln.split(":")[0] for ln in lines] == ["operator", "monitor"]
    pw = [ln.split(":", 1)[1] for ln in lines]
    assert len(set(pw)) == 2 and all(len(p) >= 32 for p in pw)
    assert (d / "credentials" / "operator").read_text() == lines[0] + "\n"
    assert f'dictionary_file: "{users}"' in (d / "zenoh-cell.json5").read_text()
    # the same access-control rules as the shipped template
    assert (d / "zenoh-cell.json5").read_text().replace(str(users), "/etc/ductpaint/credentials/zenoh-users") == \
        TEMPLATE.read_text()
    # an existing installation is kept unless --force
    rc, _out, err = _run(capsys, ["credentials", "init", "--dir", str(d)])
    assert rc == 2 and err.count("\n") == 1 and "exists; --force replaces it" in err
    assert users.read_text().splitlines() == lines
    rc, _out, _err = _run(capsys, ["credentials", "init", "--dir", str(d), "--force"])
    assert rc == 0 and all(_mode(f) == 0o600 for f in files)
    assert set(ln.split(":", 1)[1] for ln in users.read_text().splitlines()).isdisjoint(pw)  # new passwords
    rc, _out, err = _run(capsys, ["credentials", "init", "--dir", str(tmp_path / "x"), "--owner", "no-such-user-x"])
    assert rc == 2 and "no such user" in err


def test_cmd_load_by_name_resolves_in_the_service_plans_folder(tmp_path, start_service):
    """``ductpaint cmd load short`` (a name, not a local folder) is loaded from the service's plans folder;
    a folder outside it is refused by the service (exit 1) and the job keeps what it had."""
    cell = Cell(tmp_path)
    start_service(cell)
    outside = tmp_path / "elsewhere"
    shutil.copytree(cell.plan, outside)
    rc, reply, err = cell.cmd("load", str(outside))
    assert rc == 1 and "outside the plans folder" in reply["error"], (rc, reply, err)
    assert cell.cmd("status")[1]["status"]["plan"] is None
    rc, reply, err = cell.cmd("load", "short")
    assert rc == 0 and reply["ok"], (rc, reply, err)
    assert cell.cmd("status")[1]["status"]["plan"] == "short"


def test_plans_dir_in_cell_yaml(tmp_path):
    from ductpaint.cell import ConfigError, load_cell

    f = _open_cell(tmp_path)
    assert load_cell(f).plans_dir == tmp_path / "plans"  # default: next to the cell file
    data = yaml.safe_load(f.read_text())
    data["plans_dir"] = "../shared-plans"
    f.write_text(yaml.safe_dump(data))
    assert load_cell(f).plans_dir == tmp_path / "../shared-plans"  # relative to the cell file's folder
    data["plans_dir"] = 7
    f.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="plans_dir"):
        load_cell(f)
