"""Free joint moves with the multi-DOF Ruckig: the approach to a plan's start, going home, and the brake.

Only for moves whose path is free to choose (outside the duct): every joint starts and ends together
(time synchronisation), each within its v/a/j limits and position limits. Ruckig's intermediate waypoints
(the cloud-backed part of its community build) are never used: one target state per move.
"""

from __future__ import annotations

import numpy as np
from ruckig import ControlInterface, InputParameter, OutputParameter, Result, Ruckig, Synchronization

from cell import CellConfig

SAFETY = 0.99  # plan free moves a little inside the limits


class FreeMove:
    """A time-synchronised jerk-limited move of all joints; :meth:`step` once per cycle."""

    def __init__(self, cell: CellConfig, period_s: float) -> None:
        n = len(cell.joints)
        self._otg = Ruckig(n, period_s)
        self._inp = InputParameter(n)
        self._out = OutputParameter(n)
        self._inp.max_velocity = [j.velocity_max * SAFETY for j in cell.joints]
        self._inp.max_acceleration = [j.acceleration_max * SAFETY for j in cell.joints]
        self._inp.max_jerk = [j.jerk_max * SAFETY for j in cell.joints]
        self._inp.min_position = [j.position_min for j in cell.joints]
        self._inp.max_position = [j.position_max for j in cell.joints]
        self._inp.synchronization = Synchronization.Time
        self.n = n
        self.q = np.zeros(n)
        self.v = np.zeros(n)
        self.a = np.zeros(n)
        self.finished = True
        self.duration_s = 0.0

    def start(self, q: np.ndarray, v: np.ndarray, a: np.ndarray, target: np.ndarray | None) -> None:
        """From the state (q, v, a) to ``target`` at rest; ``target=None`` brakes to rest where it can."""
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
        self.q, self.v, self.a = np.array(q, float), np.array(v, float), np.array(a, float)
        self.finished = False
        self.duration_s = 0.0

    def step(self) -> np.ndarray:
        """The next position setpoint; sets :attr:`finished` when the move has ended."""
        if self.finished:
            return self.q
        result = self._otg.update(self._inp, self._out)
        if result not in (Result.Working, Result.Finished):
            raise ArithmeticError(f"free move: Ruckig returned {result}")
        if self._out.new_calculation:
            self.duration_s = float(self._out.trajectory.duration)
        self.q = np.array(self._out.new_position)
        self.v = np.array(self._out.new_velocity)
        self.a = np.array(self._out.new_acceleration)
        self._out.pass_to_input(self._inp)
        if result == Result.Finished:
            self.finished = True
            self.v[:] = 0.0
            self.a[:] = 0.0
        return self.q
