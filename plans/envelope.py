"""The envelope: the ducts the product promises to plan with the reference arm (docs/planner1.md).

:func:`check` runs from :func:`ductpaint.plans.duct.load_duct`, after the file's own checks and before any planning
time is spent: a duct outside a bound is refused with one line naming the bound, the duct's value and why
the bound is there. The bounds are plain numbers (``BOUNDS``), each with its reason; the family generator
(:mod:`ductpaint.plans.family`) draws from the same table, and ``bench/bench_family.py`` measures that what lies
inside plans.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ductpaint.plans.errors import PlanError


@dataclass(frozen=True)
class Bound:
    key: str
    lo: float
    hi: float
    unit: str
    what: str
    reason: str


BOUNDS: dict[str, Bound] = {b.key: b for b in (
    Bound("offset_abs_m", 0.0, 0.55, "m", "S-offset (either sign)",
          "link size against the bends' inner walls: the boom stays on the inlet axis, so the arm bends off it "
          "by the offset; the steep S (0.55 m) plans with 28 mm least clearance, 3 mm above the 25 mm minimum"),
    Bound("steepness", 0.0, 0.23, "", "S-offset / bend length",
          "the same clearance: the steep S (0.55 m over 2.4 m, 0.229) is the steepest planned; its centreline's "
          "steepest slope is 1.875 × this (23°)"),
    Bound("bend_length_m", 0.3, 3.3, "m", "bend length along the inlet axis",
          "with the straights within the reach (length below); a shorter bend at the same offset is steeper"),
    Bound("inlet_straight_m", 0.0, 0.4, "m", "inlet straight", "part of the reach (length below)"),
    Bound("outlet_straight_m", 0.0, 0.4, "m", "outlet straight", "part of the reach (length below)"),
    Bound("length_x_m", 0.3, 3.3, "m", "duct length along the inlet axis",
          "reach: 3 × 1.25 m of boom stroke from 1.9 m behind the inlet put the straight arm's nozzle 3.25 m "
          "in front of it; the outlet's rings need the boom out and the arm bent to the wall. The long duct "
          "(3.3 m) puts link5 through the wall at 1.9 m and plans with the base at 1.8 m (the fixture's "
          "behind_range_m). Below 0.3 m no ring lies between the film's 12 cm edge bands"),
    Bound("inlet_diameter_m", 0.60, 0.95, "m", "inlet diameter",
          "link size and standoff: the nozzle stands 0.16 m off the wall and the wrist (links 7–9, the gun "
          "head 0.12 m across) must turn round inside the rest; the narrow duct (0.62 m) already needs rings "
          "slowed up to 1.43× for the wrist rolls (the gun's flux range allows 3.4×). Above 0.95 m the nozzle "
          "stands more than 0.32 m off the boom axis: the wide duct (0.95 m) plans with 129 mm; not tried "
          "beyond"),
    Bound("outlet_width_m", 0.48, 0.90, "m", "outlet width (across, u)",
          "as the inlet diameter, for the quadrangle's extent (narrow: 0.58 × 0.48 m, wide: 0.90 × 0.80 m)"),
    Bound("outlet_height_m", 0.48, 0.90, "m", "outlet height (up, v)",
          "as the inlet diameter, for the quadrangle's extent (narrow: 0.58 × 0.48 m, wide: 0.90 × 0.80 m)"),
    Bound("aspect_ratio", 1.0, 1.30, "", "outlet aspect ratio (longer / shorter side)",
          "standoff round the ring: the nozzle's distance from the boom axis swings with the section's "
          "shape, and the bends follow it at the sweep speed; the reference (1.25) and narrow (1.21) plan, "
          "flatter sections were not tried"),
    Bound("corner_radius_m", 0.17, 0.30, "m", "outlet fillet radius",
          "standoff: the nozzle path at 0.16 m cusps below 0.168 m (0.16 / 0.95), and the spray axis swings "
          "round a tight corner faster than the wrist follows at the sweep speed; 0.30 m is the largest that "
          "fits on the smallest outlet's edges"),
    Bound("wall_slope", 0.0, 0.15, "", "wall slope against the centreline (|dr/ds|, how fast the morph changes "
          "the section)",
          "film: the ring planes and the sweep speed make up the wall pitch of a slowly changing section "
          "(0.08 in the reference, 0.11 in the steep S); not tried beyond 0.15"),
)}


def _outlet_extent(corners: np.ndarray) -> tuple[float, float]:
    return float(np.ptp(corners[:, 0])), float(np.ptp(corners[:, 1]))


def figures(duct) -> dict[str, float | list[float]]:
    """The duct's value for every bound (``corner_radius_m``: the four radii)."""
    w, h = _outlet_extent(np.asarray(duct.outlet.corners, float))
    return {
        "offset_abs_m": abs(duct.offset_m),
        "steepness": abs(duct.offset_m) / duct.bend_length_m,
        "bend_length_m": duct.bend_length_m,
        "inlet_straight_m": duct.inlet_straight_m,
        "outlet_straight_m": duct.outlet_straight_m,
        "length_x_m": duct.inlet_straight_m + duct.bend_length_m + duct.outlet_straight_m,
        "inlet_diameter_m": 2.0 * duct.inlet_radius_m,
        "outlet_width_m": w,
        "outlet_height_m": h,
        "aspect_ratio": max(w, h) / min(w, h),
        "corner_radius_m": [float(r) for r in duct.outlet.radii],
        "wall_slope": _wall_slope(duct),
    }


def _wall_slope(duct) -> float:
    s = np.linspace(0.0, duct.length_m, 301)[:, None]
    th = np.linspace(0.0, 2.0 * np.pi, 360, endpoint=False)[None, :]
    return float(np.abs(duct.radius(s, th)[3]).max())


def problems(duct) -> list[str]:
    """One line per bound the duct breaks (empty: inside the envelope)."""
    out = []
    tol = 1e-9
    for key, value in figures(duct).items():
        b = BOUNDS[key]
        for v in (value if isinstance(value, list) else [value]):
            if not b.lo - tol <= v <= b.hi + tol:
                side = "above" if v > b.hi else "below"
                out.append(f"{b.what} {v:.3g}{' ' + b.unit if b.unit else ''} is {side} the envelope's "
                           f"[{b.lo:g}, {b.hi:g}]{' ' + b.unit if b.unit else ''} ({key}): {b.reason}")
                break
    return out


def check(duct, where: str = "") -> None:
    """Refuse a duct outside the envelope (PlanError naming the first bound it breaks)."""
    bad = problems(duct)
    if bad:
        prefix = f"{where}: " if where else ""
        more = f" (and {len(bad) - 1} more bound(s))" if len(bad) > 1 else ""
        raise PlanError(f"{prefix}outside the ducts this arm can paint: {bad[0]}{more}")


def problems_of_doc(doc: dict, standoff_m: float | None = None) -> list[str]:
    """:func:`problems` of a duct document, including the duct file's own checks (as one line)."""
    from ductpaint.plans.duct import DEFAULT_STANDOFF_M, parse_duct

    try:
        duct = parse_duct(doc, doc.get("name", "<duct>"), standoff_m or DEFAULT_STANDOFF_M)
    except PlanError as exc:
        return [str(exc)]
    return problems(duct)


__all__ = ["BOUNDS", "Bound", "check", "figures", "problems", "problems_of_doc"]
