"""A family of ducts: the named members in ``config/family/`` and a seeded generator over the envelope.

    sample(n, seed, out_dir=None) -> list of duct documents (and YAML files in out_dir, when given)

Every duct is written in the documented duct format (``config/duct-s.yaml``); the generator draws each
parameter uniformly from the ranges of :mod:`ductpaint.plans.envelope` (a little inside them, so that rounding never
puts a member outside), with a rejection step for the joint bounds (steepness, length, aspect ratio, fillets
that fit on their edges). The same seed gives the same ducts.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml

from ductpaint.plans import envelope

NAMED = ("straight", "down", "steep", "narrow", "wide", "long", "asymmetric")  # config/family/<name>.yaml


def _doc(name: str, a: float, lb: float, c: float, h: float, dia: float, corners: np.ndarray,
         radii: np.ndarray, m0: float, m1: float) -> dict:
    r3 = lambda v: round(float(v), 3)  # noqa: E731 - millimetres are plenty for a duct file
    return {
        "name": name,
        "centreline": {"inlet_straight_m": r3(a), "bend_length_m": r3(lb), "outlet_straight_m": r3(c),
                       "offset_m": r3(h)},
        "inlet": {"diameter_m": r3(dia)},
        "outlet": {"corners_m": [[r3(u), r3(v)] for u, v in corners], "corner_radii_m": [r3(x) for x in radii]},
        "morph": {"start_m": r3(m0), "end_m": r3(m1)},
    }


def _draw(rng: np.random.Generator, name: str) -> dict | None:
    """One candidate duct, or None if it falls outside a joint bound."""
    B = envelope.BOUNDS
    shrink = 0.02  # draw from the inner 96 % of each range

    def u(key: str) -> float:
        lo, hi = B[key].lo, B[key].hi
        pad = shrink * (hi - lo)
        return float(rng.uniform(lo + pad, hi - pad))

    a, c = u("inlet_straight_m"), u("outlet_straight_m")
    lb = u("bend_length_m")
    h = math.copysign(1.0, rng.uniform(-1.0, 1.0)) * u("offset_abs_m") if rng.uniform() > 0.1 else 0.0
    dia = u("inlet_diameter_m")
    w, ht = u("outlet_width_m"), u("outlet_height_m")
    # an irregular quadrangle: each corner moved a little from the rectangle's
    jit = 0.03 * min(w, ht)
    corners = np.array([[w / 2, -ht / 2], [w / 2, ht / 2], [-w / 2, ht / 2], [-w / 2, -ht / 2]])
    corners = corners + rng.uniform(-jit, jit, size=(4, 2))
    lo, hi = B["corner_radius_m"].lo, B["corner_radius_m"].hi
    radii = rng.uniform(lo + shrink * (hi - lo), hi - shrink * (hi - lo), size=4)
    radii = np.minimum(radii, 0.45 * min(w, ht))  # fillets that fit on the shorter edge
    x_len = a + lb + c
    # the bounds that need no duct model first (parsing one takes a good part of a second)
    ext = np.ptp(corners, axis=0)
    cheap = {"length_x_m": x_len, "steepness": abs(h) / lb, "aspect_ratio": float(ext.max() / ext.min()),
             "outlet_width_m": float(ext[0]), "outlet_height_m": float(ext[1])}
    if any(not B[k].lo <= v <= B[k].hi for k, v in cheap.items()):
        return None
    m0 = float(rng.uniform(0.0, 0.25 * x_len))  # the morph: anywhere from a quarter of the way in to the end
    m1 = float(rng.uniform(m0 + 0.5 * (x_len - m0), x_len))  # (ducts whose wall slopes too much are redrawn)
    doc = _doc(name, a, lb, c, h, dia, corners, radii, m0, m1)
    return doc if envelope.problems_of_doc(doc) == [] else None


def sample(n: int, seed: int = 0, out_dir: str | Path | None = None) -> list[dict]:
    """``n`` duct documents spread over the envelope (the same ``seed``, the same ducts), named
    ``family-<seed>-<k>``; with ``out_dir`` each is also written there as ``<name>.yaml``."""
    rng = np.random.default_rng(seed)
    docs: list[dict] = []
    tries = 0
    while len(docs) < n:
        tries += 1
        if tries > 1000 * max(n, 1):
            raise RuntimeError("the family generator cannot draw ducts inside the envelope")
        doc = _draw(rng, f"family-{seed}-{len(docs):03d}")
        if doc is not None:
            docs.append(doc)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        for doc in docs:
            (out / f"{doc['name']}.yaml").write_text(
                f"# drawn by ductpaint.plans.family.sample(n={n}, seed={seed})\n" + yaml.safe_dump(doc, sort_keys=False))
    return docs


__all__ = ["NAMED", "sample"]
