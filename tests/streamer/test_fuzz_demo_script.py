"""Fuzz of ``demo --script``: damaged and random scripts give one line (exit 2) or a demo that ends (exit 0 or
1, one JSON line), never a traceback or a hang. Bounded examples: the parser many, the whole demo few."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from ductpaint.cell import load_cell
from ductpaint.cli import demo, main
from ductpaint.plans.planwrite import save_plan
from ductpaint.plans.synthetic import synthetic_plan
from ductpaint.service.script import SCRIPT_VERBS, parse_script
from ductpaint.streamer.errors import StreamerError

ROOT = Path(__file__).resolve().parents[2]

_TIMES = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.integers(-5, 10**12).map(str),
                   st.sampled_from(["true", "1e308", "-0", "0x10", "nan", "", "1,5", "[1]", "{t: 1}"]))
_VERBS = st.one_of(st.sampled_from(SCRIPT_VERBS), st.sampled_from(["load", "status", "PAUSE", "", "speed:"]),
                   st.text(max_size=6))
_ARGS = st.one_of(st.just(""), st.floats(allow_nan=True).map(repr), st.text(max_size=6))


@st.composite
def script_text(draw):
    """Text scripts, YAML list scripts, or bytes of either with damage."""
    kind = draw(st.sampled_from(("text", "yaml", "junk")))
    if kind == "text":
        lines = draw(st.lists(st.tuples(_TIMES, _VERBS, _ARGS), max_size=6))
        return "\n".join(f"{t} {v} {a}".rstrip() for t, v, a in lines)
    if kind == "yaml":
        items = draw(st.lists(st.fixed_dictionaries(
            {"t": st.one_of(st.floats(allow_nan=True), st.booleans(), st.none(), st.text(max_size=4),
                            st.integers(-3, 10**9)),
             "cmd": _VERBS}, optional={"percent": st.one_of(st.floats(), st.text(max_size=3)),
                                       "extra": st.integers()}), max_size=5))
        return json.dumps(items)  # JSON is YAML
    return draw(st.one_of(st.text(max_size=60), st.just("[" * 5000), st.just("- " * 3000 + "x")))


@settings(max_examples=200, deadline=None, phases=[Phase.explicit, Phase.reuse, Phase.generate])
@given(script_text())
def test_fuzz_the_script_parser_refuses_in_one_line(text):
    try:
        steps = parse_script(text, "s.txt")
    except StreamerError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("s.txt")
        return
    for s in steps:  # what it accepts is runnable: finite times, known verbs, speeds in range
        assert s.t >= 0 and s.t < float("inf") and s.verb in SCRIPT_VERBS
        assert s.verb != "speed" or 10 <= s.args["percent"] <= 120


@pytest.fixture(scope="module")
def plan6(tmp_path_factory):
    cell = load_cell(ROOT / "config" / "cell.yaml")
    return str(save_plan(synthetic_plan(cell, duration_s=6.0, rings=1), tmp_path_factory.mktemp("p") / "plan"))


@st.composite
def runnable_script(draw):
    steps = draw(st.lists(st.tuples(st.sampled_from([0.5, 1, 2, 3, 5, 8, 20, 86_400]), st.sampled_from(SCRIPT_VERBS),
                                    st.sampled_from([10, 50, 120])), max_size=5))
    return "\n".join(f"{t:g} {v}" + (f" {p}" if v == "speed" else "") for t, v, p in steps)


@settings(max_examples=12, deadline=None, phases=[Phase.explicit, Phase.reuse, Phase.generate],
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(script=runnable_script(), until=st.sampled_from([None, "1", "4"]))
def test_fuzz_the_demo_always_ends(tmp_path_factory, capsys, monkeypatch, plan6, script, until):
    monkeypatch.setattr(demo, "horizon_s", lambda plan: 25.0)  # the horizon as such is 12 × plan + 60 s
    tmp = tmp_path_factory.mktemp("d")
    (tmp / "s.txt").write_text(script)
    rc = main(["demo", "--json", "--no-zenoh", "--plan", plan6, "--run-dir", str(tmp / "runs"),
               "--script", str(tmp / "s.txt"), *(["--until", until] if until else [])])
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    assert rc in (0, 1), err
    (line,) = out.splitlines()
    s = json.loads(line)
    assert s["job_s"] <= 25.0 + 0.01 and s["ok"] == (rc == 0)
