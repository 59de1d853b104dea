"""The intertwining objective G (paper eq. 25) and its exact gradient over the joints.

G(q) = Σ_i w_i [k_x (d_i·t_i)² + k_y (d_i·n_i)² + k_z (d_i·b_i)²],  d_i = p_i(q) − c_i

p_i are the link key points (ends and middle of every link, ``Robot.keypoint_ids``), c_i the centre of the
duct cross-section that holds p_i (``duct.locate`` then ``duct.centre``) and (t, n, b) the station frame
there. The paper writes k_x, k_y, k_z along the base axes, whose x runs along its duct; we take them along
the station frame, which is the same thing where the duct is straight and follows the duct where it bends.
Because p_i lies in the normal plane of its station, d_i·t_i = 0 and k_x has no effect (as in the paper,
where the key point and its section centre share the x coordinate).

Gradient [m]: ∇G = Σ_i 2 w_i J_iᵀ K_i d_i, with J_i the 3 x n point Jacobian from pinocchio and
K_i = k_x t tᵀ + k_y n nᵀ + k_z b bᵀ. The station's motion with p_i drops out exactly: d(s)/dp only
multiplies d_i·t_i = 0 and the derivative of c_i along s, which is t_i. With k_y ≠ k_z the rotation of
(n, b) about t along s adds a term proportional to the centreline's torsion; it vanishes for a planar
centreline (the reference S-duct) and whenever k_y = k_z (the default).

Key points outside the duct's length (the boom behind the inlet) are pulled toward the extension of the
centreline along the end tangent, which the boom lies on at the inlet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ductpaint.plans.robot import Robot


@dataclass(frozen=True)
class Weights:
    """Weights of eq. 25: along the centreline (k_x) and across it (k_y along n, k_z along b), and the
    weight of the boom stages' key points relative to the arm's.

    The boom can only slide along the inlet axis: in the S-bend its key points leave the centreline the
    deeper it goes, so their pull can only retract the boom, which pushes the bending into the arm and the
    arm toward the wall (measured on the reference duct, pass A: 41 mm least clearance at weight 1, 90 mm
    at 0.3 and at 0, with the lowest sum of key-point distances at 0; at 0.3 one ring's wrist jerk went 18 %
    over its limit). The default leaves them out of G; their distances are still reported.
    """

    k_x: float = 1.0
    k_y: float = 1.0
    k_z: float = 1.0
    boom: float = 0.0


class Centreline:
    """Section centres and station frames of a duct, tabulated once, extended straight beyond both ends.

    ``duct`` is a :class:`ductpaint.plans.duct.Duct` (or anything with ``length_m``, ``frame(s)``, ``centre(s)`` and
    ``locate(points)``). The IK asks for the stations of some thirty key points at every step, so the duct's
    centres and frames are sampled every ``step_m`` and each point's station found from the plane condition
    g(s) = (p − c(s))·t(s) = 0 on that table, vectorised: among the sign changes of g the one nearest the
    point, linearly interpolated (error O(step² · curvature), about 0.1 mm at the default 2 cm).
    :meth:`check` compares it with ``duct.locate``.
    """

    def __init__(self, duct, step_m: float = 0.02) -> None:
        self.duct = duct
        self.length_m = float(duct.length_m)
        k = max(2, math.ceil(self.length_m / step_m) + 1)
        self._s = np.linspace(0.0, self.length_m, k)
        fr = [duct.frame(float(s)) for s in self._s]
        self._c = np.array([np.asarray(duct.centre(float(s)), float) for s in self._s])
        self._t = np.array([f[1] for f in fr], float)
        self._n = np.array([f[2] for f in fr], float)
        self._b = np.array([f[3] for f in fr], float)
        self._ct = np.einsum("mj,mj->m", self._c, self._t)

    def check(self, points: np.ndarray) -> float:
        """Largest difference [m] between this table's stations and ``duct.locate`` for points inside."""
        points = np.atleast_2d(points)
        return float(np.max(np.abs(self.locate(points) - np.asarray(self.duct.locate(points), float))))

    def project(self, points: np.ndarray) -> tuple[np.ndarray, ...]:
        """Station s (k,) of each point (k, 3) and the centre, tangent, normal, binormal there (k, 3) each.

        Beyond the ends s is the signed distance along the end axis and the frame continues straight.
        """
        points = np.atleast_2d(np.asarray(points, float))
        k = len(points)
        g = points @ self._t.T - self._ct  # (k, m) plane condition at every station
        cross = (g[:, :-1] >= 0.0) & (g[:, 1:] < 0.0)
        rows = np.arange(k)
        if cross.any():
            # nearest crossing: squared distance to the station's centre (|p|² dropped: same per row)
            d2 = -2.0 * (points @ self._c[:-1].T) + np.einsum("mj,mj->m", self._c[:-1], self._c[:-1])
            j = np.argmin(np.where(cross, d2, np.inf), axis=1)
            found = cross[rows, j]
        else:
            j = np.zeros(k, dtype=np.int64)
            found = np.zeros(k, dtype=bool)
        g0, g1 = g[rows, j], g[rows, j + 1]
        u = np.where(found, g0 / np.where(found, g0 - g1, 1.0), 0.0)
        before = ~found & (g[:, 0] < 0.0)
        after = ~found & ~before
        jj = np.where(after, len(self._s) - 2, j)
        u = np.where(after, 1.0, u)[:, None]
        t = self._t[jj] * (1.0 - u) + self._t[jj + 1] * u
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        n = self._n[jj] * (1.0 - u) + self._n[jj + 1] * u
        n -= np.einsum("kj,kj->k", n, t)[:, None] * t
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        b = np.column_stack([t[:, 1] * n[:, 2] - t[:, 2] * n[:, 1], t[:, 2] * n[:, 0] - t[:, 0] * n[:, 2],
                             t[:, 0] * n[:, 1] - t[:, 1] * n[:, 0]])
        c = self._c[jj] * (1.0 - u) + self._c[jj + 1] * u
        s = self._s[jj] + u[:, 0] * (self._s[jj + 1] - self._s[jj])
        ext = np.where(before, g[:, 0], np.where(after, g[:, -1], 0.0))  # beyond an end: along its axis
        c = c + ext[:, None] * t
        return s + ext, c, t, n, b

    def locate(self, points: np.ndarray) -> np.ndarray:
        """Station s [m] of each point (k, 3); beyond the ends, the signed distance along the end axis."""
        return self.project(points)[0]

    def frames(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Centre, tangent, normal, binormal (each (k, 3)) at stations ``s`` (extended beyond the ends)."""
        s = np.atleast_1d(np.asarray(s, float))
        sc = np.clip(s, 0.0, self.length_m)
        h = self._s[1] - self._s[0]
        j = np.clip((sc / h).astype(np.int64), 0, len(self._s) - 2)
        u = ((sc - self._s[j]) / h)[:, None]
        t = self._t[j] * (1.0 - u) + self._t[j + 1] * u
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        n = self._n[j] * (1.0 - u) + self._n[j + 1] * u
        n -= np.einsum("kj,kj->k", n, t)[:, None] * t
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        b = np.column_stack([t[:, 1] * n[:, 2] - t[:, 2] * n[:, 1], t[:, 2] * n[:, 0] - t[:, 0] * n[:, 2],
                             t[:, 0] * n[:, 1] - t[:, 1] * n[:, 0]])
        c = self._c[j] * (1.0 - u) + self._c[j + 1] * u + (s - sc)[:, None] * t
        return c, t, n, b


class Intertwining:
    """G (eq. 25) and ∇G for one robot in one duct."""

    def __init__(self, robot: Robot, centreline: Centreline, weights: Weights = Weights(),
                 point_weights: np.ndarray | None = None) -> None:
        self.robot = robot
        self.centreline = centreline
        self.weights = weights
        k = len(robot.keypoint_ids)
        if point_weights is None:
            boom = np.array([robot.capsules[ci].joint <= 3 for ci in robot.keypoint_link])
            point_weights = np.where(boom, weights.boom, 1.0)
        self.point_weights = np.asarray(point_weights, float)
        if self.point_weights.shape != (k,):
            raise ValueError(f"point_weights: expected {k} values, got {self.point_weights.shape}")

    def offsets(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """d_i = p_i − c_i (k, 3) and the weight matrices K_i (k, 3, 3) of eq. 25 for key points p_i."""
        _, c, t, n, b = self.centreline.project(points)
        w = self.weights
        K = (w.k_x * t[:, :, None] * t[:, None, :] + w.k_y * n[:, :, None] * n[:, None, :]
             + w.k_z * b[:, :, None] * b[:, None, :])
        K *= self.point_weights[:, None, None]
        return points - c, K

    def value(self, q: np.ndarray) -> float:
        """G(q) [m²]."""
        d, K = self.offsets(self.robot.keypoints(q))
        return float(np.einsum("ki,kij,kj->", d, K, d))

    def value_and_gradient(self, q: np.ndarray | None = None) -> tuple[float, np.ndarray]:
        """G [m²] and ∇G [m] at ``q`` (None: at the robot's last ``update(q, jacobians=True)``)."""
        if q is not None:
            self.robot.update(q, jacobians=True)
        d, K = self.offsets(self.robot.keypoints())
        Kd = np.einsum("kij,kj->ki", K, d)
        J = self.robot.keypoint_jacobians()
        return float(np.einsum("ki,ki->", d, Kd)), 2.0 * np.einsum("kin,ki->n", J, Kd)

    def distances(self, q: np.ndarray) -> np.ndarray:
        """Distance [m] of every key point from the centre of its cross-section."""
        d, _ = self.offsets(self.robot.keypoints(q))
        return np.linalg.norm(d, axis=1)
