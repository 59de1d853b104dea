"""The command path survives any command: wildcard keys, hostile plan paths, a FIFO for a manifest, a handler
that raises, unknown payload keys. After each, the service still answers, and stop still stops."""

from __future__ import annotations

import json
import os
import threading

import pytest

from ductpaint.service import zenoh_io
from ductpaint.service.zenoh_io import parse_payload, plan_path, verb_of
from ductpaint.streamer.interface import VERBS


def _get(live, key: str, payload: str | bytes | None = None, timeout: float = 10.0) -> dict:
    replies = list(live.client.session.get(key, payload=payload, timeout=timeout))
    oks = [r.ok for r in replies if r.ok is not None]
    assert len(oks) == 1, f"expected one reply on {key}, got {replies}"
    return json.loads(oks[0].payload.to_string())


def _still_answers(live) -> None:
    assert live.client.cmd("status")["ok"]
    assert all(th.is_alive() for th in live.streamer.zio._threads)


@pytest.mark.parametrize(("key", "verb"), [
    ("ductpaint/cell1/cmd/stop", "stop"), ("ductpaint/*/cmd/stop", "stop"), ("ductpaint/*/cmd/status", "status"),
    ("*/*/cmd/load", "load"), ("**/cmd/speed", "speed"), ("ductpaint/cell1/cmd/*", "*"),
    ("ductpaint/cell1/cmd", ""), ("ductpaint/**", ""), ("ductpaint/cell1/cmdx/stop", ""),
])
def test_the_verb_is_the_last_segment_after_cmd(key, verb):
    assert verb_of(key) == verb


def test_every_verb_through_a_wildcard_reaches_the_job(live, short_plan):
    folder, _ = short_plan
    prefix = live.rig.cell.zenoh.prefix
    wild = "ductpaint/*/cmd/" if prefix.startswith("ductpaint/") else "*/*/cmd/"
    body = {"load": {"plan": str(folder)}, "speed": {"percent": 50}}
    for verb in VERBS:
        r = _get(live, wild + verb, json.dumps(body[verb]) if verb in body else None)
        assert "unknown command" not in (r["error"] or ""), (verb, r)
        if verb == "status":
            assert r["ok"] and r["status"]["state"] == r["state"]
        else:
            # the job answered this verb: accepted, or refused by the job with the verb's own reason
            assert r["ok"] or r["error"].startswith(f"{verb} "), (verb, r)
    seen = {e["verb"] for e in live.client.events if e["kind"] == "command"}
    assert seen == set(VERBS) - {"status"}


def test_a_wildcard_stop_stops_a_running_job(live, short_plan):
    folder, _ = short_plan
    assert live.client.cmd("load", {"plan": str(folder)})["ok"]
    assert live.client.cmd("enable")["ok"]
    live.client.wait(lambda s: s["state"] == "ready", 20, "ready")
    assert live.client.cmd("start")["ok"]
    live.client.wait(lambda s: s["state"] == "running", 60, "running")
    r = _get(live, "ductpaint/*/cmd/stop")
    assert r["ok"] and r["state"] == "stopping", r
    live.client.wait(lambda s: s["state"] == "stopped", 30, "stopped")


def test_hostile_plan_paths_are_refused_and_the_thread_lives(live, tmp_path):
    c = live.client
    r = c.cmd("load", {"plan": str(tmp_path)})  # a folder outside the plans folder
    assert not r["ok"] and "outside the plans folder" in r["error"], r
    r = c.cmd("load", {"plan": "../" * 20 + "etc"})
    assert not r["ok"] and "outside the plans folder" in r["error"], r
    r = c.cmd("load", {"plan": "/" + "a" * 3000})  # the repro: ENAMETOOLONG killed the thread
    assert not r["ok"] and "bytes long" in r["error"], r
    r = c.cmd("load", {"plan": "/tmp/" + "b" * 300 + "/plan"})
    assert not r["ok"] and "longer than 255 bytes" in r["error"], r
    r = c.cmd("load", {"plan": "/tmp/x\x00y"})
    assert not r["ok"] and "NUL byte" in r["error"], r
    for bad in (42, None, "", ["a"]):
        r = c.cmd("load", {"plan": bad})
        assert not r["ok"] and "load needs" in r["error"], (bad, r)
    _still_answers(live)
    assert live.job.prepared is None and live.job.state == "idle"


def test_a_fifo_for_a_manifest_does_not_block_the_command_path(live, tmp_path):
    folder = live.rig.cell.plans_dir / f"fifo-plan-{tmp_path.name}"
    folder.mkdir()
    os.mkfifo(folder / "manifest.yaml")
    r = live.client.cmd("load", {"plan": str(folder)})
    assert not r["ok"] and "not a regular file" in r["error"] and "manifest.yaml" in r["error"], r
    _still_answers(live)


def test_a_plan_read_that_hangs_is_refused_and_the_commands_go_on(live, short_plan, monkeypatch):
    folder, _ = short_plan
    release = threading.Event()
    monkeypatch.setattr(live.streamer.zio.plans, "timeout_s", 0.2)
    real = zenoh_io.load_plan
    monkeypatch.setattr(zenoh_io, "load_plan", lambda *a, **k: (release.wait(60), real(*a, **k))[1])
    try:
        r = live.client.cmd("load", {"plan": str(folder)})
        assert not r["ok"] and "took longer than 0.2 s" in r["error"], r
        _still_answers(live)
        r = live.client.cmd("load", {"plan": str(folder)})
        assert not r["ok"] and "still reading" in r["error"], r
    finally:
        release.set()
    live.streamer.zio.plans._stuck.join(10)
    assert live.client.cmd("load", {"plan": folder.name})["ok"]  # once the read came back, loads work again
    assert live.job.prepared.source == str(folder.resolve())  # relative: against the plans folder


def test_a_handler_that_raises_becomes_an_error_reply(live, monkeypatch):
    def boom(verb, payload):
        raise RuntimeError("injected")

    monkeypatch.setattr(live.streamer.zio, "_answer", boom)
    r = live.client.cmd("status")
    assert not r["ok"] and r["error"] == "status failed: RuntimeError: injected", r
    monkeypatch.undo()
    _still_answers(live)


def test_unknown_payload_keys_are_refused_naming_the_key(live):
    c = live.client
    r = c.cmd("speed", {"percent": 50, "pct": 1})
    assert not r["ok"] and "unknown key 'pct'" in r["error"] and "'percent'" in r["error"], r
    r = c.cmd("start", {"now": True})
    assert not r["ok"] and "unknown key 'now'" in r["error"] and "takes no arguments" in r["error"], r
    assert live.job.speed == 1.0 and live.job.state == "idle"
    assert parse_payload("load", b'{"plan": "p", "force": true}')[1] == \
        "load: unknown key 'force' in the payload (load takes only 'plan')"


def test_plans_only_from_the_plans_folder(tmp_path):
    root = tmp_path / "plans"
    (root / "a").mkdir(parents=True)
    (tmp_path / "outside").mkdir()
    (root / "link").symlink_to(tmp_path / "outside")
    assert plan_path("a", root) == (root / "a").resolve()  # relative: against the plans folder, not the cwd
    assert plan_path(str(root / "a"), root) == (root / "a").resolve()
    assert plan_path("a/../a", root) == (root / "a").resolve()
    for bad in ("../outside", str(tmp_path / "outside"), "link", "/etc"):
        with pytest.raises(zenoh_io.PlanError, match="outside the plans folder"):
            plan_path(bad, root)
    with pytest.raises(zenoh_io.PlanError, match="not a usable path"):
        plan_path("a\ud800", root)  # JSON can carry a lone surrogate; no file name can


def test_cmd_exits_3_when_the_service_is_alive_but_no_reply_comes(live, monkeypatch, capsys, cell):
    """README: exit 3 when no reply comes (here: the service answers too late), 1 only when a reply refuses."""
    from ductpaint.cli import main

    monkeypatch.setenv("DUCTPAINT_CREDENTIALS", "")
    argv = ["cmd", "--cell", str(cell.source), "--connect", f"tcp/127.0.0.1:{live.port}", "--json"]
    assert main([*argv[:1], "stop", *argv[1:]]) == 1  # a reply that refuses (stop in state idle)
    assert '"ok":false' in capsys.readouterr().out
    gate = threading.Event()
    answer = live.streamer.zio._answer
    monkeypatch.setattr(live.streamer.zio, "_answer", lambda *a: (gate.wait(10), answer(*a))[1])
    try:
        rc = main([*argv[:1], "status", *argv[1:], "--timeout", "1"])
    finally:
        gate.set()
    out = capsys.readouterr()
    assert rc == 3 and "sent no reply to status within 1 s" in out.err, out
    assert json.loads(out.out)["exit"] == 3
