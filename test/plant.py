"""A reference integrator of the flexible-joint plant (paper eqs. 1-2), for ROS-free tests.

    M(q) q'' + C q' + D (q' - th') + K (q - th) + g(q) = tau_e
    J th''   + D (th' - q') + K (th - q)                = tau_m

Independent of MuJoCo: link accelerations come from pinocchio's ABA on the same URDF, the
motor side is integrated exactly as written. RK4 with the motor torque held over each control
period (zero-order hold, like a real 2 kHz loop), ``substeps`` RK4 steps per period.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from umvic_ros.control.interface import MeasuredState
from umvic_ros.model import ArmModel


@dataclass
class PlantState:
    q: np.ndarray
    dq: np.ndarray
    theta: np.ndarray
    dtheta: np.ndarray

    def measured(self) -> MeasuredState:
        return MeasuredState(self.q.copy(), self.dq.copy(), self.theta.copy(), self.dtheta.copy())


class SpongPlant:
    """Integrates the plant; ``K``, ``D``, ``J`` default to the model's SEA parameters."""

    def __init__(self, model: ArmModel, dt: float = 5e-4, substeps: int = 4, K=None, D=None, J=None,
                 gravity: bool = True):
        self.model = model
        self.pm = model.model.copy()
        if not gravity:
            self.pm.gravity.linear[:] = 0.0
        self.pd = self.pm.createData()
        self.K = np.array(model.sea.K if K is None else K, dtype=float)
        self.D = np.array(model.sea.D if D is None else D, dtype=float)
        self.J = np.array(model.sea.J if J is None else J, dtype=float)
        self.dt = dt
        self.substeps = substeps
        self.t = 0.0

    def spring_torque(self, x: PlantState) -> np.ndarray:
        """tau_s = K (th - q) + D (th' - q'): the torque the spring applies to the link."""
        return self.K * (x.theta - x.q) + self.D * (x.dtheta - x.dq)

    def accelerations(self, q, dq, th, dth, tau_m, tau_e):
        tau_s = self.K * (th - q) + self.D * (dth - dq)
        ddq = pin.aba(self.pm, self.pd, q, dq, tau_s + tau_e)
        ddth = (tau_m - tau_s) / self.J
        return ddq, ddth

    def _f(self, y, tau_m, tau_e):
        n = self.model.n
        q, dq, th, dth = y[:n], y[n:2 * n], y[2 * n:3 * n], y[3 * n:]
        ddq, ddth = self.accelerations(q, dq, th, dth, tau_m, tau_e)
        return np.concatenate([dq, ddq, dth, ddth])

    def step(self, x: PlantState, tau_m: np.ndarray, tau_e: np.ndarray | None = None) -> PlantState:
        """Advance one control period ``dt`` with tau_m held constant."""
        n = self.model.n
        tau_e = np.zeros(n) if tau_e is None else tau_e
        y = np.concatenate([x.q, x.dq, x.theta, x.dtheta])
        h = self.dt / self.substeps
        for _ in range(self.substeps):
            k1 = self._f(y, tau_m, tau_e)
            k2 = self._f(y + 0.5 * h * k1, tau_m, tau_e)
            k3 = self._f(y + 0.5 * h * k2, tau_m, tau_e)
            k4 = self._f(y + h * k3, tau_m, tau_e)
            y = y + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        self.t += self.dt
        return PlantState(y[:n].copy(), y[n:2 * n].copy(), y[2 * n:3 * n].copy(), y[3 * n:].copy())

    def at_rest(self, q: np.ndarray) -> PlantState:
        """Static equilibrium at link pose q: K (th - q) = g(q), all velocities zero."""
        pin.computeGeneralizedGravity(self.pm, self.pd, q)
        th = q + self.pd.g / self.K
        return PlantState(q.copy(), np.zeros_like(q), th, np.zeros_like(q))

    def energy(self, x: PlantState) -> float:
        """Total mechanical energy (kinetic + gravity + spring)."""
        ke = pin.computeKineticEnergy(self.pm, self.pd, x.q, x.dq) + 0.5 * float(self.J @ x.dtheta**2)
        pe = pin.computePotentialEnergy(self.pm, self.pd, x.q) + 0.5 * float(self.K @ (x.theta - x.q) ** 2)
        return float(ke + pe)
