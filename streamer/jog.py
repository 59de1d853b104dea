"""Hold-to-run jog: one joint at a time at a reduced speed, computed in the cycle with Ruckig's velocity interface.

Each cycle :meth:`Jog.step` moves every joint toward its wanted velocity (the jogged joint's, 0 for the others)
within the joint's acceleration and jerk limits (one ``Ruckig.update``: no blocking, no waypoints). Ruckig's
community build ignores position limits, so before a step is taken the brake from the state it leads to is
computed whole (``Ruckig.calculate`` to velocity 0, its exact ``position_extrema``); when that brake would pass a
limit, the joint brakes now instead. From rest inside the limits that keeps every later brake inside them: the
axis stops at the limit, jerk-limited, never beyond it.

Speed: per joint ``jog.max_velocity`` of cell.yaml, and never more than :data:`NOZZLE_MAX_M_S` at the nozzle
(ISO 10218's reduced speed): a revolute joint's cap is that speed over the longest lever from its axis to the
nozzle the shipped robot model allows (:func:`nozzle_levers`).
"""

from __future__ import annotations

import functools

import numpy as np
from ruckig import ControlInterface, InputParameter, OutputParameter, Result, Ruckig, Synchronization, Trajectory

from ductpaint.cell import CellConfig
from ductpaint.streamer.freemove import SAFETY

NOZZLE_MAX_M_S = 0.25  # ISO 10218-1 reduced speed at the tool
NOZZLE_JOG_M_S = 0.1  # a nozzle jog at 100 %: along the spray axis or the boom axis
NOZZLE_AXES = ("spray", "boom")
DAMPING = 0.05  # damped least squares near singular configurations [m]
NOZZLE_UPDATE_CYCLES = 10  # a nozzle jog's joint velocities are made again every this many cycles
HOLD_S = 0.2  # a jog command holds this long: the client repeats it sooner, or the axis stops (deadman)
REST = 1e-9  # [m/s | rad/s, m/s² ...] at rest below this


def nozzle_levers(cell: CellConfig) -> np.ndarray:
    """Per joint, an upper bound [m] on the nozzle's speed per unit joint speed, over every configuration: 1 for
    a prismatic joint; for a revolute one the sum of the fixed offsets from its frame to the nozzle along the
    chain of the shipped model (pinocchio's joint placements and the nozzle frame): the triangle inequality
    bounds the distance from its axis to the nozzle by it, whatever the joints after it do."""
    names, levers = _model_levers()
    if cell.joint_names != names:
        raise ValueError(f"jog is not possible: the cell's joints {', '.join(cell.joint_names)} are not the robot "
                         f"model's ({', '.join(names)}): the nozzle speed cannot be bounded")
    return np.array([1.0 if j.kind == "prismatic" else lever for j, lever in zip(cell.joints, levers, strict=True)])


@functools.cache
def _model() -> tuple:
    """The shipped robot model (pinocchio), loaded once per process when a job is first made, and the id of its
    nozzle frame."""
    from ductpaint.plans.robot import NOZZLE_FRAME, Robot

    model = Robot().model
    return model, model.getFrameId(NOZZLE_FRAME)


@functools.cache
def _model_levers() -> tuple[tuple[str, ...], tuple[float, ...]]:
    from ductpaint.plans.robot import JOINTS

    model, nozzle_id = _model()
    nozzle = float(np.linalg.norm(model.frames[nozzle_id].placement.translation))
    levers = []
    for jid in range(1, model.njoints):  # pinocchio's joint ids: 0 is the universe
        after = sum(float(np.linalg.norm(model.jointPlacements[k].translation)) for k in range(jid + 1, model.njoints))
        levers.append(after + nozzle)
    return JOINTS, tuple(levers)


def jog_caps(cell: CellConfig, levers: np.ndarray) -> np.ndarray:
    """The jog speed of each joint at 100 %: its ``jog.max_velocity``, held to the nozzle's reduced speed."""
    return np.array([min(j.jog_max_velocity, NOZZLE_MAX_M_S / lever) for j, lever in zip(cell.joints, levers,
                                                                                         strict=True)])


class Jog:
    """The jog's motion from rest; :meth:`step` once per cycle with the wanted velocity per joint."""

    def __init__(self, cell: CellConfig, period_s: float) -> None:
        n = len(cell.joints)
        self.n = n
        self.q_min = np.array([j.position_min for j in cell.joints])
        self.q_max = np.array([j.position_max for j in cell.joints])
        self._otg = Ruckig(n, period_s)
        self._brake_otg = Ruckig(n)
        self._traj = Trajectory(n)
        self._out = OutputParameter(n)
        self._inp = self._input(cell)
        self._brake = self._input(cell)
        self.v = np.zeros(n)
        self.a = np.zeros(n)
        self.q = np.zeros(n)

    @staticmethod
    def _input(cell: CellConfig) -> InputParameter:
        inp = InputParameter(len(cell.joints))
        inp.control_interface = ControlInterface.Velocity
        inp.synchronization = Synchronization.No
        inp.max_velocity = [j.velocity_max * SAFETY for j in cell.joints]
        inp.max_acceleration = [j.acceleration_max * SAFETY for j in cell.joints]
        inp.max_jerk = [j.jerk_max * SAFETY for j in cell.joints]
        inp.target_velocity = [0.0] * len(cell.joints)
        inp.target_acceleration = [0.0] * len(cell.joints)
        return inp

    def start(self, q: np.ndarray) -> None:
        """At rest at ``q``."""
        self.q = np.array(q, dtype=float)
        self.v[:] = 0.0
        self.a[:] = 0.0
        inp = self._inp
        inp.current_position = self.q.tolist()
        inp.current_velocity = [0.0] * self.n
        inp.current_acceleration = [0.0] * self.n

    @property
    def at_rest(self) -> bool:
        return bool(np.all(np.abs(self.v) < REST) and np.all(np.abs(self.a) < REST))

    def step(self, want: np.ndarray, together: bool = False) -> np.ndarray:
        """The next setpoint toward the velocities ``want`` [m/s | rad/s], braking where a limit is near (every
        joint at once when ``together``: a nozzle jog whose joints must keep to their ratio)."""
        if not want.any() and self.at_rest:
            return self.q  # nothing asked, nothing moving: no Ruckig to run
        target = [float(x) for x in want]
        out = self._advance(target)
        over = self._brake_passes(out)
        if over:
            for i in range(self.n) if together else over:
                target[i] = 0.0
            out = self._advance(target)
        out.pass_to_input(self._inp)
        self.q = np.clip(np.array(out.new_position), self.q_min, self.q_max)  # rounding at a limit, no more
        self.v = np.array(out.new_velocity)
        self.a = np.array(out.new_acceleration)
        return self.q

    def _advance(self, target: list[float]) -> OutputParameter:
        self._inp.target_velocity = target
        result = self._otg.update(self._inp, self._out)
        if result not in (Result.Working, Result.Finished):
            raise ArithmeticError(f"jog: Ruckig returned {result}")
        return self._out

    def _brake_passes(self, out: OutputParameter) -> list[int]:
        """The joints whose brake from the state ``out`` leads to would end beyond a position limit."""
        b = self._brake
        b.current_position = out.new_position
        b.current_velocity = out.new_velocity
        b.current_acceleration = out.new_acceleration
        if self._brake_otg.calculate(b, self._traj) not in (Result.Working, Result.Finished):
            raise ArithmeticError("jog: Ruckig could not compute the brake")
        return [i for i, ext in enumerate(self._traj.position_extrema)
                if ext.min < self.q_min[i] or ext.max > self.q_max[i]]


class NozzleJog:
    """The joint velocities that move the nozzle along the spray axis (the nozzle frame's z) or the boom axis (the
    robot base's x: the duct's inlet axis) with its orientation held: damped least squares on the shipped model's
    6-D nozzle Jacobian, q̇ = Jᵀ (J Jᵀ + λ² I)⁻¹ [v e; 0] (it never makes the nozzle faster than v), then scaled
    down together until every joint is within its jog cap."""

    def __init__(self, caps: np.ndarray) -> None:
        import pinocchio as pin

        self._pin = pin
        self.model, self.nozzle_id = _model()
        self.data = self.model.createData()  # this job's own: pinocchio's Data is not shared between threads
        self.caps = np.asarray(caps, dtype=float)

    def velocities(self, q: np.ndarray, axis: str, direction: int, speed_m_s: float) -> np.ndarray:
        pin, model, data = self._pin, self.model, self.data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        jac = pin.getFrameJacobian(model, data, self.nozzle_id, pin.LOCAL_WORLD_ALIGNED)
        e = data.oMf[self.nozzle_id].rotation[:, 2] if axis == "spray" else np.array([1.0, 0.0, 0.0])
        xd = np.concatenate([direction * speed_m_s * e, np.zeros(3)])
        qd = jac.T @ np.linalg.solve(jac @ jac.T + DAMPING**2 * np.eye(6), xd)
        peak = np.max(np.abs(qd) / self.caps)
        return qd / peak if peak > 1.0 else qd
