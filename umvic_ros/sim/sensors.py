"""What the simulated robot measures, with configurable noise and quantisation.

Signals (world file section ``sensors``; std of zero-mean Gaussian noise in ``noise``, a step
in ``quantisation``; 0 = off; one seeded ``numpy.random.Generator`` per simulator):

- link q, q' and motor th, th' (the paper's theta is the motor angle referred to the link side);
- tau_s = K (th - q): what Baxter's SEA deflection sensors measure (no D term: a deflection
  sensor cannot see the flexure's damping force);
- a hand wrench (force, torque at the ``left_hand`` origin, ``base`` axes), from one of
  ``wrench_source``:
    ``joint_torque_estimate`` (default in every world): Baxter has no wrist F/T sensor; its
      endpoint wrench is estimated from the joint torques. Here, as on Baxter, from the
      *measured* signals and the *nominal* model only:  tau_e_hat = g_model(q_meas) - tau_s_meas
      (the link equation at rest, paper eq. 1, with M q'' + C q' neglected), then
      w = argmin |J_hand^T w - tau_e_hat| (damped least squares, ``wrench_dls_damping``).
      It sees contact anywhere on the arm (the bar hits the forearm or wrist), mapped as if at
      the hand, and it also shows unmodelled dynamics and payload as "force" during motion;
      ``tare_wrench()`` removes a constant offset. It is the default because the paper's
      trigger acted on Baxter's endpoint wrench, which is exactly this estimate.
    ``hand_ft``: an ideal F/T sensor between wrist and hand (contact forces on the hand body
      only, plus noise): it never sees forearm contact. For ablations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_SIGNALS = ("q", "dq", "theta", "dtheta", "tau_s", "force", "torque")


@dataclass
class Sensors:
    """One sample of what the robot measures (model joint order, fresh arrays)."""

    time: float
    q: np.ndarray
    dq: np.ndarray
    theta: np.ndarray
    dtheta: np.ndarray
    tau_s: np.ndarray  # K (th - q), as Baxter's SEA deflection sensors measure
    wrench: np.ndarray  # (6,) force (N), torque (Nm) at the hand, base axes, tared

    def measured_state(self):
        """As ``umvic_ros.control.interface.MeasuredState`` (imported lazily)."""
        from umvic_ros.control.interface import MeasuredState

        return MeasuredState(self.q, self.dq, self.theta, self.dtheta, self.wrench)


class SensorModel:
    """Noise + quantisation of each signal, from a world's ``sensors`` section.

    ``state(x)`` treats the stacked (q, dq, theta, dtheta, tau_s) vector, ``wrench(w)`` the
    (force, torque) vector; one Gaussian draw per call and signal group, so the random stream
    (and hence a run) depends only on the seed and the number of calls.
    """

    def __init__(self, cfg: dict, rng: np.random.Generator, n: int):
        self.rng = rng
        for table, what in ((cfg["noise"], "noise"), (cfg["quantisation"], "quantisation")):
            unknown = set(table) - set(_SIGNALS)
            if unknown:
                raise ValueError(f"sensors.{what}: unknown signals {sorted(unknown)}")
            for k, v in table.items():
                v = float(v)
                if not np.isfinite(v) or v < 0:
                    raise ValueError(f"sensors.{what}.{k} must be finite and >= 0, got {v}")

        def vec(table, keys, sizes):
            return np.concatenate([np.full(sz, float(table.get(k, 0.0))) for k, sz in zip(keys, sizes)])

        sk, ss = _SIGNALS[:5], [n] * 5
        wk, ws = _SIGNALS[5:], [3, 3]
        self._state = self._prepare(vec(cfg["noise"], sk, ss), vec(cfg["quantisation"], sk, ss))
        self._wrench = self._prepare(vec(cfg["noise"], wk, ws), vec(cfg["quantisation"], wk, ws))

    @staticmethod
    def _prepare(std, qz):
        mask = qz > 0
        return (std if std.any() else None, (mask, qz[mask]) if mask.any() else None)

    def _apply(self, x, prep):
        std, quant = prep
        if std is not None:
            x = x + self.rng.standard_normal(x.shape[0]) * std
        if quant is not None:
            mask, step = quant
            x[mask] = np.round(x[mask] / step) * step
        return x

    def state(self, x: np.ndarray) -> np.ndarray:
        return self._apply(x, self._state)

    def wrench(self, w: np.ndarray) -> np.ndarray:
        return self._apply(w, self._wrench)


class WrenchSolver:
    """w minimising |J^T w - tau|^2 + lam2 |w|^2, i.e. w = (J J^T + lam2 I)^-1 J tau (Cholesky)."""

    def __init__(self, lam2: float):
        if not (np.isfinite(lam2) and lam2 >= 0):
            raise ValueError(f"sensors.wrench_dls_damping must be >= 0, got {lam2}")
        self._L = lam2 * np.eye(6)
        self._w = np.zeros(6)

    def __call__(self, J: np.ndarray, tau: np.ndarray) -> np.ndarray:
        import mujoco

        A = J @ J.T + self._L
        mujoco.mju_cholFactor(A, 0.0)
        mujoco.mju_cholSolve(self._w, A, J @ tau)
        return self._w.copy()
