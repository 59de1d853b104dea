"""Process parameters: spray, speeds, transfer efficiency, interlacing, rings and coating report.

Loaded from YAML (``config/process.yaml``) into a frozen :class:`Process`; every key is optional and falls
back to the paper's figures (section 4: W = 23.1 cm, standoff 16 cm, plane sweep speed 12.5 cm/s, flux
0.17 L/min, hose limit about 420°). Unknown keys, wrong types and values out of range raise
:class:`PlanError` naming the file and the key, as :mod:`ductpaint.cell.config` does. SI units throughout.

Transfer efficiency η against the peripheral wall curvature κ [1/m] (0 = flat, > 0 concave seen from the
gun): a table interpolated linearly and held constant beyond its ends. The paper gives no figures, only that
a more curved inner surface catches more paint; the default (60 % on a plane rising to 68 % at κ = 10 /m,
a 0.1 m radius) is a placeholder of the right order for an air-spray gun and must be replaced by the cell's
measured table (paper: "by experiments or simulation of computational fluid dynamics").
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ductpaint.plans._reader import Reader, read_yaml
from ductpaint.plans.errors import PlanError

RING_METHODS = ("offset", "offset-speed", "parallel", "parallel-speed", "normal", "normal-speed")


@dataclass(frozen=True)
class Process:
    """Everything the task planner needs besides the duct. Lengths m, speeds m/s, flux L/min, angles rad."""

    width_m: float = 0.231  # spray pattern width W, across the stroke
    pattern_length_m: float = 0.06  # spray pattern length along the stroke (elliptical pattern)
    standoff_m: float = 0.16  # nozzle to wall along the spray axis
    flux_l_min: float = 0.17  # paint flux while the gun is on
    solids_fraction: float = 0.3  # ζ, volume fraction of solids (only scales the absolute film)
    # the spray axis may leave the wall normal by this much, across the stroke, to make up a ring's curvature
    # within the wall (plans/tasks.py spray_pose); 0: always on the normal (the paper's rule)
    tilt_max_rad: float = math.radians(5.0)
    base_speed_m_s: float = 0.125  # V0, sweep speed of the spray centre on a plane
    speed_min_m_s: float = 0.05  # paint sags below this
    speed_max_m_s: float = 0.20  # the gun vibrates above this
    axis_rate_max_rad_s: float | None = None  # slow a ring (and its flux) where the spray axis turns faster
    flux_following_rounds: int = 0  # rounds of curvature compensation judged by the 3-D film (plans/flux_follow.py)
    efficiency_curvature_per_m: tuple[float, ...] = (0.0, 2.5, 5.0, 10.0)
    efficiency: tuple[float, ...] = (0.60, 0.62, 0.645, 0.68)
    overlap_d: float | None = None  # D / W; None: the evenest pair (interlacing.choose_even, d ≈ 0.43)
    interlacing_c: float | None = None  # C / W; None: chosen with d
    interlacing: bool = True  # false: pass B repaints pass A's rings (c = 0)
    ring_method: str = "parallel-speed"  # plans/rings.py: parallel-speed | parallel | offset(-speed) | normal(-speed)
    hose_limit_rad: float = math.radians(420.0)
    samples_per_ring: int = 400
    transition_speed_m_s: float = 0.10  # nozzle speed on gun-off moves (entry, transitions, exit)
    entry_m: float = 0.5  # entry and exit run this far outside the duct along the centreline
    edge_band_m: float = 0.12  # coating statistics leave out this band at each end (the film tapers there)
    coating_grid_m: float = 0.002  # unrolled wall grid spacing
    tolerance: float = 0.10  # a wall point is "in tolerance" within ±10 % of the design film
    source: Path | None = field(default=None, compare=False)

    @property
    def flux_m3_s(self) -> float:
        return self.flux_l_min / 60_000.0

    def eta(self, curvature_per_m) -> np.ndarray:
        """Transfer efficiency η at peripheral wall curvature κ [1/m] (table, linear, held at the ends)."""
        return np.interp(np.asarray(curvature_per_m, float), self.efficiency_curvature_per_m, self.efficiency)

    def beta(self, curvature_per_m) -> np.ndarray:
        """β = η(κ) / η(0): the speed ratio of paper eq. 20 against a plane."""
        return self.eta(curvature_per_m) / float(self.eta(0.0))

    def design_film_m(self, pitch_m: float, passes: int = 2) -> float:
        """Dry film of ``passes`` sets of rings at wall pitch ``pitch_m`` on a plane: passes · Q ζ η0 / (V0 P)
        [m] (eq. 17 per set; the 1.0 of the coating statistics)."""
        return passes * self.flux_m3_s * self.solids_fraction * float(self.eta(0.0)) / (
            self.base_speed_m_s * pitch_m)


_SECTIONS: dict[str, set[str]] = {
    "spray": {"width_m", "pattern_length_m", "standoff_m", "flux_l_min", "solids_fraction", "tilt_max_deg"},
    "speed": {"base_m_s", "min_m_s", "max_m_s", "transition_m_s", "axis_rate_max_rad_s", "flux_following_rounds"},
    "transfer_efficiency": {"curvature_per_m", "efficiency"},
    "interlacing": {"enabled", "overlap_d", "interlacing_c"},
    "rings": {"method", "hose_limit_deg", "samples_per_ring", "entry_m"},
    "coating": {"grid_m", "edge_band_m", "tolerance"},
}


def parse_process(data: Any, file: str = "<process>") -> Process:
    """Validate a parsed process document (None or {} gives the defaults)."""
    d = Process()
    r = Reader(file, {} if data is None else data)
    r.mapping(set(_SECTIONS), set())
    kw: dict[str, Any] = {}
    s = r.sub_or_empty("spray")
    s.mapping(_SECTIONS["spray"], set())
    kw["width_m"] = s.num("width_m", d.width_m, lo=0.01, hi=1.0)
    kw["pattern_length_m"] = s.num("pattern_length_m", d.pattern_length_m, lo=0.001, hi=kw["width_m"])
    kw["standoff_m"] = s.num("standoff_m", d.standoff_m, lo=0.02, hi=0.5)
    kw["flux_l_min"] = s.num("flux_l_min", d.flux_l_min, lo=0.0, lo_open=True, hi=5.0)
    kw["solids_fraction"] = s.num("solids_fraction", d.solids_fraction, lo=0.0, lo_open=True, hi=1.0)
    kw["tilt_max_rad"] = math.radians(s.num("tilt_max_deg", math.degrees(d.tilt_max_rad), lo=0.0, hi=15.0))
    v = r.sub_or_empty("speed")
    v.mapping(_SECTIONS["speed"], set())
    kw["base_speed_m_s"] = v.num("base_m_s", d.base_speed_m_s, lo=0.0, lo_open=True, hi=2.0)
    kw["speed_min_m_s"] = v.num("min_m_s", d.speed_min_m_s, lo=0.0, lo_open=True, hi=2.0)
    kw["speed_max_m_s"] = v.num("max_m_s", d.speed_max_m_s, lo=0.0, lo_open=True, hi=2.0)
    kw["transition_speed_m_s"] = v.num("transition_m_s", d.transition_speed_m_s, lo=0.0, lo_open=True, hi=2.0)
    kw["axis_rate_max_rad_s"] = (None if v.data.get("axis_rate_max_rad_s") is None
                                 else v.num("axis_rate_max_rad_s", lo=0.0, lo_open=True, hi=20.0))
    kw["flux_following_rounds"] = v.int("flux_following_rounds", d.flux_following_rounds, lo=0, hi=5)
    if kw["speed_max_m_s"] <= kw["speed_min_m_s"]:
        raise v.fail(f"must be greater than min_m_s ({kw['speed_min_m_s']:g})", "max_m_s")
    if not kw["speed_min_m_s"] <= kw["base_speed_m_s"] <= kw["speed_max_m_s"]:
        raise v.fail(f"must lie in [min_m_s, max_m_s] = [{kw['speed_min_m_s']:g}, {kw['speed_max_m_s']:g}]",
                     "base_m_s")
    e = r.sub_or_empty("transfer_efficiency")
    e.mapping(_SECTIONS["transfer_efficiency"], set())
    if e.has("curvature_per_m") != e.has("efficiency"):
        raise e.fail("give both curvature_per_m and efficiency (a table), or neither")
    if e.has("curvature_per_m"):
        k = e.num_list("curvature_per_m", lo=0.0, hi=1000.0)
        eta = e.num_list("efficiency", lo=0.0, lo_open=True)
        if len(k) != len(eta):
            raise e.fail(f"has {len(eta)} values for {len(k)} curvatures", "efficiency")
        if any(b <= a for a, b in itertools.pairwise(k)):
            raise e.fail("curvatures must increase strictly", "curvature_per_m")
        if k[0] != 0.0:
            raise e.fail("the table must start at 0 (the plane the base speed is for)", "curvature_per_m")
        if max(eta) > 1.0:
            raise e.fail(f"efficiencies are shares in (0, 1], got {max(eta):g}", "efficiency")
        kw["efficiency_curvature_per_m"], kw["efficiency"] = tuple(k), tuple(eta)
    i = r.sub_or_empty("interlacing")
    i.mapping(_SECTIONS["interlacing"], set())
    kw["interlacing"] = i.bool("enabled", d.interlacing)
    for key in ("overlap_d", "interlacing_c"):
        if i.data.get(key, "auto") == "auto":
            kw[key] = None
        else:
            kw[key] = i.num(key, lo=0.0, hi=0.5 if key == "overlap_d" else 1.0)
    if (kw["overlap_d"] is None) != (kw["interlacing_c"] is None):
        raise i.fail("set both overlap_d and interlacing_c, or leave both on auto")
    if kw["overlap_d"] is not None and kw["interlacing_c"] > 1.0 - kw["overlap_d"]:
        raise i.fail(f"must be at most 1 - overlap_d = {1 - kw['overlap_d']:g}", "interlacing_c")
    g = r.sub_or_empty("rings")
    g.mapping(_SECTIONS["rings"], set())
    kw["ring_method"] = g.str("method", d.ring_method, choices=RING_METHODS)
    kw["hose_limit_rad"] = math.radians(g.num("hose_limit_deg", 420.0, lo=360.0, hi=1080.0))
    kw["samples_per_ring"] = g.int("samples_per_ring", d.samples_per_ring, lo=36, hi=20000)
    kw["entry_m"] = g.num("entry_m", d.entry_m, lo=0.0, hi=3.0)
    c = r.sub_or_empty("coating")
    c.mapping(_SECTIONS["coating"], set())
    kw["coating_grid_m"] = c.num("grid_m", d.coating_grid_m, lo=0.0005, hi=0.02)
    kw["edge_band_m"] = c.num("edge_band_m", d.edge_band_m, lo=0.0, hi=1.0)
    kw["tolerance"] = c.num("tolerance", d.tolerance, lo=0.0, lo_open=True, hi=1.0)
    return Process(**kw)


def check_against_cell(process: Process, cell) -> None:
    """Refuse a process the cell's gun cannot run: its flux outside the gun node's range."""
    lo, hi = cell.gun.flux_min_l_min, cell.gun.flux_max_l_min
    if not lo <= process.flux_l_min <= hi:
        where = f"{process.source}: " if process.source else "process defaults: "
        raise PlanError(f"{where}spray.flux_l_min: {process.flux_l_min:g} L/min is outside the gun's range "
                        f"[{lo:g}, {hi:g}] L/min in the cell {cell.name!r}")


def load_process(path: str | Path | None = None) -> Process:
    """Read and validate a process file; ``None`` gives the defaults (the paper's figures)."""
    if path is None:
        return Process()
    path = Path(path)
    return replace(parse_process(read_yaml(path), str(path)), source=path.resolve())
