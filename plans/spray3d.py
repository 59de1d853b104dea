"""The 3-D deposition model: a spray cone from the nozzle pose, integrated every control cycle on the wall.

The 1-D stroke model (:mod:`ductpaint.plans.coating`) treats each stroke as straight within the wall. This model makes
no assumption about strokes: at every cycle (4 ms) the nozzle frame (FK of the joints: origin, pattern long
axis x, short axis y, spray axis z) sprays a point-source cone, and every wall cell in its reach gets

    dh = η(κ_cell) · Q ζ · G(u, v) · h0² · (−d · n) / d_z³ · Δt

d = P − N the vector from the nozzle N to the cell P (nozzle-frame components d_x, d_y, d_z), n the cell's
inward unit normal, h0 the process standoff, (u, v) = h0 (d_x, d_y) / d_z the point where the cell's
direction crosses the plane at h0, and G the half-ellipsoid rate of that plane (per unit Q ζ, axes W × L):

    G(u, v) = 3 / (2 π a b) · √(1 − (u/a)² − (v/b)²),   a = W/2, b = L/2        (integrates to 1)

Why this form: the angular distribution is chosen so that on a flat plate perpendicular to the axis at h0
the rate is exactly G (the paper's elliptical pattern), and a straight stroke along y integrates G to the
parabola 1 − 4x²/W² of paper eqs. 1–2 (peak 1.5 Q ζ η / (W V)). Elsewhere it follows from the physics of a
point source: flux per solid angle F(ω) ∝ G · r0³ with r0 the distance to the h0 plane, and the wall catches
F · cos(incidence) / r². So the pattern grows as a cone with the distance (W λ/λ0), its rate falls as
1/λ², and an oblique wall gets cos(incidence) of it — the three effects the 1-D model approximates by scaling
the stroke. η is the process file's transfer-efficiency table at the cell's own peripheral wall curvature.

Implementation: each cycle's footprint lies in a rectangle of cells round its spray centre (the cone's edge
rays met with the wall's tangent plane there). Up to GROUP consecutive cycles whose spray centres lie within
SPREAD cells share one window: one gather of the cells' data, one product of each cycle's affine map with it
(nozzle-frame coordinates and −d·n), the rate in float32, one add into the film. Chunks of CHUNK_ELEMENTS
cell evaluations bound the memory (~20 MB).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ductpaint.plans.coating import Coating, WallGrid, _ray_to_wall, region_masks, statistics
from ductpaint.plans.duct import TWO_PI, Duct
from ductpaint.plans.errors import PlanError
from ductpaint.plans.process import Process

CYCLE_S = 0.004  # the streamer's control period: the default time step
GRID_M = 0.003  # wall grid spacing (≤ 3 mm in both directions)
GROUP = 8  # cycles that share one window of cells (they move the spray centre by a few mm)
SPREAD = 3  # cells the spray centres of one group may spread over, in rows and in columns
CHUNK_ELEMENTS = 250_000  # cycles × patch cells evaluated at once (~20 float32 planes of this: ~20 MB)


@dataclass(frozen=True)
class Poses:
    """The nozzle at K instants: times [s], frames in the wall's frame, flux [L/min] (0: gun closed) and the
    time each instant stands for [s] (a cycle's share of gun-on time)."""

    t: np.ndarray  # (K,)
    origin: np.ndarray  # (K, 3) m
    rotation: np.ndarray  # (K, 3, 3) columns: pattern long axis x, short axis y, spray axis z
    flux_l_min: np.ndarray  # (K,)
    dt: np.ndarray  # (K,) s

    def __post_init__(self) -> None:
        k = np.asarray(self.t).shape[0]
        for name in ("origin", "rotation", "flux_l_min", "dt"):
            if np.asarray(getattr(self, name)).shape[0] != k:
                raise PlanError(f"spray poses: {name} has {np.asarray(getattr(self, name)).shape[0]} rows, t has {k}")
        for name in ("t", "origin", "rotation", "flux_l_min", "dt"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise PlanError(f"spray poses: {name} has non-finite values")

    def painting(self) -> Poses:
        """Only the instants with paint leaving the nozzle."""
        k = (self.flux_l_min > 0) & (self.dt > 0)
        return Poses(self.t[k], self.origin[k], self.rotation[k], self.flux_l_min[k], self.dt[k])

    def paint_m3(self) -> float:
        """Paint volume sprayed [m³] (before solids and transfer efficiency)."""
        return float(np.sum(self.flux_l_min * self.dt) / 60_000.0)


@dataclass
class Wall:
    """The wall as the 3-D model sees it: a :class:`WallGrid` with each cell's point P (ns, nt, 3), inward
    normal n and transfer efficiency η; ``spray_centre`` maps rays to (row, column, λ)."""

    grid: WallGrid
    point: np.ndarray
    normal: np.ndarray
    eta: np.ndarray
    duct: Duct | None = None

    @classmethod
    def for_duct(cls, duct: Duct, process: Process, spacing_m: float = GRID_M) -> Wall:
        grid = WallGrid.for_duct(duct, spacing_m)
        s, th = grid.s[:, None], grid.theta[None, :]
        return cls(grid, duct.wall_point(s, th), duct.wall_normal(s, th),
                   process.eta(duct.wall_curvature(s, th)), duct)

    @classmethod
    def flat(cls, length_m: float, width_m: float, eta: float, spacing_m: float = GRID_M) -> Wall:
        """A plate in the plane z = 0 facing +z: rows along x over ``length_m``, columns along y."""
        grid = WallGrid.flat(length_m, width_m, spacing_m)
        ns, nt = grid.s.size, grid.theta.size
        point = np.zeros((ns, nt, 3))
        point[..., 0] = grid.s[:, None]
        point[..., 1] = grid.theta[None, :]
        normal = np.zeros((ns, nt, 3))
        normal[..., 2] = 1.0
        return cls(grid, point, normal, np.full((ns, nt), float(eta)))

    def spray_centre(self, origin: np.ndarray, axis: np.ndarray, standoff_m: float
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Where the spray axes meet the wall: fractional row and column, λ [m], and the wall's unit
        tangents along the rows' direction (s) and the columns' (θ) there, with their lengths per cell."""
        g = self.grid
        if self.duct is None:
            lam = -origin[:, 2] / np.where(np.abs(axis[:, 2]) > 1e-9, axis[:, 2], -1e-9)
            spot = origin + lam[:, None] * axis
            row, col = spot[:, 0] / g.ds, spot[:, 1] / g.dtheta
            es = np.tile([1.0, 0.0, 0.0], (lam.size, 1))
            et = np.tile([0.0, 1.0, 0.0], (lam.size, 1))
            return row, col, lam, np.column_stack([es, np.full(lam.size, g.ds)]), \
                np.column_stack([et, np.full(lam.size, g.dtheta)])
        lam = _ray_to_wall(self.duct, origin, axis, standoff_m)
        s, th, _ = self.duct.wall_coords(origin + lam[:, None] * axis)
        s = np.clip(s, 0.0, self.duct.length_m)
        xs, xt = self.duct.wall_tangents(s, th)
        ls, lt = np.linalg.norm(xs, axis=1), np.linalg.norm(xt, axis=1)
        return ((s - g.s[0]) / g.ds, th / g.dtheta, lam, np.column_stack([xs / ls[:, None], ls * g.ds]),
                np.column_stack([xt / lt[:, None], lt * g.dtheta]))


def _groups(r0: np.ndarray, c0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Runs of up to GROUP consecutive cycles whose window corners (r0, c0) lie within SPREAD cells: their
    members (G, GROUP) (the index K, one past the last cycle, fills a short run) and each run's corner."""
    k = r0.size
    starts = []
    i = 0
    r, c = r0.tolist(), c0.tolist()
    while i < k:
        j, rlo, rhi, clo, chi = i + 1, r[i], r[i], c[i], c[i]
        while j < k and j - i < GROUP:
            rlo2, rhi2, clo2, chi2 = min(rlo, r[j]), max(rhi, r[j]), min(clo, c[j]), max(chi, c[j])
            if rhi2 - rlo2 > SPREAD or chi2 - clo2 > SPREAD:
                break
            rlo, rhi, clo, chi = rlo2, rhi2, clo2, chi2
            j += 1
        starts.append(i)
        i = j
    st = np.asarray(starts)
    ln = np.diff(np.append(st, k))
    members = st[:, None] + np.arange(GROUP)[None, :]
    members = np.where(np.arange(GROUP)[None, :] < ln[:, None], members, k)
    pad_r = np.append(r0, np.iinfo(np.int64).max)
    pad_c = np.append(c0, np.iinfo(np.int64).max)
    return members, pad_r[members].min(axis=1), pad_c[members].min(axis=1)


def deposit(wall: Wall, poses: Poses, process: Process, chunk_elements: int = CHUNK_ELEMENTS) -> np.ndarray:
    """Film thickness (ns, nt) [m] that ``poses`` leave on ``wall`` (the model in the module docstring)."""
    g = wall.grid
    ns, nt = g.s.size, g.theta.size
    p = poses.painting()
    if p.t.size == 0:
        return np.zeros((ns, nt))
    R = p.rotation
    ex, ey, ez = R[:, :, 0], R[:, :, 1], R[:, :, 2]
    h0 = process.standoff_m
    a0, b0 = process.width_m / 2, process.pattern_length_m / 2
    row, col, lam, ts, tt = wall.spray_centre(p.origin, ez, h0)
    if np.any(lam <= 0):
        raise PlanError(f"spray poses: at t = {p.t[int(np.argmax(lam <= 0))]:.3f} s the spray axis does not "
                        "meet the wall in front of the nozzle")
    # the footprint's reach on the wall: the cone's edge rays (the pattern ellipse at h0, 16 of them) met with
    # the wall's tangent plane at the spray centre (a concave wall meets them sooner), 5 % and one cell to spare
    spot = p.origin + lam[:, None] * ez
    nrm = np.cross(ts[:, :3], tt[:, :3])
    nrm *= -np.sign(np.sum(nrm * ez, axis=1))[:, None]  # towards the nozzle
    phi = np.linspace(0.0, TWO_PI, 16, endpoint=False)
    rays = (np.cos(phi)[None, :, None] * (a0 / h0) * ex[:, None] + np.sin(phi)[None, :, None] * (b0 / h0)
            * ey[:, None] + ez[:, None])  # (K, 16, 3)
    towards = -np.sum(rays * nrm[:, None], axis=2)
    if np.any(towards.min(axis=1) < 0.05 * np.linalg.norm(rays, axis=2).min(axis=1)):
        k = int(np.argmax(towards.min(axis=1) < 0.05 * np.linalg.norm(rays, axis=2).min(axis=1)))
        raise PlanError(f"spray poses: at t = {p.t[k]:.3f} s the spray cone grazes the wall (its edge more than "
                        "87° off the wall's normal)")
    reach = (np.sum((p.origin - spot) * nrm, axis=1)[:, None] / towards)[:, :, None] * rays \
        + (p.origin - spot)[:, None]  # (K, 16, 3): edge points from the spray centre
    hr = np.ceil(1.05 * np.abs(np.sum(reach * ts[:, None, :3], axis=2)).max(axis=1) / ts[:, 3]).astype(int) + 1
    hc = np.ceil(1.05 * np.abs(np.sum(reach * tt[:, None, :3], axis=2)).max(axis=1) / tt[:, 3]).astype(int) + 1
    pr, pc = int(hr.max()), int(hc.max())
    # Consecutive cycles move the spray centre by less than a cell: up to GROUP of them whose centres lie
    # within SPREAD cells share one window of cells (one gather, one matrix product, one add into the film).
    r0 = np.clip(np.rint(row).astype(int), 0, ns - 1)  # a centre past the wall's ends keeps its window at
    c0 = np.rint(col).astype(int)  # the end row: the cells beyond are padding and catch nothing
    c0 = np.mod(c0, nt) if g.periodic else np.clip(c0, 0, nt - 1)
    members, start_r, start_c = _groups(r0, c0)
    wr, wc = 2 * pr + 1 + SPREAD, 2 * pc + 1 + SPREAD
    # per-cell data as float32 planes [P, n, P·n, 1] (rows × plane × columns) and η, padded so that every
    # window is a plain slice; the padding rows (past the duct's ends) hold no wall (all 0: no paint), the
    # padding columns repeat the periodic ones
    mode = "wrap" if g.periodic else "constant"

    def padded(a: np.ndarray) -> np.ndarray:
        a = np.pad(a.astype(np.float32), ((pr, pr + SPREAD),) + ((0, 0),) * (a.ndim - 2) + ((0, 0),), mode="constant")
        return np.ascontiguousarray(np.pad(a, ((0, 0),) * (a.ndim - 1) + ((pc, pc + SPREAD),), mode=mode))

    feats = padded(np.concatenate([wall.point.transpose(2, 0, 1), wall.normal.transpose(2, 0, 1),
                                   np.sum(wall.point * wall.normal, axis=2)[None], np.ones((1, ns, nt))]
                                  ).transpose(1, 0, 2))
    view = np.lib.stride_tricks.sliding_window_view(feats, (wr, wc), axis=(0, 2))  # (ns, 8, nt, wr, wc)
    eta = np.lib.stride_tricks.sliding_window_view(padded(wall.eta), (wr, wc))  # (ns, nt, wr, wc)
    film = np.zeros((ns + 2 * pr + SPREAD, nt + 2 * pc + SPREAD))
    # each cycle's affine map from a cell's [P, n, P·n, 1] to [d_x h0/a, d_y h0/b, d_z, −d·n]; one more
    # cycle of zeros stands for the empty places of short groups
    K = p.t.size
    N = p.origin
    A = np.zeros((K + 1, 4, 8))
    for i, (e, f) in enumerate(((ex, h0 / a0), (ey, h0 / b0), (ez, 1.0))):
        A[:K, i, :3] = f * e
        A[:K, i, 7] = -f * np.sum(e * N, axis=1)
    A[:K, 3, 3:6] = N
    A[:K, 3, 6] = -1.0
    A = A.astype(np.float32)
    coef = np.zeros(K + 1, np.float32)
    coef[:K] = p.flux_l_min / 60_000.0 * process.solids_fraction * 3.0 / (2.0 * math.pi * a0 * b0) * h0 * h0 * p.dt
    step = max(1, chunk_elements // (wr * wc * GROUP))
    for g0 in range(0, members.shape[0], step):
        sl = slice(g0, g0 + step)
        m, rr, cc = members[sl], start_r[sl], start_c[sl]
        n = m.shape[0]
        F = view[rr, :, cc].reshape(n, 8, wr * wc)  # each group's window (a contiguous copy: BLAS)
        D = np.einsum("nij,njm->nim", A[m].reshape(n, GROUP * 4, 8), F).reshape(n, GROUP, 4, wr * wc)
        dz = D[:, :, 2]
        inv = np.reciprocal(np.where(dz > 1e-6, dz, np.float32(np.inf)))
        u = D[:, :, 0] * inv
        v = D[:, :, 1] * inv
        q = 1.0 - u * u - v * v
        np.maximum(q, 0.0, out=q)
        np.sqrt(q, out=q)
        inv *= inv * inv
        q *= inv
        q *= np.maximum(D[:, :, 3], 0.0)  # −d·n > 0: the cell faces the nozzle
        q *= coef[m][:, :, None]
        h = np.sum(q, axis=1)
        h *= eta[rr, cc].reshape(n, wr * wc)
        h = h.reshape(n, wr, wc)
        for k in range(n):
            film[rr[k]:rr[k] + wr, cc[k]:cc[k] + wc] += h[k]
    if g.periodic:
        film[:, nt:nt + pc] += film[:, :pc]
        film[:, pc:2 * pc + SPREAD] += film[:, nt + pc:]
    return film[pr:pr + ns, pc:pc + nt]


def simulate(wall: Wall, poses: Poses, process: Process, design_m: float, length_m: float | None = None
             ) -> Coating:
    """The 3-D film as a :class:`ductpaint.plans.coating.Coating` with the Table-1 statistics (regions as the 1-D
    model's: the duct's length, the process's edge bands and tolerance)."""
    h = deposit(wall, poses, process)
    c = Coating(wall.grid, h, design_m)
    length = wall.duct.length_m if wall.duct is not None else (length_m or float(wall.grid.s[-1]))
    film = c.film
    for name, mask in region_masks(wall.grid, length, process.edge_band_m).items():
        c.stats[name] = statistics(film, wall.grid.area, mask, process.tolerance)
    return c


# --- poses from joints ---------------------------------------------------------------------------------------


def nozzle_frames(robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """FK (pinocchio) of the nozzle frame at every row of ``q``: origins (K, 3) and rotations (K, 3, 3)."""
    import pinocchio as pin

    q = np.asarray(q, float)
    origin = np.empty((q.shape[0], 3))
    rot = np.empty((q.shape[0], 3, 3))
    model, data, fid = robot.model, robot.data, robot.nozzle_id
    for k in range(q.shape[0]):
        pin.forwardKinematics(model, data, q[k])
        m = pin.updateFramePlacement(model, data, fid)
        origin[k] = m.translation
        rot[k] = m.rotation
    return origin, rot


def gun_share(t: np.ndarray, dt: float, valve: list[tuple[float, bool, float]]) -> tuple[np.ndarray, np.ndarray]:
    """Flux [L/min] and the gun-on seconds of each cycle [t_k, t_k + dt) from the valve's changes
    (time, on, flux): a cycle the valve opens or closes in gets its share."""
    t = np.asarray(t, float)
    on_s = np.zeros(t.size)
    flux = np.zeros(t.size)
    opened: tuple[float, float] | None = None
    spans = []
    for tv, on, fl in sorted(valve, key=lambda v: v[0]):
        if on and opened is None:
            opened = (tv, fl)
        elif not on and opened is not None:
            spans.append((opened[0], tv, opened[1]))
            opened = None
    if opened is not None:
        spans.append((opened[0], float(t[-1]) + dt, opened[1]))
    for a, b, fl in spans:
        k0 = max(0, int(np.searchsorted(t, a, side="right")) - 1)
        k1 = int(np.searchsorted(t, b, side="left"))
        k = np.arange(k0, min(k1 + 1, t.size))
        share = np.clip(np.minimum(t[k] + dt, b) - np.maximum(t[k], a), 0.0, None)
        on_s[k] += share
        flux[k] = np.where(share > 0, fl, flux[k])
    return flux, on_s


def poses_from_joints(robot, t: np.ndarray, q: np.ndarray, valve: list[tuple[float, bool, float]],
                      dt: float = CYCLE_S) -> Poses:
    """Poses of joint samples ``q`` (K, n) at cycle times ``t`` (a step of ``dt``) with the gun's valve
    changes ``valve`` [(t, on, flux)]; FK only where the gun sprays."""
    flux, on_s = gun_share(t, dt, valve)
    k = np.flatnonzero(on_s > 0)
    origin, rot = nozzle_frames(robot, np.asarray(q)[k])
    return Poses(np.asarray(t, float)[k], origin, rot, flux[k], on_s[k])


def plan_valve(plan) -> list[tuple[float, bool, float]]:
    """The valve changes of a :class:`ductpaint.plans.planfile.Plan` (its gun events, in plan time)."""
    return [(float(e.t), bool(e.on), float(e.flux_l_min)) for e in plan.gun_events]


def poses_from_plan(plan, robot, dt: float = CYCLE_S) -> Poses:
    """The nozzle at every cycle of ``plan``'s spline (cycle k at k·dt) while its gun events spray."""
    valve = plan_valve(plan)
    t = np.arange(0.0, plan.duration_s, dt)
    flux, on_s = gun_share(t, dt, valve)
    k = np.flatnonzero(on_s > 0)
    q = plan.trajectory().sample_many(t[k])[0]
    origin, rot = nozzle_frames(robot, q)
    return Poses(t[k], origin, rot, flux[k], on_s[k])


def poses_from_tasks(plan, dt: float = CYCLE_S) -> Poses:
    """The nozzle at every cycle of a :class:`ductpaint.plans.tasks.TaskPlan` as planned (its nominal times; nozzle,
    spray axis and pattern axis linear between task samples), while its gun is on."""
    t = np.arange(float(plan.t[0]), float(plan.t[-1]), dt)
    on = np.asarray(plan.gun_on, bool)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
    valve = []
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        valve += [(float(plan.t[a]), True, float(plan.flux[a])), (float(plan.t[min(b, on.size - 1)]), False, 0.0)]
    flux, on_s = gun_share(t, dt, valve)
    k = np.flatnonzero(on_s > 0)

    def lin(a: np.ndarray) -> np.ndarray:
        return np.column_stack([np.interp(t[k], plan.t, a[:, i]) for i in range(3)])

    z = lin(plan.axis)
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    x = lin(plan.pattern)
    x -= np.sum(x * z, axis=1, keepdims=True) * z
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return Poses(t[k], lin(plan.nozzle), np.stack([x, np.cross(z, x), z], axis=2), flux[k], on_s[k])


def film_spots(coating: Coating, length_m: float, edge_band_m: float) -> dict[str, dict[str, float]]:
    """Where the thinnest and thickest film lie in the whole-duct region (between the edge bands): station
    s [m], angle θ [°] (position [m] on a plate) and the film there against the region's mean."""
    g = coating.grid
    f = coating.film
    mask = region_masks(g, length_m, edge_band_m)["whole"]
    mean = coating.stats["whole"]["mean"]
    where = "theta_deg" if g.periodic else "x_m"
    if not (mask.any() and np.isfinite(mean) and mean > 0):  # nothing painted there yet (a short run): no spots
        return {name: {"s_m": None, where: None, "film_vs_mean": None} for name in ("thinnest", "thickest")}
    out = {}
    for name, pick, fill in (("thinnest", np.argmin, np.inf), ("thickest", np.argmax, -np.inf)):
        i, j = divmod(int(pick(np.where(mask, f, fill))), f.shape[1])
        out[name] = {"s_m": round(float(g.s[i]), 3),
                     where: round(math.degrees(float(g.theta[j])), 1) if g.periodic else round(float(g.theta[j]), 4),
                     "film_vs_mean": round(float(f[i, j] / mean), 4)}
    return out


__all__ = ["CYCLE_S", "GRID_M", "Poses", "Wall", "deposit", "film_spots", "gun_share", "nozzle_frames",
           "plan_valve", "poses_from_joints", "poses_from_plan", "poses_from_tasks", "simulate"]
