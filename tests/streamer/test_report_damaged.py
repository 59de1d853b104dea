"""``ductpaint report`` reads any record it is given: it refuses in one line (exit 2), or it reports what it
can and names each line it skipped; NaN never reaches its JSON. Damaged copies of one real demo record."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from ductpaint.cli import main
from ductpaint.service.runrecord import JOURNAL, journal_line, read_journal
from tests.fuzz.records import FILES, HOWS, damage_record, short_demo_record


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    """A real run record of a short demo, with the journal saying real time and a cycles.npz beside it."""
    folder = short_demo_record(tmp_path_factory.mktemp("rec"))
    _rewrite_header(folder, mode="realtime")
    np.savez(folder / "cycles.npz", compute_s=np.full(50, 2e-4), late_s=np.full(50, 5e-5), period_s=np.array(0.004))
    return folder


@pytest.fixture
def no_rendering(monkeypatch):
    """The figures are laid out but not rendered (PNG rendering is most of a report's time; the values it
    would draw are the checked ones the report's JSON holds)."""
    from matplotlib.figure import Figure

    monkeypatch.setattr(Figure, "savefig", lambda self, path, **kw: Path(path).write_bytes(b""))
    monkeypatch.setattr(Figure, "tight_layout", lambda self, **kw: None)


def _refusal(out: str) -> bool:
    """--json on a refusal: one JSON object on stdout saying ok false (the CLI's convention), no report."""
    (line,) = out.splitlines()
    return json.loads(line)["ok"] is False


def _rewrite_header(folder: Path, **fields) -> None:
    records = read_journal(folder / JOURNAL)
    records[0].update(fields)
    (folder / JOURNAL).write_text("".join(journal_line(r) for r in records))


def _copy(record: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "run"
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(record, dst, ignore=shutil.ignore_patterns("report"))
    return dst


def _report(capsys, folder: Path, *more: str):
    rc = main(["report", str(folder), "--json", "--out", str(folder / "report"), *more])
    out, err = capsys.readouterr()
    return rc, out, err


def _ok(capsys, folder):
    rc, out, err = _report(capsys, folder)
    assert rc == 0, err
    lines = out.splitlines()
    assert len(lines) == 1
    return json.loads(lines[0])  # the standard parser refuses no NaN; emit_json refuses them


def _set_line(path: Path, index: int, obj_or_bytes) -> None:
    lines = path.read_bytes().split(b"\n")
    lines[index] = obj_or_bytes if isinstance(obj_or_bytes, bytes) else json.dumps(obj_or_bytes).encode()
    path.write_bytes(b"\n".join(lines))


def _state(path: Path, index: int) -> dict:
    return json.loads(path.read_bytes().split(b"\n")[index])


def test_the_undamaged_record_reports_with_nothing_skipped(record, tmp_path, capsys):
    rep = _ok(capsys, _copy(record, tmp_path))
    assert rep["skipped"] == [] and rep["figures"]["cycle_ms"]["compute"]["p50"] == pytest.approx(0.2)


@pytest.mark.parametrize(("line", "damage", "reason"), [
    (3, b"\xff\xfe{not utf-8", "state.jsonl:4: not UTF-8 text"),
    (3, {"q_cmd": "x"}, "state.jsonl:4: t is not a number"),
    (3, "short q_cmd", "state.jsonl:4: q_cmd is not 10 numbers"),
    (3, "string q_cmd", "state.jsonl:4: q_cmd is not 10 numbers"),
    (3, "string t", "state.jsonl:4: t is not a number"),
    (3, "bool t", "state.jsonl:4: t is not a number"),
    (3, "nan q_act", "state.jsonl:4: q_act is not 10 numbers"),
    (3, "huge q_act", "state.jsonl:4: q_act is not 10 numbers"),
    (3, "t back", "state.jsonl:4: t "),
    (3, "string rate", "state.jsonl:4: rate is not a number"),
    (3, b"[" * 20000, "state.jsonl:4: not a JSON line"),
])
def test_a_damaged_state_line_is_skipped_and_named(record, tmp_path, capsys, no_rendering, line, damage, reason):
    folder = _copy(record, tmp_path)
    path = folder / "state.jsonl"
    s = _state(path, line)
    if isinstance(damage, str):
        s = {**s}
        kind = damage
        if kind == "short q_cmd":
            s["q_cmd"] = s["q_cmd"][:3]
        elif kind == "string q_cmd":
            s["q_cmd"] = "0,0,0"
        elif kind == "string t":
            s["t"] = "1.0"
        elif kind == "bool t":
            s["t"] = True
        elif kind == "nan q_act":
            s["q_act"] = [float("nan")] * 10
        elif kind == "huge q_act":
            s["q_act"] = [1e308] * 10
        elif kind == "t back":
            s["t"] = -1.0
        elif kind == "string rate":
            s["rate"] = "fast"
        damage = json.dumps(s).encode()  # NaN as JSON's NaN token, as Python writes it
    _set_line(path, line, damage)
    rep = _ok(capsys, folder)
    assert any(x.startswith(reason) for x in rep["skipped"]), rep["skipped"]
    lines = [x for x in (record / "state.jsonl").read_bytes().split(b"\n") if x.strip()]
    assert len(rep["skipped"]) == 1 and rep["figures"]["states"] == len(lines) - 1


def test_damaged_events_header_and_cycles_are_named(record, tmp_path, capsys, no_rendering):
    folder = _copy(record, tmp_path)
    events = folder / "events.jsonl"
    n = next(i for i, raw in enumerate(events.read_bytes().split(b"\n")) if b'"kind":"gun"' in raw)
    _set_line(events, n, {"kind": "gun", "t": "soon", "on": True, "plan_time": 1.0})
    _rewrite_header(folder, plan_dir=["a", "b"], valve_delays_s="fast")
    (folder / "cycles.npz").write_bytes(b"")
    rep = _ok(capsys, folder)
    assert f"events.jsonl:{n + 1}: gun event: t is not a number within ±1e+07" in rep["skipped"]
    assert any(x.startswith("journal.jsonl:1: plan_dir") for x in rep["skipped"])
    assert any(x.startswith("journal.jsonl:1: valve_delays_s") for x in rep["skipped"])
    assert rep["figures"]["cycle_ms"]["note"].startswith("cycles.npz cannot be read")
    assert rep["figures"]["coating"]["skipped"] == "no plan: the journal names no plan folder"


@pytest.mark.parametrize("cycles", [
    {"compute_s": np.array([1e-4, np.nan]), "late_s": np.zeros(2), "period_s": np.array(0.004)},
    {"compute_s": np.zeros(3), "late_s": np.zeros(2), "period_s": np.array(0.004)},
    {"compute_s": np.zeros(3)},
    {"compute_s": np.array(["a"]), "late_s": np.array(["b"]), "period_s": np.array(0.004)},
])
def test_unusable_cycle_times_are_a_note(record, tmp_path, capsys, no_rendering, cycles):
    folder = _copy(record, tmp_path)
    np.savez(folder / "cycles.npz", **cycles)
    rep = _ok(capsys, folder)
    assert rep["figures"]["cycle_ms"]["note"].startswith("cycles.npz")


def test_a_journal_that_is_a_folder(record, tmp_path, capsys, no_rendering):
    folder = _copy(record, tmp_path)
    (folder / JOURNAL).unlink()
    (folder / JOURNAL).mkdir()
    rep = _ok(capsys, folder)
    assert rep["skipped"][0].startswith("journal.jsonl: cannot read: Is a directory")


def test_text_output_names_the_skipped_lines(record, tmp_path, capsys):
    folder = _copy(record, tmp_path)
    _set_line(folder / "state.jsonl", 2, b"\xff")
    assert main(["report", str(folder)]) == 0
    assert "skipped state.jsonl:3: not UTF-8 text" in capsys.readouterr().out.splitlines()


@pytest.mark.parametrize(("make", "message"), [
    (lambda f: (f / "state.jsonl").write_bytes(b"\xff\n" * 5), "fewer than 2 state records: nothing to plot (5 lines"),
    (lambda f: ((f / "state.jsonl").unlink(), (f / "state.jsonl").mkdir()), "not a run folder (no state.jsonl)"),
    (lambda f: shutil.rmtree(f), "no such run folder"),
])
def test_unusable_records_are_refused_in_one_line(record, tmp_path, capsys, make, message):
    folder = _copy(record, tmp_path)
    make(folder)
    rc, out, err = _report(capsys, folder)
    assert rc == 2 and _refusal(out) and err.count("\n") == 1 and message in err and "Traceback" not in err


# --- fuzz: random damage to the record's files ---------------------------------------------------------------

_VALUES = st.one_of(st.none(), st.booleans(), st.integers(-10**400, 10**400), st.floats(allow_nan=True),
                    st.text(max_size=5), st.lists(st.floats(), max_size=12))


@st.composite
def damage(draw):
    name = draw(st.sampled_from(FILES))
    how = draw(st.sampled_from(HOWS))
    return name, how, draw(st.integers(0, 10**9)), draw(_VALUES), draw(st.binary(max_size=40))


@settings(max_examples=30, deadline=None, phases=[Phase.explicit, Phase.reuse, Phase.generate],
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(damage())
def test_fuzz_report_never_raises(record, tmp_path, capsys, no_rendering, d):
    folder = _copy(record, tmp_path)
    damage_record(folder, *d)
    rc, out, err = _report(capsys, folder)
    assert "Traceback" not in err
    if rc == 0:
        assert len(out.splitlines()) == 1
        json.loads(out)
        json.loads((folder / "report" / "report.json").read_text(), parse_constant=_no_constant)
    else:
        assert rc == 2 and _refusal(out) and err.count("\n") == 1, err


def _no_constant(name: str):
    raise AssertionError(f"report.json holds {name}")
