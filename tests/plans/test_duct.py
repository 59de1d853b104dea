"""The duct model: the reference geometry, frames, sections, locate/inside/mesh, and refused duct files."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ductpaint.plans.duct import TWO_PI, load_duct, parse_duct
from ductpaint.plans.errors import PlanError
from tests.plans.p1_ducts import DUCT_YAML, reference_doc, straight


@pytest.fixture(scope="module")
def duct():
    return load_duct(DUCT_YAML)


def test_reference_duct_dimensions(duct):
    assert 2.9 <= duct.length_m <= 3.1
    th = np.linspace(0, TWO_PI, 360, endpoint=False)
    np.testing.assert_allclose(duct.radius(0.0, th)[0], 0.4)  # inlet circle of 0.8 m
    out = duct.section(duct.length_m, 720)
    p, _, n, b = duct.frame(duct.length_m)
    u, v = (out - p) @ b, (out - p) @ n
    assert 0.72 <= u.max() - u.min() <= 0.78
    assert 0.58 <= v.max() - v.min() <= 0.63
    assert duct.centre(duct.length_m)[2] == pytest.approx(0.35, abs=1e-9)  # the S-offset
    np.testing.assert_allclose(duct.frame(duct.length_m)[1], [1, 0, 0], atol=1e-12)  # outlet parallel


def test_frames_are_orthonormal_and_follow_the_centreline(duct):
    s = np.linspace(0.0, duct.length_m, 301)
    _, t, n, b = duct.frame(s)
    for a in (t, n, b):
        np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.sum(t * n, axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(t, n), b, atol=1e-12)
    h = 1e-5
    dp = (duct.centre(s[1:-1] + h) - duct.centre(s[1:-1] - h)) / (2 * h)
    np.testing.assert_allclose(dp, t[1:-1], atol=1e-6)  # arc-length parametrised, t = dp/ds
    dt = (duct.frame(s[1:-1] + h)[1] - duct.frame(s[1:-1] - h)[1]) / (2 * h)
    np.testing.assert_allclose(dt, duct.centreline_curvature(s[1:-1])[:, None] * n[1:-1], atol=1e-5)


def test_curvature_is_continuous(duct):
    s = np.linspace(0.0, duct.length_m, 30001)
    k = duct.centreline_curvature(s)
    assert np.max(np.abs(np.diff(k))) < 1e-3  # no jumps where the straights meet the S
    assert 0.2 < np.max(np.abs(k)) < 0.35


def test_wall_normal_and_curvature(duct):
    s = np.linspace(0.0, duct.length_m, 13)[:, None]
    th = np.linspace(0, TWO_PI, 48, endpoint=False)[None, :]
    N = duct.wall_normal(s, th)
    xs, xt = duct.wall_tangents(s, th)
    np.testing.assert_allclose(np.sum(N * xs, -1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.sum(N * xt, -1), 0.0, atol=1e-12)
    X = duct.wall_point(s, th)
    assert np.all(np.sum(N * (duct.centre(s[:, 0])[:, None, :] - X), -1) > 0)  # inward
    np.testing.assert_allclose(duct.wall_curvature(0.0, th), 2.5, rtol=1e-6)  # 1 / 0.4 m on the inlet
    np.testing.assert_allclose(duct.wall_normal_at(X.reshape(-1, 3)), N.reshape(-1, 3), atol=1e-9)
    np.testing.assert_allclose(duct.wall_curvature_at(X.reshape(-1, 3)),
                               duct.wall_curvature(s, th).reshape(-1), atol=1e-6)
    # on the outlet: 1/ρ on each fillet, (nearly) 0 on the straight edges
    th_out = np.linspace(0, TWO_PI, 4096, endpoint=False)
    k = duct.wall_curvature(duct.length_m, th_out)
    radii = duct.outlet.radii
    for r in radii:
        assert np.any(np.abs(k - 1 / r) < 0.02)
    assert np.sum(np.abs(k) < 0.02) > 300  # the edges: curvature radius beyond 50 m (< 0.1 mm of sag)
    assert np.max(np.abs(np.diff(k))) < 0.1  # fillets blend into the edges: no jumps in curvature


def test_locate_and_inside(duct):
    s = np.linspace(0.05, duct.length_m - 0.05, 23)
    th = np.linspace(0, TWO_PI, 23)
    X = duct.wall_point(s, th)
    np.testing.assert_allclose(duct.locate(X), s, atol=1e-9)
    c = duct.centre(s)
    inner = c + 0.9 * (X - c)
    outer = c + 1.1 * (X - c)
    np.testing.assert_allclose(duct.locate(inner), s, atol=1e-9)
    assert duct.inside(inner).all()
    assert not duct.inside(outer).any()
    assert not duct.inside(np.array([[-0.1, 0, 0], [duct.centre(duct.length_m)[0] + 0.1, 0, 0.35]])).any()
    assert duct.locate(np.array([-0.5, 0.0, 0.0])) == pytest.approx(-0.5)  # before the inlet
    assert duct.inside(c, margin_m=0.2).all()


def test_mesh_lies_on_the_wall_with_inward_normals(duct):
    v, tri = duct.mesh(ds_m=0.05, m=64)
    assert tri.shape[1] == 3 and tri.max() < len(v)
    s, th, rho = duct.wall_coords(v)
    np.testing.assert_allclose(rho, duct.radius(s, th)[0], atol=1e-9)
    nrm = np.cross(v[tri[:, 1]] - v[tri[:, 0]], v[tri[:, 2]] - v[tri[:, 0]])
    cen = v[tri].mean(axis=1)
    assert np.all(np.sum(nrm * (duct.centre(duct.locate(cen)) - cen), axis=1) > 0)


def test_section_is_closed_and_simple(duct):
    for s in (0.0, 1.0, 2.0, duct.length_m):
        pts = duct.section(s, 256)
        p, _, n, b = duct.frame(s)
        ang = np.unwrap(np.arctan2((pts - p) @ n, (pts - p) @ b))
        assert np.all(np.diff(ang) > 0)  # star-shaped about the centre: no self-intersection
        assert duct.perimeter(s) == pytest.approx(
            np.sum(np.linalg.norm(np.roll(pts, -1, 0) - pts, axis=1)), rel=1e-3)


def test_straight_duct_is_a_cylinder():
    d = straight(0.4, 2.0)
    assert d.length_m == pytest.approx(2.0)
    pts = d.section(1.0, 100)
    np.testing.assert_allclose(np.linalg.norm(pts[:, 1:] - d.centre(1.0)[1:], axis=1), 0.4, atol=1e-9)


# --- refused files ------------------------------------------------------------------------------------------


def _refused(doc, match):
    with pytest.raises(PlanError, match=match):
        parse_duct(doc, "bad.yaml")


def _with(path, value):
    doc = reference_doc()
    node = doc
    for k in path[:-1]:
        node = node[k]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


_DELETE = object()


@pytest.mark.parametrize(("path", "value", "match"), [
    (("colour",), "red", r"bad.yaml: colour: unknown key"),
    (("centreline", "offset_m"), _DELETE, r"centreline.offset_m: missing key"),
    (("centreline", "bend_length_m"), "long", r"centreline.bend_length_m: expected a number"),
    (("centreline", "bend_length_m"), -1.0, r"centreline.bend_length_m: must be > 0"),
    (("inlet", "diameter_m"), 0.0, r"inlet.diameter_m: must be > 0"),
    (("outlet", "corners_m"), [[0.4, -0.3], [-0.4, 0.3], [0.4, 0.3], [-0.4, -0.3]],
     r"outlet.corners_m: the corners do not form a convex quadrangle"),
    (("outlet", "corners_m"), [[0.4, -0.3], [0.4, 0.3], [-0.4, 0.3]], r"expected a list of 4 corner points"),
    (("outlet", "corners_m"), [[1.4, 1.0], [2.4, 1.0], [2.4, 2.0], [1.4, 2.0]], r"not inside the outlet"),
    (("outlet", "corner_radii_m"), [0.35, 0.35, 0.2, 0.2], r"outlet.corner_radii_m: the fillets of corners"),
    (("outlet", "corner_radii_m"), [0.19, 0.22, 0.2], r"expected 4 numbers"),
    (("morph", "end_m"), 9.0, r"morph.end_m: need 0 <= start_m < end_m"),
    (("outlet", "blend_m"), 0.5, r"outlet.blend_m: must be <= 0.1"),
])
def test_bad_duct_files_are_refused(path, value, match):
    _refused(_with(path, value), match)


def test_clockwise_corners_are_the_same_duct():
    doc = reference_doc()
    doc["outlet"]["corners_m"] = doc["outlet"]["corners_m"][::-1]
    doc["outlet"]["corner_radii_m"] = doc["outlet"]["corner_radii_m"][::-1]
    a, b = parse_duct(reference_doc(), "a"), parse_duct(doc, "b")
    th = np.linspace(0, TWO_PI, 100)
    np.testing.assert_allclose(a.radius(a.length_m, th)[0], b.radius(b.length_m, th)[0], atol=1e-12)


def test_a_folding_centreline_is_refused():
    doc = reference_doc()
    doc["centreline"].update(bend_length_m=1.0, offset_m=0.6)
    doc["morph"] = {"start_m": 0.2, "end_m": 1.2}
    _refused(doc, r"centreline: the centreline folds at s = .* lengthen the bend")


def test_sections_too_small_for_the_standoff_are_refused():
    _refused(_with(("outlet", "corner_radii_m"), [0.10, 0.22, 0.2, 0.24]), r"too tight for the standoff 0.16 m")
    _refused(_with(("inlet", "diameter_m"), 0.40), r"too tight for the standoff|too small for the standoff")
    doc = reference_doc()
    with pytest.raises(PlanError, match=r"standoff 0\.3 m"):
        parse_duct(doc, "ref.yaml", standoff_m=0.3)


def test_unreadable_files(tmp_path):
    with pytest.raises(PlanError, match="cannot read"):
        load_duct(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(PlanError, match=r"bad.yaml:\d+:\d+: not valid YAML: [^\n]+$"):
        load_duct(bad)
    bad.write_text("- just\n- a list\n")
    with pytest.raises(PlanError, match=r"bad.yaml: \(top level\): expected a mapping"):
        load_duct(bad)


_LEAVES = [("centreline", "inlet_straight_m"), ("centreline", "bend_length_m"), ("centreline", "offset_m"),
           ("inlet", "diameter_m"), ("morph", "start_m"), ("outlet", "corner_radii_m")]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(leaf=st.sampled_from(_LEAVES),
       value=st.one_of(st.text(max_size=5), st.none(), st.booleans(), st.just(math.inf), st.just(-1.0),
                       st.lists(st.integers(), max_size=2)))
def test_mutated_files_give_a_plan_error_naming_the_key(leaf, value):
    doc = copy.deepcopy(reference_doc())
    doc[leaf[0]][leaf[1]] = value
    try:
        parse_duct(doc, "m.yaml")
    except PlanError as exc:
        assert str(exc).startswith("m.yaml: ")
    # a few mutations are still a valid duct (offset -1 m, say): then it must be a usable one
    else:
        d = parse_duct(doc, "m.yaml")
        assert d.length_m > 0


def test_yaml_round_trip_of_the_reference(tmp_path):
    p = tmp_path / "d.yaml"
    p.write_text(yaml.safe_dump(reference_doc()))
    assert load_duct(p).length_m == pytest.approx(load_duct(DUCT_YAML).length_m)


@pytest.mark.parametrize(("section", "key", "value"), [
    ("centreline", "inlet_straight_m", 1e308), ("centreline", "bend_length_m", 1e308),
    ("centreline", "offset_m", -1e308), ("inlet", "diameter_m", 1e308), ("morph", "end_m", 1e308),
    ("centreline", "outlet_straight_m", 10**400),
])
def test_huge_figures_are_refused_by_their_bounds(section, key, value):
    """1e308 once gave an OverflowError, "SVD did not converge" or minutes of work: now its bound refuses it."""
    doc = copy.deepcopy(reference_doc())
    doc[section][key] = value
    with pytest.raises(PlanError, match=rf"^m\.yaml: {section}\.{key}: must be (<=|>=|within)"):
        parse_duct(doc, "m.yaml")
