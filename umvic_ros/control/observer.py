"""Generalised-momentum observer of the external joint torque (sensing only; design note sec. 9).

De Luca and Mattone (2003); Haddadin, De Luca, Albu-Schaeffer (2017, a survey). The link
equation M(q) q'' + C(q, q') q' + g(q) = tau_s + tau_e (tau_s the spring torque on the link,
tau_e the external torque) gives, for the generalised momentum p = M(q) q' and with
M' = C + C^T,

    p' = C^T q' + tau_s - g + tau_e

and the residual

    r(t) = K_O [ p(t) - p(0) - integral_0^t (C^T q' + tau_s - g + r) ds ]

obeys r' = K_O (tau_e - r): per joint a first-order low pass of the external torque with
bandwidth K_O (rad/s), without any acceleration. Discrete form, per control step k of length
dt_k (the loop's sample-and-hold; the trapezoid on beta, r held from step k-1):

    beta_k = C(q_k, q'_k)^T q'_k + tau_s,k - g(q_k)
    I_k    = I_{k-1} + dt_k (0.5 (beta_k + beta_{k-1}) + r_{k-1})
    r_k    = K_O (p_k - p_0 - I_k)

so that r_k = (1 - K_O dt) r_{k-1} + K_O dt tau_e: monotone for K_O dt <= 1 (the loader asks
K_O <= loop.rate_hz). A gap longer than 1 / K_O between two updates (a lost or invalid state)
restarts the observer there (``restarts`` counts it): r = 0, p_0 = M(q) q'.

tau_s: Baxter's joint_states effort is the deflection torque K (th - q). The flexure damping
D (th' - q') acts on the link too: with ``spring_damping`` it is added from the measured motor
and link velocities and the SEA file's D; without it (a robot with no motor velocity) r carries
a bias of -D (th' - q') (measured on the exact plant, 0.5 Hz motor motion: 0.18 Nm on s1).
Model errors (masses, friction, an uncompensated gravity spring) appear in r directly.

M, C, g: pinocchio on the law's URDF (``model.arm.ArmModel``), with the observer's own
pinocchio data. The law does not use any of them: this is sensing for the contact trigger.

The hand wrench (force, torque at the ``frame`` origin, base axes; the simulator's wrench is
in the same frame, ``left_hand``) is the damped least-squares solution of J^T w = r,
``w = (J J^T + lam2 I)^-1 J r``, J the 6 x n frame Jacobian (LOCAL_WORLD_ALIGNED). A contact
on the forearm is mapped as if it acted at the hand, as the simulator's joint-torque estimate
and Baxter's endpoint estimate do.

Pure numpy and pinocchio, no rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin


@dataclass(frozen=True)
class ObserverConfig:
    """The validated ``observer`` section: K_O rad/s (> 0), spring_damping (bool), frame (a
    frame of the URDF), dls_damping lambda^2 ([0, 1], m^2-like units of J J^T)."""

    K_O: float = 100.0
    spring_damping: bool = True
    frame: str = "left_hand"
    dls_damping: float = 1e-4


class MomentumObserver:
    """The observer of the module docstring. Arrays in model joint order.

        obs = MomentumObserver(model, ObserverConfig(K_O=100.0))
        obs.reset(q, dq)                              # r = 0, p_0 = M(q) q'
        r, w = obs.update(dt, q, dq, tau_s, dtheta)   # (n,) Nm, (6,) N and Nm (own buffers)
    """

    def __init__(self, model, cfg: ObserverConfig) -> None:
        """Args: model: ``ArmModel``; cfg: the ``observer`` section. Raises ValueError for an
        unknown frame, K_O <= 0 or a negative dls_damping."""
        if not (cfg.K_O > 0.0 and np.isfinite(cfg.K_O)):
            raise ValueError(f"observer: K_O = {cfg.K_O} must be finite and > 0")
        if not (cfg.dls_damping >= 0.0 and np.isfinite(cfg.dls_damping)):
            raise ValueError(f"observer: dls_damping = {cfg.dls_damping} must be finite and >= 0")
        self.cfg = cfg
        self.model = model
        self.n = n = model.n
        self._pm = model.model
        self._pd = self._pm.createData()
        self.fid = model.frame_id(cfg.frame)
        self.K_O = float(cfg.K_O)
        self.max_gap = 1.0 / self.K_O
        self.D = np.asarray(model.sea.D, float) if cfg.spring_damping else None
        self._L = float(cfg.dls_damping) * np.eye(6)
        self.r = np.zeros(n)
        self.wrench = np.zeros(6)
        self._I = np.zeros(n)
        self._p0 = np.zeros(n)
        self._p = np.zeros(n)
        self._beta = np.zeros(n)
        self._beta_prev = np.zeros(n)
        self._tmp = np.zeros(n)
        self._started = False
        self.steps = 0
        self.restarts = 0

    def momentum(self, q: np.ndarray, dq: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """p = M(q) q' (n,) (kg m^2 rad/s); into ``out`` when given. pinocchio's crba fills
        the upper triangle of M only: p = U q' + (U^T - diag U) q'."""
        U = pin.crba(self._pm, self._pd, q)
        out = np.empty(self.n) if out is None else out
        np.dot(np.triu(U), dq, out=out)
        out += np.triu(U, 1).T @ dq
        return out

    def reset(self, q: np.ndarray, dq: np.ndarray) -> None:
        """Start at this state: r = 0, the integral 0, p_0 = M(q) q'."""
        self.momentum(q, dq, self._p0)
        self._I[:] = 0.0
        self.r[:] = 0.0
        self.wrench[:] = 0.0
        self._started = False

    def update(self, dt: float, q: np.ndarray, dq: np.ndarray, tau_s: np.ndarray,
               dtheta: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """One step (module docstring) on the state (q rad, q' rad/s, tau_s = K (th - q) Nm,
        th' rad/s: only used with ``spring_damping``) dt s after the previous one (the first
        update after ``reset`` ignores dt). Returns (r (n,) Nm, hand wrench (6,): force N, torque
        Nm); the observer's own buffers, overwritten by the next call. A dt above 1 / K_O
        restarts the observer at this state (``restarts``) and returns zeros."""
        if self._started and dt > self.max_gap:
            self.restarts += 1
            self.reset(q, dq)
        pm, d = self._pm, self._pd
        beta = self._beta
        C = pin.computeCoriolisMatrix(pm, d, q, dq)
        np.dot(dq, C, out=beta)  # C^T q'
        beta += tau_s
        beta -= pin.computeGeneralizedGravity(pm, d, q)
        if self.D is not None and dtheta is not None:
            np.subtract(dtheta, dq, out=self._tmp)
            self._tmp *= self.D
            beta += self._tmp
        if not self._started:
            self._beta_prev[:] = beta
            self._started = True
            dt = 0.0
        if dt > 0.0:  # I += dt (0.5 (beta + beta_prev) + r_prev)
            np.add(beta, self._beta_prev, out=self._tmp)
            self._tmp *= 0.5
            self._tmp += self.r
            self._tmp *= dt
            self._I += self._tmp
        self._beta_prev[:] = beta
        r = self.r
        np.subtract(self.momentum(q, dq, self._p), self._p0, out=r)
        r -= self._I
        r *= self.K_O
        J = pin.computeFrameJacobian(pm, d, q, self.fid, pin.LOCAL_WORLD_ALIGNED)
        self.wrench[:] = np.linalg.solve(J @ J.T + self._L, J @ r)
        self.steps += 1
        return r, self.wrench
