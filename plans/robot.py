"""The 10-DOF duct-painting arm: the pinocchio model loaded from ``plans/robot/ductpaint_arm.urdf``.

Owns the kinematic model (joints j1..j10, the ``nozzle`` frame), the link capsules used for clearance (the
URDF's collision cylinders read as capsules of the same radius and axis segment, so a capsule is never smaller
than the cylinder it stands for), the link key points of the intertwining method (the two ends and the middle
of every link's capsule axis, paper section 3) and the hose limit on the total roll q6 + q8 + q10.

Frames: the robot's base frame has x along the boom (the duct's inlet axis). :func:`load_robot` places the
base in the duct's frame. The nozzle frame has z along the spray axis (pointing at the wall) and x along the
long axis of the elliptical spray pattern.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from ductpaint.plans.errors import PlanError

URDF = Path(__file__).with_name("robot") / "ductpaint_arm.urdf"
NOZZLE_FRAME = "nozzle"
JOINTS = tuple(f"j{i}" for i in range(1, 11))
ROLLS = (5, 7, 9)  # indices of j6, j8, j10 in q: the hose twists with their sum
HOSE_LIMIT_DEG = 420.0  # total span of the gun's rotation the paint and air hoses allow (paper 2.2.1)
_GEOM_NAMES = {"gun_0": "gun_body", "gun_1": "gun_head"}  # pinocchio numbers a link's collisions
BOOM_BEHIND_INLET_M = 1.9  # boom base behind the inlet, on its axis: the retracted, straight arm has the
# nozzle 0.5 m before the inlet, where the task plan's entry starts


@dataclass(frozen=True)
class Capsule:
    """A collision capsule: the segment from ``a`` to ``b`` in its joint's frame, swept by ``radius`` [m]."""

    name: str  # link name
    joint: int  # pinocchio joint id
    placement: pin.SE3  # capsule frame in the joint frame; the axis is its z
    radius: float
    half_length: float


class Robot:
    """The arm placed in a duct's frame: kinematics, key points, capsules, limits.

    Not thread-safe (holds one pinocchio ``Data``); worker processes load their own.
    """

    def __init__(self, base: pin.SE3 | None = None, urdf: Path = URDF,
                 hose_limit_deg: float = HOSE_LIMIT_DEG) -> None:
        self.urdf = Path(urdf)
        try:
            model = pin.buildModelFromUrdf(str(self.urdf))
            geom = pin.buildGeomFromUrdf(model, str(self.urdf), pin.COLLISION)
        except (RuntimeError, ValueError, OSError) as exc:
            raise PlanError(f"{self.urdf}: cannot load the robot model ({exc})") from None
        names = tuple(model.names[1:])
        if names != JOINTS:
            raise PlanError(f"{self.urdf}: expected joints {', '.join(JOINTS)}, found {', '.join(names)}")
        self.base = pin.SE3.Identity() if base is None else base
        # Place the base: joint 1 hangs from the universe, so prepend the base placement to it and to the
        # base_link frame.
        model.jointPlacements[1] = self.base * model.jointPlacements[1]
        for f in model.frames:
            if f.parentJoint == 0 and f.name != "universe":
                f.placement = self.base * f.placement
        if not model.existFrame(NOZZLE_FRAME):
            raise PlanError(f"{self.urdf}: no {NOZZLE_FRAME!r} frame")
        self.capsules: tuple[Capsule, ...] = tuple(
            Capsule(_GEOM_NAMES.get(o.name, o.name.rsplit("_", 1)[0]), int(o.parentJoint), o.placement,
                    float(o.geometry.radius), float(o.geometry.halfLength))
            for o in geom.geometryObjects
        )
        for c in self.capsules:
            if c.joint == 0:
                raise PlanError(f"{self.urdf}: collision {c.name!r} on the fixed base is not supported")
        # Key points (eq. 25): ends and middle of every capsule axis, as operational frames.
        self.keypoint_names: list[str] = []
        self.keypoint_link: list[int] = []  # capsule index per key point
        for ci, c in enumerate(self.capsules):
            parent_frame = model.getFrameId(model.names[c.joint])
            for tag, z in (("a", -c.half_length), ("m", 0.0), ("b", c.half_length)):
                pl = c.placement * pin.SE3(np.eye(3), np.array([0.0, 0.0, z]))
                name = f"kp_{c.name}_{tag}"
                model.addFrame(pin.Frame(name, c.joint, parent_frame, pin.SE3(np.eye(3), pl.translation),
                                         pin.FrameType.OP_FRAME))
                self.keypoint_names.append(name)
                self.keypoint_link.append(ci)
        self.model = model
        self.data = model.createData()
        self.nozzle_id = model.getFrameId(NOZZLE_FRAME)
        self.keypoint_ids = [model.getFrameId(n) for n in self.keypoint_names]
        # which joints move each key point (the chain is serial: joints 1..j carry joint j)
        self._kp_support = np.array([[1.0 if v <= self.capsules[ci].joint else 0.0
                                      for v in range(1, model.nv + 1)] for ci in self.keypoint_link])
        # the same points and the capsules as arrays in their joints' frames: read from the joint placements in
        # one vectorised step (pinocchio's per-frame Python access is the IK's costliest part otherwise)
        self._kp_joint = np.array([self.capsules[ci].joint for ci in self.keypoint_link])
        self._kp_local = np.array([model.frames[i].placement.translation for i in self.keypoint_ids])
        self._cap_joint = np.array([c.joint for c in self.capsules])
        self._cap_local = np.array([c.placement.homogeneous for c in self.capsules])
        self._half = np.array([c.half_length for c in self.capsules])
        self._H: np.ndarray | None = None  # joint placements (njoints, 4, 4) at the last update, read lazily
        self.lower = model.lowerPositionLimit.copy()
        self.upper = model.upperPositionLimit.copy()
        self.velocity_max = model.velocityLimit.copy()
        self.hose_limit_rad = math.radians(hose_limit_deg) / 2.0  # |q6 + q8 + q10| <= half the span
        self.nq = model.nq

    # --- kinematics -------------------------------------------------------------------------------------

    def update(self, q: np.ndarray, jacobians: bool = False) -> None:
        """Forward kinematics (eq. 22) of every frame at ``q``; with ``jacobians``, the joint Jacobians too."""
        if jacobians:
            pin.computeJointJacobians(self.model, self.data, q)
        else:
            pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        self._H = None

    def _joint_placements(self) -> np.ndarray:
        """(njoints, 4, 4) joint placements in the duct frame at the last :meth:`update`."""
        if self._H is None:
            self._H = np.array([M.homogeneous for M in self.data.oMi])
        return self._H

    def nozzle(self, q: np.ndarray | None = None) -> pin.SE3:
        """The nozzle frame in the duct frame (after :meth:`update`, or at ``q``)."""
        if q is not None:
            self.update(q)
        return self.data.oMf[self.nozzle_id]

    def nozzle_jacobian(self) -> np.ndarray:
        """6 x n Jacobian of the nozzle (linear; angular), world-aligned, after ``update(q, jacobians=True)``."""
        return pin.getFrameJacobian(self.model, self.data, self.nozzle_id, pin.LOCAL_WORLD_ALIGNED)

    def keypoints(self, q: np.ndarray | None = None) -> np.ndarray:
        """(k, 3) key points in the duct frame (after :meth:`update`, or at ``q``)."""
        if q is not None:
            self.update(q)
        H = self._joint_placements()[self._kp_joint]
        return np.einsum("kij,kj->ki", H[:, :3, :3], self._kp_local) + H[:, :3, 3]

    def keypoint_jacobians(self, points: np.ndarray | None = None, index: np.ndarray | None = None) -> np.ndarray:
        """(k, 3, n) translational Jacobians of the key points, after ``update(q, jacobians=True)``.

        From pinocchio's world-frame joint Jacobians (``data.J``, spatial velocities at the world origin):
        a point p on joint j moves with v = v_O + ω × p over the joints that carry j; the same as
        ``getFrameJacobian(..., LOCAL_WORLD_ALIGNED)`` per frame (tested), in one vectorised step. With
        ``index``: of those key points only (``points`` then holds just them).
        """
        pts = self.keypoints() if points is None else points
        support = self._kp_support if index is None else self._kp_support[index]
        return self._point_jacobians(pts, support)

    def point_jacobians(self, points: np.ndarray, joints: np.ndarray) -> np.ndarray:
        """(k, 3, n) translational Jacobians of points (k, 3, duct frame) fixed to the pinocchio joints
        ``joints`` (k,), after ``update(q, jacobians=True)``: as :meth:`keypoint_jacobians`, for any point."""
        joints = np.asarray(joints)
        support = (np.arange(1, self.model.nv + 1)[None, :] <= joints[:, None]).astype(float)
        return self._point_jacobians(np.atleast_2d(points), support)

    def _point_jacobians(self, pts: np.ndarray, support: np.ndarray) -> np.ndarray:
        J = self.data.J
        Jv, Jw = J[:3], J[3:]
        # ω × p for every column: −p × ω
        cross = np.stack([pts[:, 1, None] * Jw[2] - pts[:, 2, None] * Jw[1],
                          pts[:, 2, None] * Jw[0] - pts[:, 0, None] * Jw[2],
                          pts[:, 0, None] * Jw[1] - pts[:, 1, None] * Jw[0]], axis=1)  # p × ω (k, 3, n)
        return (Jv[None] - cross) * support[:, None, :]

    def capsule_frames(self) -> np.ndarray:
        """(m, 4, 4) each capsule's frame in the duct frame (z along its axis), after :meth:`update`."""
        return np.matmul(self._joint_placements()[self._cap_joint], self._cap_local)

    def capsule_segments(self, q: np.ndarray | None = None, frames: np.ndarray | None = None) -> np.ndarray:
        """(m, 2, 3) end points of every capsule axis in the duct frame; from ``frames`` (…, m, 4, 4), as
        :meth:`capsule_frames` gives them (of one or many configurations), (…, m, 2, 3)."""
        if q is not None:
            self.update(q)
        F = self.capsule_frames() if frames is None else frames
        axis = F[..., :3, 2] * self._half[:, None]
        return np.stack([F[..., :3, 3] - axis, F[..., :3, 3] + axis], axis=-2)

    # --- limits -----------------------------------------------------------------------------------------

    def hose_twist(self, q: np.ndarray) -> np.ndarray:
        """q6 + q8 + q10 [rad]: how far the hoses are twisted (rows of q, or one q)."""
        q = np.asarray(q)
        return q[..., ROLLS[0]] + q[..., ROLLS[1]] + q[..., ROLLS[2]]

    def limit_problems(self, q: np.ndarray, t: np.ndarray | None = None) -> list[str]:
        """Joint-limit and hose-limit violations of the configurations ``q`` (N, n), one line each."""
        q = np.atleast_2d(q)
        out = []
        tol = 1e-9
        for i, name in enumerate(JOINTS):
            bad = np.flatnonzero((q[:, i] < self.lower[i] - tol) | (q[:, i] > self.upper[i] + tol))
            if bad.size:
                k = int(bad[0])
                when = f" at t = {t[k]:.3f} s" if t is not None else f" at sample {k}"
                out.append(f"joint {name}{when}: {q[k, i]:.6g} outside [{self.lower[i]:g}, {self.upper[i]:g}]")
        tw = self.hose_twist(q)
        bad = np.flatnonzero(np.abs(tw) > self.hose_limit_rad + tol)
        if bad.size:
            k = int(bad[0])
            when = f" at t = {t[k]:.3f} s" if t is not None else f" at sample {k}"
            out.append(f"hose{when}: total roll q6+q8+q10 = {math.degrees(tw[k]):.1f} deg beyond "
                       f"±{math.degrees(self.hose_limit_rad):.0f} deg")
        return out


def base_in_duct(p0: np.ndarray, t0: np.ndarray, n0: np.ndarray,
                 behind_m: float = BOOM_BEHIND_INLET_M) -> pin.SE3:
    """The boom's base: ``behind_m`` behind the inlet centre ``p0`` on the inlet axis ``t0``; y along ``n0``."""
    x = np.asarray(t0, float) / np.linalg.norm(t0)
    y = np.asarray(n0, float) - np.dot(n0, x) * x
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    return pin.SE3(np.column_stack([x, y, z]), np.asarray(p0, float) - behind_m * x)


def load_robot(duct=None, behind_m: float = BOOM_BEHIND_INLET_M, hose_limit_deg: float = HOSE_LIMIT_DEG,
               start_radial: np.ndarray | None = None, urdf: Path = URDF, height_m: float = 0.0,
               lateral_m: float = 0.0) -> Robot:
    """The arm, with its base placed for ``duct`` (a :class:`ductpaint.plans.duct.Duct`; None: base at the origin).

    ``start_radial`` is the direction from the duct axis to where the rings start and end. The base is
    turned about the boom so that its y axis (where the spray points with every roll at zero) is opposite:
    a ring then sweeps the hose's total roll from −180° to +180° (or back), the middle of its 420°.
    ``height_m`` and ``lateral_m`` move the boom axis off the inlet axis (up, right: :func:`base_in_duct`).
    """
    if duct is None:
        return Robot(None, urdf, hose_limit_deg)
    p0, t0, n0, b0 = duct.frame(0.0)
    y = n0 if start_radial is None else -np.asarray(start_radial, float)
    # the offsets are in the duct's inlet frame (n0 up, b0 right), whatever way the base is turned
    off = height_m * np.asarray(n0, float) + lateral_m * np.asarray(b0, float)
    return Robot(base_in_duct(np.asarray(p0, float) + off, t0, y, behind_m), urdf, hose_limit_deg)
