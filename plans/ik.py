"""Inverse kinematics by gradient projection with the intertwining objective (paper eqs. 24–27, Steps 1–6).

The task is 5-D: the nozzle position p (3) and the spray axis a (2: the rotation of a about the two
directions across it). Per path point:

    dq = J₁⁺ ξ₁ + Z w₂ (ξ₂ − J₂ J₁⁺ ξ₁) − (λ / h_max) Z₁₂ Z₁₂ᵀ ∇H,     H = G + barriers

ξ₁ is the task error to the next path point (Step 1's velocity times Δt plus the error left over, so the tool
never drifts: Step 5), J₁⁺ a damped pseudo-inverse (damping grows only as the smallest singular value falls
below ``sigma_damp``: elsewhere it is the paper's J⁺ = Jᵀ(JJᵀ)⁻¹), Z an exact null-space basis from the same
SVD. The second term is the optional pattern-roll task (the nozzle frame's x, the long axis of the elliptical
pattern, about the spray axis), damped, weight ``roll_weight`` (0 by default: the roll is free and reported).
The last term is eq. 27 in what is left of the null space (Z₁₂), with λ divided by the largest curvature h_max
of H there, so that the step is stable for any λ ≤ 1 (``newton=True`` takes the Gauss-Newton step instead).
H adds to G (eq. 25) smooth barriers at the joint limits and the hose's total roll q6 + q8 + q10, a weak
pull to mid-range that shares the motion among the three rolls and, where Step 6 re-tunes a ring block, a
barrier on the wall distance of the links found short (``wall``: :class:`ductpaint.plans.clearance.WallBarrier`).
One such step per path point, then plain corrections until |ξ| < ε (Step 5). Joints that would leave their
limits are locked for the step and the step is solved again (clamping loop); the hose's total roll is held
on its limit as a task row if it would pass it.

Null-space modes, for the paper's comparison: ``intertwining`` (eq. 27), ``posture`` (toward a fixed joint
posture, with the same barriers), ``none`` (plain pseudo-inverse, eq. 24 with E = 0: joint limits only by the
clamping loop).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ductpaint.plans.errors import PlanError
from ductpaint.plans.intertwining import Intertwining, Weights
from ductpaint.plans.robot import ROLLS, Robot

MODES = ("intertwining", "posture", "none")


@dataclass(frozen=True)
class IKSettings:
    """Gains and tolerances of the IK (SI: m, rad)."""

    lam: float = 0.5  # λ of eq. 27: share of the (Gauss-Newton) step toward the null-space optimum per point
    newton: bool = False  # Gauss-Newton null-space step instead of eq. 27's gradient
    null_damping: float = 0.1  # added to the null-space Hessian [m²/rad²]
    weights: Weights = field(default_factory=Weights)  # k_x, k_y, k_z of eq. 25
    mode: str = "intertwining"
    eps_pos_m: float = 3e-5  # Step 5's ε on the nozzle position
    eps_axis_rad: float = 3e-5  # … and on the spray axis
    max_iter: int = 25
    sigma_damp: float = 0.02  # damping starts when the smallest singular value falls below this
    damping_max: float = 0.05  # μ at a singular configuration
    roll_weight: float = 0.0  # share of the pattern-roll error corrected per path point (0: roll free)
    roll_step_max_rad: float = math.radians(3.0)
    roll_deadband_rad: float = 0.0  # roll errors below this are (smoothly) left alone
    roll_damping: float = 0.05  # μ of the roll row's damped inverse: bounds the joint step where it is weak
    null_step_max: float = 0.03  # cap on the null-space step per path point [rad | m]
    limit_margin: float = 0.25  # barrier acts in the outer share of each joint's range
    limit_gain: float = 10.0  # κ of the barriers [m²/rad⁴]
    hose_margin_rad: float = math.radians(10.0)  # the hose barrier acts within this of the hose limit
    centring: float = 0.1  # c: weak pull of every joint to mid-range [m²]
    roll_centring: float | None = None  # c for the rolls j6, j8, j10 (None: ``centring``): shares the hose twist
    posture: tuple[float, ...] | None = None  # for mode "posture": the fixed joint posture

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise PlanError(f"IK mode must be one of {', '.join(MODES)}, got {self.mode!r}")


@dataclass
class Target:
    """One path point: nozzle position [m], spray axis (unit), pattern long axis (unit, or None: free)."""

    p: np.ndarray
    a: np.ndarray
    x: np.ndarray | None = None


@dataclass
class TrackResult:
    q: np.ndarray  # (N, n)
    pos_err_m: np.ndarray  # (N,) nozzle position error after convergence
    axis_err_rad: np.ndarray  # (N,)
    roll_dev_rad: np.ndarray  # (N,) pattern orientation about the axis, off its planned direction
    iterations: np.ndarray  # (N,) IK steps per path point
    G: np.ndarray  # (N,) eq. 25 at the solution


def _norm(v: np.ndarray) -> float:
    """|v| of a short vector (np.linalg.norm's checks cost more than the sum, per IK step)."""
    return math.sqrt(float(v @ v))


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.array([u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]])


def _perp_basis(a: np.ndarray) -> np.ndarray:
    """Two unit vectors across ``a`` (rows)."""
    h = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = _cross(a, h)
    u /= _norm(u)
    return np.array([u, _cross(a, u)])


def axis_error(a: np.ndarray, a_d: np.ndarray) -> np.ndarray:
    """Rotation vector (world) that turns axis ``a`` onto ``a_d`` along the shortest arc [rad]."""
    c = _cross(a, a_d)
    s = _norm(c)
    ang = math.atan2(s, float(np.dot(a, a_d)))
    if s < 1e-12:
        if ang < 1.0:
            return np.zeros(3)
        return _perp_basis(a)[0] * math.pi
    return c * (ang / s)


def roll_error(a: np.ndarray, x: np.ndarray, x_d: np.ndarray) -> float:
    """Angle [rad] about ``a`` from the pattern axis ``x`` to the planned one ``x_d`` (projected across a)."""
    xd = x_d - np.dot(x_d, a) * a
    n = _norm(xd)
    if n < 1e-9:
        return 0.0
    xd /= n
    return math.atan2(float(np.dot(_cross(x, xd), a)), float(np.dot(x, xd)))


class IKSolver:
    """Tracks a nozzle path with the arm (Steps 1–6 of the paper, without the collision check)."""

    def __init__(self, robot: Robot, intertwining: Intertwining, settings: IKSettings = IKSettings(),
                 wall=None) -> None:
        self.robot = robot
        self.G = intertwining
        self.s = settings
        self.wall = wall  # a WallBarrier (plans.clearance) added to H, or None
        self.n = robot.nq
        self._mid = 0.5 * (robot.lower + robot.upper)
        self._half = 0.5 * (robot.upper - robot.lower)
        self._centring = np.full(self.n, settings.centring)
        if settings.roll_centring is not None:
            self._centring[list(ROLLS)] = settings.roll_centring
        self.steps = 0  # IK steps done (each one Jacobian, one SVD)
        self.last_G = float("nan")  # G (eq. 25) where the last null-space step started

    def with_settings(self, **kw) -> IKSolver:
        return IKSolver(self.robot, self.G, replace(self.s, **kw), self.wall)

    def with_wall(self, wall) -> IKSolver:
        """The same solver with a wall barrier (a :class:`ductpaint.plans.clearance.WallBarrier`) in H."""
        return IKSolver(self.robot, self.G, self.s, wall)

    # --- pieces -----------------------------------------------------------------------------------------

    def _task(self, target: Target) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, np.ndarray, float]:
        """After robot.update(q, jacobians=True): J₁ (5 x n), ξ₁ (5), |e_p|, |e_a|, J₂ (1 x n), ξ₂."""
        T = self.robot.data.oMf[self.robot.nozzle_id]
        R = T.rotation
        a, x = R[:, 2], R[:, 0]
        J = self.robot.nozzle_jacobian()
        B = _perp_basis(a)
        ep = target.p - T.translation
        ea = axis_error(a, target.a)
        J1 = np.vstack([J[:3], B @ J[3:]])
        xi1 = np.concatenate([ep, B @ ea])
        J2 = (a @ J[3:])[None, :]
        xi2 = roll_error(a, x, target.x) if target.x is not None else 0.0
        return J1, xi1, _norm(ep), _norm(ea), J2, xi2

    def _pinv(self, J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Damped pseudo-inverse (n x m) and the exact null-space basis complement (rows of Vᵀ in range)."""
        U, S, Vt = np.linalg.svd(J, full_matrices=False)
        smin = S[-1] if S.size else 0.0
        mu2 = 0.0
        if smin < self.s.sigma_damp:
            mu2 = (1.0 - (smin / self.s.sigma_damp) ** 2) * self.s.damping_max**2
        inv = S / (S * S + mu2)
        rank = Vt[1e-9 * max(S[0], 1e-12) < S] if S.size else Vt[:0]
        return (Vt.T * inv) @ U.T, rank

    def _barrier(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gradient and (diagonal) Hessian of the joint-limit and hose barriers.

        H_lim = c/2 Σ_j ((q_j − mid_j)/half_j)² + κ/4 Σ_j max(0, |q_j − mid_j| − (1 − margin)·half_j)⁴
        (and the same on the hose's total roll):
        zero in the inner share of each range and stiffening beyond it; quartic so that its Hessian, which
        shapes the null-space step, grows from zero smoothly (a sharper onset puts kinks in the joint path
        that the jerk limits then see).
        """
        k = self.s.limit_gain
        u = (q - self._mid) / self._half
        c = self._centring
        g0 = c * u / self._half  # weak pull to mid-range: shares motions G is blind to
        over = np.maximum(np.abs(q - self._mid) - (1.0 - self.s.limit_margin) * self._half, 0.0)
        g = g0 + k * over**3 * np.sign(q - self._mid)
        H = np.diag(c / self._half**2 + 3.0 * k * over**2)
        lim = self.robot.hose_limit_rad
        tw = self.robot.hose_twist(q)
        over = abs(tw) - (lim - self.s.hose_margin_rad)
        if over > 0.0:
            rolls = list(ROLLS)
            g[rolls] += k * over**3 * math.copysign(1.0, tw)
            H[np.ix_(rolls, rolls)] += 3.0 * k * over**2
        return g, H

    def _objective(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gradient and Gauss-Newton Hessian of the null-space objective of the mode (without barriers)."""
        mode = self.s.mode
        if mode == "intertwining":
            act = self.G.active  # key points of weight 0 (the boom's) add nothing to G, ∇G or its Hessian
            pts = self.robot.keypoints()[act]
            d, K = self.G.offsets(pts, act)
            Kd = np.einsum("kij,kj->ki", K, d)
            J = self.robot.keypoint_jacobians(pts, act)
            self.last_G = float(np.einsum("ki,ki->", d, Kd))
            grad = 2.0 * np.einsum("kin,ki->n", J, Kd)  # ∇G, eq. 25
            KJ = np.matmul(K, J)
            H = 2.0 * J.reshape(-1, self.n).T @ KJ.reshape(-1, self.n)  # Gauss-Newton Hessian of G
            return grad, H
        if mode == "posture":
            ref = self._mid if self.s.posture is None else np.asarray(self.s.posture)
            w = 1.0 / np.maximum(self._half, 1e-9) ** 2
            return w * (q - ref), np.diag(w)
        return np.zeros(self.n), np.zeros((self.n, self.n))

    # --- one step, one sample, a path -------------------------------------------------------------------

    def step(self, q: np.ndarray, target: Target, null: bool = True) -> tuple[np.ndarray, float, float]:
        """One step of eq. 24/27 from ``q`` toward ``target``: the new q and the errors before the step."""
        self.steps += 1
        r = self.robot
        r.update(q, jacobians=True)
        J1, xi1, ep, ea, J2, xi2 = self._task(target)
        obj = None
        if null and self.s.mode != "none":  # "none": eq. 24 with E = 0, the plain (damped) pseudo-inverse
            g, H = self._barrier(q)
            if self.s.mode != "none":
                go, Ho = self._objective(q)
                g, H = g + go, H + Ho
            if self.wall is not None:
                gw, Hw = self.wall.gradient(r)
                g, H = g + gw, H + Hw
            obj = (g, H)
        free = np.ones(self.n, dtype=bool)
        hose = False
        for _ in range(5):  # clamping loop: lock joints that would leave their limits
            Jc, xc = J1, xi1
            if hose:  # hold the hose's total roll on its limit, as a task above the others
                tw = r.hose_twist(q)
                row = np.zeros(self.n)
                row[list(ROLLS)] = 1.0
                Jc = np.vstack([J1, row])
                xc = np.concatenate([xi1, [math.copysign(r.hose_limit_rad, tw) - tw]])
            dq = self._solve(Jc * free, xc, J2 * free, xi2, obj, free)
            qn = q + dq
            out = ((qn < r.lower) | (qn > r.upper)) & free
            over = abs(r.hose_twist(qn)) > r.hose_limit_rad
            if not out.any() and not (over and not hose):
                break
            free &= ~out
            hose = hose or over
        qn = np.clip(q + dq, r.lower, r.upper)
        return qn, ep, ea

    def _solve(self, J1, xi1, J2, xi2, obj, free) -> np.ndarray:
        if obj is None:
            J1p, _ = self._pinv(J1)
            return J1p @ xi1
        idx = np.flatnonzero(free)
        U, S, Vt = np.linalg.svd(J1[:, idx], full_matrices=True)
        m = len(S)
        smin = S[-1] if m else 0.0
        mu2 = 0.0
        if smin < self.s.sigma_damp:
            mu2 = (1.0 - (smin / self.s.sigma_damp) ** 2) * self.s.damping_max**2
        dq = np.zeros(self.n)
        dq[idx] = Vt[:m].T @ ((S / (S * S + mu2)) * (U[:, :m].T @ xi1))
        rank = int(np.sum(1e-9 * max(S[0] if m else 0.0, 1e-12) < S))
        Z = np.zeros((self.n, len(idx) - rank))
        Z[idx] = Vt[rank:].T  # null space of the 5-D task
        w = self.s.roll_weight
        if w > 0.0 and xi2 != 0.0 and Z.shape[1]:  # the pattern roll, in the null space of the 5-D task
            r = (J2 @ Z)[0]
            rn = float(np.dot(r, r))
            band = self.s.roll_deadband_rad
            if band > 0.0:  # smooth deadband: ~0 within the band, the excess beyond it (no kink)
                xi2 = xi2 - band * math.tanh(xi2 / band)
            want = float(np.clip(w * xi2, -self.s.roll_step_max_rad, self.s.roll_step_max_rad))
            # damped 1-D pseudo-inverse: gives the roll up smoothly where the null space cannot turn it
            dq = dq + Z @ (r * ((want - float(J2[0] @ dq)) / (rn + self.s.roll_damping**2)))
            if rn > 1e-12 and Z.shape[1] > 1:  # what is left: the null space of the roll row too
                e = r / math.sqrt(rn)
                h = e.copy()
                h[0] += math.copysign(1.0, e[0])
                h /= _norm(h)
                Z = (Z - 2.0 * np.outer(Z @ h, h))[:, 1:]  # Householder: columns 2.. span r⊥
        # E of eq. 24: a step down H = G + barriers within what the tasks leave free. The paper's
        # −λ(I − J⁺J)∇G is this with the identity for ZᵀHZ; the Gauss-Newton metric makes λ a share of the
        # way to the null-space optimum per path point, stable for any λ ≤ 1 and equally fast in every
        # direction.
        g, H = obj
        if Z.shape[1] == 0:
            return dq
        Hz = Z.T @ H @ Z
        gz = Z.T @ (g + H @ dq)  # gradient at q + dq (to first order), in null-space coordinates
        if self.s.newton:
            Hz[np.diag_indices_from(Hz)] += self.s.null_damping
            dn = -self.s.lam * (Z @ np.linalg.solve(Hz, gz))
        else:  # eq. 27: −λ(I − J⁺J)∇H, λ = lam / (largest curvature of H there): a stable gradient step
            top = float(np.linalg.eigvalsh(Hz)[-1]) + self.s.null_damping
            dn = -(self.s.lam / top) * (Z @ gz)
        peak = np.max(np.abs(dn))
        # smooth saturation: a hard cap would switch on and off and put kinks in the joint path
        return dq + dn / math.sqrt(1.0 + (peak / self.s.null_step_max) ** 2)

    def solve(self, q: np.ndarray, target: Target, null: bool = True) -> tuple[np.ndarray, float, float, int]:
        """Steps 3–5 for one path point: one step with the null-space term, then corrections to ε."""
        q, _, _ = self.step(q, target, null=null)
        for it in range(1, self.s.max_iter + 1):
            self.robot.update(q, jacobians=False)
            ep, ea = self._errors(target)
            if ep < self.s.eps_pos_m and ea < self.s.eps_axis_rad:
                return q, ep, ea, it
            q, _, _ = self.step(q, target, null=False)
        self.robot.update(q)
        ep, ea = self._errors(target)
        return q, ep, ea, self.s.max_iter + 1

    def _errors(self, target: Target) -> tuple[float, float]:
        T = self.robot.data.oMf[self.robot.nozzle_id]
        ep = _norm(target.p - T.translation)
        ea = math.acos(float(np.clip(np.dot(T.rotation[:, 2], target.a), -1.0, 1.0)))
        return ep, ea

    def relax(self, q: np.ndarray, target: Target, iters: int = 60, tol: float = 1e-5) -> np.ndarray:
        """Hold ``target`` and let the null-space term settle the posture (keeps the arm centred)."""
        prev = None
        for _ in range(iters):
            q, _, _, _ = self.solve(q, target)
            g = self.G.value(q) if self.s.mode == "intertwining" else 0.0
            if prev is not None and abs(prev - g) < tol * max(prev, 1e-9):
                break
            prev = g
        return q

    def reach(self, q: np.ndarray, target: Target, steps: int = 40) -> np.ndarray:
        """Move from ``q`` to ``target`` through interpolated poses (a seed for a path's first point)."""
        self.robot.update(q)
        T = self.robot.data.oMf[self.robot.nozzle_id]
        p0, a0 = T.translation.copy(), T.rotation[:, 2].copy()
        rv = axis_error(a0, target.a)
        ang = float(np.linalg.norm(rv))
        for k in range(1, steps + 1):
            u = k / steps
            if ang > 1e-12:
                axis = rv / ang
                a = (a0 * math.cos(u * ang) + _cross(axis, a0) * math.sin(u * ang)
                     + axis * np.dot(axis, a0) * (1 - math.cos(u * ang)))
            else:
                a = target.a
            q, _, _, _ = self.solve(q, Target(p0 + u * (target.p - p0), a, target.x))
        return q

    def track(self, q0: np.ndarray, P: np.ndarray, A: np.ndarray, X: np.ndarray | None = None,
              hold_first: bool = False) -> TrackResult:
        """Steps 1–5 along the path points (P, A, X) starting from the configuration ``q0``.

        With ``hold_first`` the first point is where ``q0`` already is (the end of the previous stretch):
        it keeps ``q0`` so that consecutive stretches share their boundary configuration.
        """
        N = len(P)
        Q = np.empty((N, self.n))
        ep = np.empty(N)
        ea = np.empty(N)
        roll = np.zeros(N)
        its = np.empty(N, dtype=np.int64)
        Gv = np.empty(N)
        q = np.asarray(q0, float).copy()
        for i in range(N):
            tgt = Target(P[i], A[i], None if X is None else X[i])
            if i == 0 and hold_first:
                self.robot.update(q)
                ep[i], ea[i] = self._errors(tgt)
                its[i] = 0
            else:
                q, ep[i], ea[i], its[i] = self.solve(q, tgt)
            Q[i] = q
            if X is not None:
                R = self.robot.data.oMf[self.robot.nozzle_id].rotation
                roll[i] = roll_error(R[:, 2], R[:, 0], X[i])
            Gv[i] = self.last_G  # at the start of this point's step: G moves little within one
        return TrackResult(Q, ep, ea, roll, its, Gv)
