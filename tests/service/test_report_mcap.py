"""``ductpaint report RUN_DIR --mcap OUT.mcap``: a real demo record as MCAP, read back with the ``mcap`` reader
and checked against the record; a damaged record gives the MCAP of what could be read; bad input is one line."""

from __future__ import annotations

import datetime as dt
import json
import shutil
from collections import defaultdict
from itertools import accumulate
from pathlib import Path

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from ductpaint.cli import main
from ductpaint.plans.planfile import load_plan
from ductpaint.service.mcaprecord import TOPICS
from ductpaint.service.runrecord import JOURNAL, journal_line, read_journal
from tests.fuzz.records import FILES, HOWS, damage_record, short_demo_record


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    """The run record of a short demo (a synthetic plan of one ring, virtual time, stopped at 4 s of plan)."""
    return short_demo_record(tmp_path_factory.mktemp("rec"), "--until", "4")


@pytest.fixture(scope="module")
def small_record(record, tmp_path_factory):
    """That record with its first 2000 CAN frames only (the damage tests convert it many times)."""
    folder = tmp_path_factory.mktemp("small") / "run"
    shutil.copytree(record, folder)
    lines = (folder / "can.log").read_bytes().split(b"\n")
    (folder / "can.log").write_bytes(b"\n".join(lines[:2000]) + b"\n")
    return folder


def _lines(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_bytes().split(b"\n") if x.strip()]


def _strict(data: bytes):
    """JSON as a browser parses it: NaN and Infinity are not JSON."""
    def refuse(name):
        raise ValueError(name)
    return json.loads(data, parse_constant=refuse)


def _read(path: Path):
    """Per topic: the channel's encodings and schema, and the (log time, message) list."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {c.topic: (c.message_encoding, summary.schemas[c.schema_id]) for c in summary.channels.values()}
        messages = defaultdict(list)
        for _, channel, m in reader.iter_messages(log_time_order=False):
            messages[channel.topic].append((m.log_time, _strict(m.data)))
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    return channels, messages, meta


def _mcap(capsys, folder: Path, out: Path, *more: str):
    rc = main(["report", str(folder), "--mcap", str(out), *more])
    o, e = capsys.readouterr()
    return rc, o, e


def test_the_mcap_holds_every_line_frame_and_the_plan(record, tmp_path, capsys):
    out = tmp_path / "run.mcap"
    rc, o, err = _mcap(capsys, record, out, "--json")
    assert rc == 0, err
    result = json.loads(o)
    assert result["ok"] and result["file"] == str(out) and result["skipped"] == [] and result["notes"] == []
    channels, messages, meta = _read(out)

    assert set(channels) == set(TOPICS)
    for topic, (encoding, schema) in channels.items():
        assert encoding == "json" and schema.encoding == "jsonschema", topic
        assert json.loads(schema.data)["type"] == "object" and schema.name.startswith("ductpaint."), topic

    states, events = _lines(record / "state.jsonl"), _lines(record / "events.jsonl")
    with can.CanutilsLogReader(str(record / "can.log")) as reader:
        frames = list(reader)
    assert len(states) > 10 and len(frames) > 1000 and any(e["kind"] == "gun" for e in events)
    counts = {t: len(m) for t, m in messages.items()}
    assert counts == {"/ductpaint/state": len(states), "/ductpaint/events": len(events),
                      "/ductpaint/joints": len(states), "/ductpaint/gun": sum(e["kind"] == "gun" for e in events),
                      "/ductpaint/can": len(frames), "/ductpaint/plan": 1}
    assert result["channels"] == counts

    for topic, ms in messages.items():  # log times never go back on a channel
        times = [t for t, _ in ms]
        assert times == sorted(times), topic
    header = read_journal(record / JOURNAL)[0]
    start = int(dt.datetime.fromisoformat(header["started"]).timestamp()) * 10**9
    assert [m for _, m in messages["/ductpaint/state"]] == states  # each line as it is
    assert [t for t, _ in messages["/ductpaint/state"]] == [start + round(s["t"] * 1e9) for s in states]
    assert [m for _, m in messages["/ductpaint/events"]] == events
    # a frame stamped before the one before it (a received frame's bus stamp) is logged at that one's time
    assert [t for t, _ in messages["/ductpaint/can"]] == list(accumulate((round(f.timestamp * 1e9) for f in frames),
                                                                         max))
    assert [m["timestamp"] for _, m in messages["/ductpaint/can"]] == [f.timestamp for f in frames]
    f0, (_, c0) = frames[0], messages["/ductpaint/can"][0]
    assert (c0["id"], c0["data"], c0["rx"], c0["dlc"]) == (f0.arbitration_id, list(f0.data), f0.is_rx, f0.dlc)

    plan = load_plan(header["plan_dir"])
    names = list(plan.joint_names)
    _, j = messages["/ductpaint/joints"][len(states) // 2]
    s = states[len(states) // 2]
    assert j["commanded"] == dict(zip(names, s["q_cmd"], strict=True))
    assert j["actual"] == dict(zip(names, s["q_act"], strict=True))
    assert j["following_error"][names[0]] == pytest.approx(s["q_cmd"][0] - s["q_act"][0])
    gun = [m for _, m in messages["/ductpaint/gun"]]
    assert [g["on"] for g in gun] == [e["on"] for e in events if e["kind"] == "gun"]
    assert gun[0]["valve_t"] == pytest.approx(gun[0]["t"] + header["valve_delays_s"][0])
    ((t_plan, p),) = messages["/ductpaint/plan"]
    assert t_plan == start and p["name"] == plan.name and p["t"] == plan.t.tolist()
    assert p["q"][names[2]] == plan.q[:, 2].tolist() and len(p["rings"]) == len(plan.rings) == 1
    assert meta["ductpaint.run_record"]["started"] == header["started"]

    rc, o, _ = _mcap(capsys, record, tmp_path / "text.mcap")  # the text output: one line per channel
    assert rc == 0 and f"/ductpaint/can: {len(frames)} messages" in o.splitlines()


def test_a_damaged_record_gives_what_could_be_read_and_names_the_rest(small_record, tmp_path, capsys):
    record = small_record
    folder = tmp_path / "run"
    shutil.copytree(record, folder)
    for name, line in (("state.jsonl", b'{"t": 0.5, "q_cmd": [1, 2'), ("events.jsonl", b'{"t": NaN, "kind": "x"}'),
                       ("can.log", b"(17x) can0 zzz#00 T")):
        lines = (folder / name).read_bytes().split(b"\n")
        (folder / name).write_bytes(b"\n".join([*lines[:5], line, *lines[5:]]))
    out = tmp_path / "run.mcap"
    rc, o, err = _mcap(capsys, folder, out, "--json")
    assert rc == 0, err
    result = json.loads(o)
    assert [s.split(":")[:2] for s in result["skipped"]] == [["state.jsonl", "6"], ["events.jsonl", "6"],
                                                             ["can.log", "6"]]
    _, messages, _ = _read(out)
    assert len(messages["/ductpaint/state"]) == len(_lines(record / "state.jsonl"))
    assert len(messages["/ductpaint/events"]) == len(_lines(record / "events.jsonl"))
    with can.CanutilsLogReader(str(record / "can.log")) as reader:
        assert len(messages["/ductpaint/can"]) == sum(1 for _ in reader)

    rc, o, _ = _mcap(capsys, folder, out)  # and the text output says so
    assert rc == 0 and "skipped can.log:6: not a candump line" in " ".join(o.splitlines())


def test_times_outside_what_mcap_can_hold_are_damage(small_record, tmp_path, capsys):
    folder = tmp_path / "run"
    shutil.copytree(small_record, folder)
    records = read_journal(folder / JOURNAL)
    records[0]["started"] = "9999-12-31T23:59:59+00:00"  # past MCAP's unsigned 64-bit nanoseconds (2554)
    (folder / JOURNAL).write_text("".join(journal_line(r) for r in records))
    lines = (folder / "can.log").read_bytes().split(b"\n")
    (folder / "can.log").write_bytes(b"\n".join([*lines[:2], b"(99999999999.000000) can0 080# T", *lines[2:]]))
    rc, o, err = _mcap(capsys, folder, tmp_path / "run.mcap", "--json")
    assert rc == 0, err
    result = json.loads(o)
    assert result["skipped"] == ["can.log:3: time stamp 99999999999.0 is not a time"]
    assert result["notes"] == ["the journal header has no usable start time: job time is logged from the epoch"]
    _, messages, _ = _read(tmp_path / "run.mcap")
    assert [t for t, _ in messages["/ductpaint/state"]] == [round(s["t"] * 1e9) for s in _lines(folder / "state.jsonl")]


@given(name=st.sampled_from((*FILES, "can.log")), how=st.sampled_from(HOWS), pos=st.integers(0, 10**6),
       value=st.sampled_from([float("nan"), -1.0, 1e400, "x", None, [1, 2], True]), junk=st.binary(max_size=40))
@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_any_damage_gives_an_mcap_or_one_line(small_record, tmp_path, capsys, name, how, pos, value, junk):
    record = small_record
    folder = tmp_path / "run"
    shutil.rmtree(folder, ignore_errors=True)
    shutil.copytree(record, folder)
    if (folder / name).exists():
        damage_record(folder, name, how, pos, value, junk)
    out = tmp_path / "run.mcap"
    rc, _, err = _mcap(capsys, folder, out, "--json")
    if rc != 0:
        assert rc == 2 and len(err.strip().splitlines()) == 1, err
        return
    _, messages, _ = _read(out)  # every message is plain JSON (no NaN), log times never go back
    for topic, ms in messages.items():
        times = [t for t, _ in ms]
        assert times == sorted(times), topic


@pytest.mark.parametrize(("make", "message"), [
    (lambda tmp: (tmp / "nowhere", tmp / "o.mcap"), "no such run folder"),
    (lambda tmp: ((tmp / "empty").mkdir() or tmp / "empty", tmp / "o.mcap"), "not a run folder (no state.jsonl)"),
    (lambda tmp: (None, (tmp / "a-file").write_text("x") and tmp / "a-file" / "o.mcap"), "Not a directory"),
])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(record, tmp_path, capsys, make, message):
    folder, out = make(tmp_path)
    rc, o, err = _mcap(capsys, folder or record, out)
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and message in lines[0] and o == "", err
    assert not out.exists() and not list(tmp_path.glob("**/*.tmp"))
    if folder is None:
        assert "o.mcap:" in lines[0] and ".tmp" not in lines[0]  # names the file asked for, not a temporary
