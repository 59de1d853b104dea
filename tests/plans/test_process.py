"""Process parameters: the paper's defaults and refused process files naming the file and key."""

from __future__ import annotations

import math

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from ductpaint.plans.errors import PlanError
from ductpaint.plans.process import Process, load_process, parse_process
from tests.plans.p1_ducts import PROCESS_YAML


def test_defaults_are_the_papers_figures():
    p = load_process(None)
    assert (p.width_m, p.standoff_m, p.base_speed_m_s, p.flux_l_min) == (0.231, 0.16, 0.125, 0.17)
    assert math.degrees(p.hose_limit_rad) == pytest.approx(420.0)
    assert p.beta(0.0) == 1.0
    assert p.beta(100.0) == pytest.approx(p.efficiency[-1] / p.efficiency[0])  # held beyond the table


def test_shipped_file_equals_the_defaults():
    assert load_process(PROCESS_YAML) == Process()


def test_empty_file_gives_defaults(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("")
    assert load_process(f) == Process()


def test_explicit_interlacing_and_table(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text(yaml.safe_dump({"interlacing": {"overlap_d": 0.185, "interlacing_c": 0.4075},
                                 "transfer_efficiency": {"curvature_per_m": [0, 10], "efficiency": [0.5, 0.6]},
                                 "rings": {"method": "normal", "hose_limit_deg": 400}}))
    p = load_process(f)
    assert (p.overlap_d, p.interlacing_c, p.ring_method) == (0.185, 0.4075, "normal")
    assert p.beta(5.0) == pytest.approx(1.1)
    assert p.axis_rate_max_rad_s is None
    assert parse_process({"speed": {"axis_rate_max_rad_s": 0.5}}).axis_rate_max_rad_s == 0.5


@pytest.mark.parametrize(("doc", "match"), [
    ({"spray": {"colour": 1}}, r"p.yaml: spray.colour: unknown key"),
    ({"nozzle": {}}, r"p.yaml: nozzle: unknown key"),
    ({"spray": {"width_m": "wide"}}, r"spray.width_m: expected a number"),
    ({"spray": {"width_m": 5}}, r"spray.width_m: must be <= 1"),
    ({"spray": {"flux_l_min": 0}}, r"spray.flux_l_min: must be > 0"),
    ({"speed": {"min_m_s": 0.2, "max_m_s": 0.1}}, r"speed.max_m_s: must be greater than min_m_s"),
    ({"speed": {"base_m_s": 0.3}}, r"speed.base_m_s: must lie in \[min_m_s, max_m_s\]"),
    ({"transfer_efficiency": {"curvature_per_m": [0, 1]}}, r"give both curvature_per_m and efficiency"),
    ({"transfer_efficiency": {"curvature_per_m": [0, 1], "efficiency": [0.5]}}, r"has 1 values for 2"),
    ({"transfer_efficiency": {"curvature_per_m": [0, 2, 1], "efficiency": [0.5, 0.5, 0.5]}}, r"increase"),
    ({"transfer_efficiency": {"curvature_per_m": [1, 2], "efficiency": [0.5, 0.5]}}, r"must start at 0"),
    ({"transfer_efficiency": {"curvature_per_m": [0, 2], "efficiency": [0.5, 1.5]}}, r"shares in \(0, 1\]"),
    ({"interlacing": {"overlap_d": 0.3}}, r"set both overlap_d and interlacing_c"),
    ({"interlacing": {"overlap_d": 0.3, "interlacing_c": 0.8}}, r"interlacing.interlacing_c: must be at most"),
    ({"interlacing": {"overlap_d": 0.6, "interlacing_c": 0.1}}, r"interlacing.overlap_d: must be <= 0.5"),
    ({"interlacing": {"enabled": "yes"}}, r"interlacing.enabled: expected true or false"),
    ({"rings": {"method": "spiral"}}, r"rings.method: must be one of offset, offset-speed"),
    ({"rings": {"hose_limit_deg": 300}}, r"rings.hose_limit_deg: must be >= 360"),
    ({"rings": {"samples_per_ring": 10}}, r"rings.samples_per_ring: must be in \[36, 20000\], got 10"),
    ({"rings": {"samples_per_ring": 400.5}}, r"rings.samples_per_ring"),
    ({"coating": {"grid_m": 0.1}}, r"coating.grid_m: must be <= 0.02"),
    ({"speed": {"axis_rate_max_rad_s": 0}}, r"speed.axis_rate_max_rad_s: must be > 0"),
    ({"speed": {"axis_rate_max_rad_s": "fast"}}, r"speed.axis_rate_max_rad_s: expected a number"),
    ([1, 2], r"p.yaml: \(top level\): expected a mapping"),
])
def test_bad_process_files_are_refused(doc, match):
    with pytest.raises(PlanError, match=match):
        parse_process(doc, "p.yaml")


_KEYS = [("spray", "width_m"), ("spray", "standoff_m"), ("speed", "base_m_s"), ("speed", "max_m_s"),
         ("rings", "hose_limit_deg"), ("coating", "tolerance"), ("spray", "solids_fraction")]


@settings(max_examples=60, deadline=None)
@given(key=st.sampled_from(_KEYS),
       value=st.one_of(st.none(), st.booleans(), st.text(max_size=4), st.floats(allow_nan=True),
                       st.integers(-10**6, 10**6), st.lists(st.floats(), max_size=2)))
def test_any_bad_value_is_refused_with_its_key_or_accepted_in_range(key, value):
    doc = {key[0]: {key[1]: value}}
    try:
        p = parse_process(doc, "h.yaml")
    except PlanError as exc:
        assert str(exc).startswith(f"h.yaml: {key[0]}.{key[1]}: ") or str(exc).startswith(f"h.yaml: {key[0]}")
    else:
        assert isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        assert p.speed_min_m_s <= p.base_speed_m_s <= p.speed_max_m_s
