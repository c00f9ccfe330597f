"""Generalised-momentum observer of the external joint torque (sensing only; design note sec. 9).

De Luca and Mattone (2003); Haddadin, De Luca, Albu-Schaeffer (2017, a survey). The link
equation M(q) q'' + C(q, q') q' + g(q) = tau_s + tau_e (tau_s the spring torque on the link,
tau_e the external torque) gives, for the generalised momentum p = M(q) q' and with
M' = C + C^T,

    p' = C^T q' + tau_s - g + tau_e

and the residual

    r(t) = K_O [ p(t) - p(0) - integral_0^t (C^T q' + tau_s - g + r) ds ]

obeys r' = K_O (tau_e - r): per joint a first-order low pass of the external torque with
bandwidth K_O (rad/s), without any acceleration. Since p' - C^T q' = M q'' + C q' (M' - C =
C^T), the same residual is r = K_O [ integral M dq' - integral (tau_s - n + r) ds ] with
n(q, q') = C q' + g (one RNEA pass: no Coriolis matrix). Discrete form, per control step k of
length dt_k (the loop's sample-and-hold; trapezoids on M and on beta, r held from step k-1):

    beta_k = tau_s,k - n(q_k, q'_k)
    S_k    = S_{k-1} + 0.5 (M_k + M_{k-1}) (q'_k - q'_{k-1}) - dt_k (0.5 (beta_k + beta_{k-1}) + r_{k-1})
    r_k    = K_O S_k                                                   (S_0 = 0)

so that r_k = (1 - K_O dt) r_{k-1} + K_O dt tau_e: monotone for K_O dt <= 1 (the loader asks
K_O <= loop.rate_hz). A gap longer than 1 / K_O between two updates (a lost or invalid state)
restarts the observer there (``restarts`` counts it): r = 0.

tau_s: Baxter's joint_states effort is the deflection torque K (th - q). The flexure damping
D (th' - q') acts on the link too: with ``spring_damping`` it is added from the measured motor
and link velocities and the SEA file's D; without it (a robot with no motor velocity) r carries
a bias of -D (th' - q') (measured on the exact plant, 0.5 Hz motor motion: 0.18 Nm on s1).
Model errors (masses, friction, an uncompensated gravity spring) appear in r directly.

M and n = C q' + g: pinocchio (crba, RNEA) on the law's URDF (``model.arm.ArmModel``), with the observer's own
pinocchio data. The law does not use any of them: this is sensing for the contact trigger.

The hand wrench (force, torque at the ``frame`` origin, base axes; the simulator's wrench is
in the same frame, ``left_hand``) is the damped least-squares solution of J^T w = r,
``w = (J J^T + lam2 I)^-1 J r``, J the 6 x n frame Jacobian (LOCAL_WORLD_ALIGNED; with lam2 = 0
at a singular pose the wrench is not finite, and the trigger refuses such samples). A contact
on the forearm is mapped as if it acted at the hand, as the simulator's joint-torque estimate
and Baxter's endpoint estimate do.

Pure numpy and pinocchio, no rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

try:  # numpy's LAPACK gufunc behind np.linalg.solve, without its wrappers: 1.7 against 6.2 us for 6 x 6
    from numpy.linalg import _umath_linalg

    _solve = _umath_linalg.solve1
except (ImportError, AttributeError):  # pragma: no cover - another numpy layout
    _solve = np.linalg.solve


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
        r, w = obs.update(dt, q, dq, tau_s, dtheta)   # (n,) Nm, (6,) N and Nm (own buffers)
        obs.reset()                                   # start again at the next update (r = 0)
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
        self._S = np.zeros(n)
        self._beta = np.zeros(n)
        self._beta_prev = np.zeros(n)
        self._dq_prev = np.zeros(n)
        self._tmp = np.zeros(n)
        self._M_prev = np.zeros((n, n))
        self._Mbar = np.zeros((n, n))
        self._A = np.zeros((6, 6))
        self._lower = np.tril_indices(n, -1)
        qt = 0.5 * (np.asarray(model.q_min, float) + np.asarray(model.q_max, float)) + 0.1
        Mt = np.array(pin.crba(self._pm, self._pd, qt))
        self._full_M = bool(np.abs(np.tril(Mt, -1)).max() > 0.0 and np.allclose(Mt, Mt.T, rtol=0.0, atol=1e-12))
        self._started = False
        self.steps = 0
        self.restarts = 0

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) (n, n), symmetric (the observer's pinocchio data; pinocchio versions whose crba
        fills only the upper triangle are completed here). Overwritten by the next call."""
        M = pin.crba(self._pm, self._pd, q)
        if not self._full_M:
            M[self._lower] = M.T[self._lower]
        return M

    def reset(self) -> None:
        """Start again at the next ``update``: r = 0, the integral 0."""
        self._S[:] = 0.0
        self.r[:] = 0.0
        self.wrench[:] = 0.0
        self._started = False

    def update(self, dt: float, q: np.ndarray, dq: np.ndarray, tau_s: np.ndarray,
               dtheta: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """One step (module docstring) on the state (q rad, q' rad/s, tau_s = K (th - q) Nm,
        th' rad/s: only used with ``spring_damping``) dt s after the previous one (the first
        update after ``reset`` starts the observer: r = 0 there). Returns (r (n,) Nm, hand wrench
        (6,): force N, torque Nm); the observer's own buffers, overwritten by the next call. A dt
        above 1 / K_O restarts the observer at this state (``restarts``)."""
        if self._started and dt > self.max_gap:
            self.restarts += 1
            self.reset()
        pm, d = self._pm, self._pd
        beta, tmp = self._beta, self._tmp
        np.subtract(tau_s, pin.nonLinearEffects(pm, d, q, dq), out=beta)
        if self.D is not None and dtheta is not None:
            np.subtract(dtheta, dq, out=tmp)
            tmp *= self.D
            beta += tmp
        M = self.mass_matrix(q)
        if self._started:  # S += 0.5 (M + M_prev) (dq - dq_prev) - dt (0.5 (beta + beta_prev) + r_prev)
            Mb = self._Mbar
            np.add(M, self._M_prev, out=Mb)
            np.subtract(dq, self._dq_prev, out=tmp)
            self._S += 0.5 * (Mb @ tmp)
            np.add(beta, self._beta_prev, out=tmp)
            tmp *= 0.5
            tmp += self.r
            tmp *= dt
            self._S -= tmp
        self._started = True
        self._M_prev[:] = M
        self._dq_prev[:] = dq
        self._beta_prev[:] = beta
        r = self.r
        np.multiply(self._S, self.K_O, out=r)
        J = pin.computeFrameJacobian(pm, d, q, self.fid, pin.LOCAL_WORLD_ALIGNED)
        A = self._A
        np.dot(J, J.T, out=A)
        A += self._L
        self.wrench[:] = _solve(A, J @ r)  # A > 0 for dls_damping > 0; else a singular J gives non-finite values
        self.steps += 1
        return r, self.wrench
