"""The ring journal survives a cut at any byte; scripts parse or fail with the line that is wrong."""

from __future__ import annotations

import json

import pytest

from ductpaint.service.runrecord import Journal, completed_rings, journal_line, read_journal
from ductpaint.service.script import load_script, parse_script
from ductpaint.streamer.errors import StreamerError


def _journal(tmp_path):
    j = Journal(tmp_path, {"plan": "p", "plan_sha256": "ab" * 32})
    for r in range(4):
        j.append({"kind": "ring", "ring": r, "pass": "AB"[r % 2], "complete": r != 2, "reason": None,
                  "t_start": r * 1.0, "t_end": r + 0.9})
    return j


def test_journal_round_trip_and_completed_rings(tmp_path):
    j = _journal(tmp_path)
    recs = read_journal(j.path)
    assert recs == j.records
    assert recs[0]["kind"] == "job" and recs[0]["version"] == 1
    assert completed_rings(recs) == [0, 1, 3]
    assert not (tmp_path / "journal.jsonl.tmp").exists()  # renamed into place


def test_journal_cut_at_any_byte_keeps_a_valid_prefix(tmp_path):
    j = _journal(tmp_path)
    data = j.path.read_bytes()
    lines = data.split(b"\n")[:-1]
    ends = [sum(len(x) + 1 for x in lines[: i + 1]) for i in range(len(lines))]
    cut = tmp_path / "cut.jsonl"
    for n in range(len(data) + 1):
        cut.write_bytes(data[:n])
        recs = read_journal(cut)
        complete = sum(1 for e in ends if e <= n) + (1 if n in [e - 1 for e in ends] else 0)
        assert recs == j.records[: len(recs)]
        assert len(recs) == complete  # every whole record, and a last one whose newline was cut


def test_journal_ignores_a_damaged_line_and_everything_after(tmp_path):
    j = _journal(tmp_path)
    lines = j.path.read_text().splitlines()
    obj = json.loads(lines[2])
    obj["complete"] = not obj["complete"]  # flipped, CRC no longer matches
    lines[2] = json.dumps(obj, sort_keys=True, separators=(",", ":"))
    j.path.write_text("\n".join(lines) + "\n")
    assert read_journal(j.path) == j.records[:2]
    assert read_journal(tmp_path / "missing.jsonl") == []
    assert journal_line({"a": 1}).endswith("\n")


def test_script_text_and_yaml(tmp_path):
    steps = parse_script("# a run\n30 pause\n35 resume\n60 speed 50\n")
    assert [(s.t, s.verb, s.args) for s in steps] == [(30.0, "pause", {}), (35.0, "resume", {}),
                                                      (60.0, "speed", {"percent": 50.0})]
    y = tmp_path / "s.yaml"
    y.write_text("- {t: 2, cmd: stop}\n- {t: 1, cmd: speed, percent: 80}\n")
    assert [(s.t, s.verb) for s in load_script(y)] == [(1.0, "speed"), (2.0, "stop")]


@pytest.mark.parametrize("text, where", [
    ("30 fly\n", ":1: unknown command 'fly'"),
    ("pause\n", ":1: expected '<seconds> <command>"),
    ("10 pause\nx resume\n", ":2: time 'x' is not a number"),
    ("10 speed\n", ":1: speed needs a percentage"),
    ("10 speed 200\n", ":1: speed 200 % is outside"),
    ("10 pause now\n", ":1: pause takes no argument"),
    ("-5 pause\n", ":1: time '-5' must be a number of seconds in [0, 86400]"),
    ("nan pause\n", ":1: time 'nan' must be a number of seconds in [0, 86400]"),
    ("- {t: 1}\n", "item 0.cmd: missing key"),
    ("- 3\n", "item 0: expected a mapping, got a number (3)"),
    ("- {t: 1, cmd: stop, when: now}\n", "item 0.when: unknown key"),
    ("- {t: 1, cmd: stop, tt: 2}\n", "item 0.tt: unknown key (did you mean 't'?)"),
    ("- {t: true, cmd: stop}\n", "item 0.t: expected a number, got a boolean (True)"),
    ("- {t: 1.0e+308, cmd: stop}\n", "item 0.t: must be <= 86400"),
    ("- {t: 1, cmd: pause, percent: 50}\n", "item 0.percent: pause takes no percent"),
    ("- [\n", "run.txt:2:1: not valid YAML"),
    ("[" * 20000, "nest"),  # libyaml: "exceeded maximum nesting depth"; pure Python: "nested more than"
])
def test_script_errors_name_the_line(text, where):
    with pytest.raises(StreamerError, match=None) as exc:
        parse_script(text, "run.txt")
    assert where in str(exc.value) and "run.txt" in str(exc.value)


def test_missing_script_file(tmp_path):
    with pytest.raises(StreamerError, match="cannot read the script"):
        load_script(tmp_path / "nope.txt")


@pytest.mark.parametrize("bad", [b'{"kind": "ring", "ring": NaN, "crc": 1}', b'{"t": Infinity, "crc": 1}',
                                 b'{"ring": ' + b"9" * 5000 + b', "crc": 1}', b"[" * 50_000])
def test_journal_stops_at_a_line_no_writer_of_ours_makes(tmp_path, bad):
    """NaN, inf, a number too long to read, nesting too deep: damage, read as the end of the valid prefix (the
    report and a resume after a crash both read the journal; before, NaN raised out of the CRC check)."""
    j = _journal(tmp_path)
    lines = j.path.read_bytes().split(b"\n")
    j.path.write_bytes(b"\n".join([*lines[:2], bad, *lines[2:]]))
    assert read_journal(j.path) == j.records[:2]
