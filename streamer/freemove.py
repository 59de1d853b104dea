"""Free joint moves with the multi-DOF Ruckig: the approach to a plan's start, going home, and the brake.

Only for moves whose path is free to choose (outside the duct): every joint starts and ends together
(time synchronisation), each within its v/a/j limits. Ruckig's intermediate waypoints (the cloud-backed part
of its community build) are never used: one target state per move.

Position limits: the community Ruckig ignores ``min_position`` / ``max_position`` (only Ruckig Pro honours
them), so a move is computed whole before it starts (``Ruckig.calculate``) and its exact position extrema
(``Trajectory.position_extrema``: the profile's turning points, not samples) are checked against the cell's
limits; a move to a target that would pass a limit on the way is refused and nothing moves. The setpoints are
then taken from that same trajectory (``at_time``), so what was checked is what runs.
"""

from __future__ import annotations

import numpy as np
from ruckig import ControlInterface, InputParameter, Result, Ruckig, Synchronization, Trajectory

from ductpaint.cell import CellConfig
from ductpaint.streamer.errors import StreamerError

SAFETY = 0.99  # plan free moves a little inside the limits
LIMIT_TOL = 1e-9  # [m|rad] a move may end exactly at a limit


class OutsideLimits(StreamerError):
    """A free move whose trajectory would leave a joint's position limits: not started."""


class FreeMove:
    """A time-synchronised jerk-limited move of all joints; :meth:`step` once per cycle."""

    def __init__(self, cell: CellConfig, period_s: float) -> None:
        n = len(cell.joints)
        self.period_s = period_s
        self.names = cell.joint_names
        self.q_min = [j.position_min for j in cell.joints]
        self.q_max = [j.position_max for j in cell.joints]
        self._otg = Ruckig(n, period_s)
        self._inp = InputParameter(n)
        self._traj = Trajectory(n)
        self._inp.max_velocity = [j.velocity_max * SAFETY for j in cell.joints]
        self._inp.max_acceleration = [j.acceleration_max * SAFETY for j in cell.joints]
        self._inp.max_jerk = [j.jerk_max * SAFETY for j in cell.joints]
        self._inp.synchronization = Synchronization.Time
        self.n = n
        self.q = np.zeros(n)
        self.v = np.zeros(n)
        self.a = np.zeros(n)
        self.finished = True
        self.duration_s = 0.0
        self._k = 0

    def start(self, q: np.ndarray, v: np.ndarray, a: np.ndarray, target: np.ndarray | None) -> None:
        """From the state (q, v, a) to ``target`` at rest; ``target=None`` brakes to rest where it can.

        Raises :class:`OutsideLimits` (and leaves the current move as it was) when the move to ``target``
        would take a joint outside its position limits. A brake is never refused: where it ends follows
        from the state it starts in (the job's limit guard holds the setpoints at the limits).
        """
        inp = self._inp
        inp.current_position = [float(x) for x in q]
        inp.current_velocity = [float(x) for x in v]
        inp.current_acceleration = [float(x) for x in a]
        inp.target_velocity = [0.0] * self.n
        inp.target_acceleration = [0.0] * self.n
        if target is None:
            inp.control_interface = ControlInterface.Velocity
            inp.synchronization = Synchronization.No
        else:
            inp.control_interface = ControlInterface.Position
            inp.synchronization = Synchronization.Time
            inp.target_position = [float(x) for x in target]
        traj = Trajectory(self.n)
        result = self._otg.calculate(inp, traj)
        if result not in (Result.Working, Result.Finished):
            raise ArithmeticError(f"free move: Ruckig returned {result}")
        if target is not None:
            for name, ext, lo, hi in zip(self.names, traj.position_extrema, self.q_min, self.q_max, strict=True):
                if ext.min < lo - LIMIT_TOL or ext.max > hi + LIMIT_TOL:
                    over = ext.max if ext.max > hi + LIMIT_TOL else ext.min
                    raise OutsideLimits(
                        f"free move: joint {name} would reach {over:.6g} on the way, outside its limits "
                        f"[{lo:g}, {hi:g}]: not started")
        self._traj = traj
        self.q, self.v, self.a = np.array(q, float), np.array(v, float), np.array(a, float)
        self.finished = False
        self.duration_s = float(traj.duration)
        self._k = 0

    def step(self) -> np.ndarray:
        """The next position setpoint; sets :attr:`finished` when the move has ended."""
        if self.finished:
            return self.q
        self._k += 1
        t = self._k * self.period_s
        if t >= self.duration_s:
            q, _, _ = self._traj.at_time(self.duration_s)
            self.q = np.array(q)
            self.v[:] = 0.0
            self.a[:] = 0.0
            self.finished = True
            return self.q
        q, v, a = self._traj.at_time(t)
        self.q, self.v, self.a = np.array(q), np.array(v), np.array(a)
        return self.q
