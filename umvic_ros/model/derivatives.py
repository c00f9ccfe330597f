"""Time derivatives of the rigid-body dynamics, link acceleration/jerk from the SEA state, and a
Tustin dirty-derivative filter (baseline note ../shared/design/baseline-controllers.md, sec. 2, 8.3).

For the full-model comparison controllers only (``esp``, ``umvic_full_model``); the UMVIC law
itself needs only g(q) and its rates (``ArmModel.gravity_rates``).

API (all arrays 1-D float64, length n, model joint order)::

    from umvic_ros.model.derivatives import RigidBodyRates, TustinDifferentiator
    rb = RigidBodyRates(model)                       # owns its pinocchio data; not thread-safe

    # (a) inverse dynamics ID = M(q) q'' + C(q, q') q' + g(q) along a known trajectory and its
    #     first two time derivatives (q'''' enters d2/dt2 ID through M q''''):
    ID, dID, ddID = rb.inverse_dynamics_rates(q, dq, ddq, d3q, d4q)
    #     e.g. th_d of the full link equation with D = 0:  th_d = q_d + K^-1 ID(q_d, q_d', q_d''),
    #     th_d' = q_d' + K^-1 dID, th_d'' = q_d'' + K^-1 ddID  (with D > 0 see ``umvic_full_model``).

    # the same for the "Slotine-Li" form  F = M(q) a + C(q, q') w + g(q)  with its own a(t), w(t)
    # (ESP's n_E = F(q, q', w = q_d', a = q_d'') - D_q (q' - q_d')):
    F, dF, ddF = rb.mixed_dynamics_rates(q, dq, ddq, d3q, w, dw, ddw, a, da, dda)

    # (b) link acceleration and jerk from the measured state through the model (tau_e = 0):
    ddq = rb.link_acceleration(q, dq, theta, dtheta)            # includes D (th' - q')
    d3q = rb.link_jerk(q, dq, ddq, theta, dtheta)               # D = 0 design model
    d3q = rb.link_jerk(q, dq, ddq, theta, dtheta, tau_m=u)      # adds D (th'' - q''), th'' from u

    # (c) filtered (dirty) differentiation, n channels, preallocated:
    f = TustinDifferentiator(n, tau=1 / (2 pi 200));  f.reset(x0);  v = f.update(x, dt)

Method for (a) (the "exact-ish" route of note sec. 2, improved):
* ID and d/dt ID are exact (to rounding): d/dt ID = dID/dq q' + dID/dv q'' + M(q) q''' with the
  analytic derivatives of pinocchio's ``computeRNEADerivatives``.
* d2/dt2 ID is a central difference of that exact first derivative along the Taylor polynomial
  of the trajectory (cubic in s for q, q', q''; exact for the second derivative at s = 0), step
  ``h`` = ``RATE_STEP`` / rho, where rho = max(1, |q'|, |q''|^(1/2), |q'''|^(1/3), |q''''|^(1/4))
  (inf norms, 1/s) is the trajectory's own time scale, so the step is scale invariant. Error
  h^2/6 |d^4 ID/dt^4| (truncation) + eps |dID| / h (rounding). Measured on the 7-joint arm
  (test/test_derivatives.py, against a high-order finite difference of ID along an analytic
  trajectory and against a closed-form 2-link arm with exact Taylor arithmetic): d/dt ID to
  ~1e-12 relative, d2/dt2 ID to ~1e-9 relative (the reference's floor), vs ~1e-7 / 1e-5 quoted
  for the plain 3-point recipe of note sec. 2 item 3. Cost: 1 RNEA + 3 RNEA-derivative calls.
* The mixed form F = M a + C(q, q') w + g uses the symmetry of pinocchio's Christoffel-based
  C(q, v) w = C(q, w) v (checked in the tests): 4 (M a + C(q, v) w) = ID(q, v + w, 2 a) -
  ID(q, v - w, -2 a), so F and its rates are two ID paths (above) plus gravity.

Method for (b) (note sec. 2): with tau_J = K (th - q) + D (th' - q') and tau_e = 0,
``q'' = M^-1 [tau_J - C q' - g]`` = ABA(q, q', tau_J) (exact, static in the state). The jerk follows
from d/dt of the link equation, ``M q''' = K (th' - q') + D (th'' - q'') - beta_1`` with
beta_1 = dID/dq q' + dID/dv q'' (exact, pinocchio derivatives). With the D = 0 design model the
D term is dropped (static in the state). With D > 0 it depends on the CURRENT input through
th'' = J^-1 (tau_m - tau_J) (relative degree 3, note sec. 2, A'): pass ``tau_m`` (e.g. the previous
command, a one-step delay) to include it. Contact (tau_e != 0) biases both by M^-1 tau_e (and
its derivative): the model-based estimates are for free motion.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

#: Relative step of the central difference for d2/dt2 (dimensionless; h = RATE_STEP / rho s).
#: From an error-vs-step scan on the 7-joint arm (random sinusoids, 1-15 rad/s): the error of
#: d2/dt2 ID relative to its size was 1.5e-7 at 2e-4, 4.6e-6 at 1e-3 (truncation ~ step^2) and
#: reached the ~1e-9 floor of the reference (an 8th-order difference in t) for 3e-6 .. 1e-5;
#: rounding (~1e-16 / step) shows below 1e-6.
RATE_STEP = 1e-5


def _inf(x: np.ndarray) -> float:
    return float(np.max(np.abs(x))) if x.size else 0.0


def time_scale(*derivs: np.ndarray, order: int = 0) -> float:
    """rho = max(1, |x'|^(1/1), |x''|^(1/2), ...) for derivs = (x', x'', ...): the 1/s scale of a
    Taylor polynomial, so that rho * h is a dimensionless step. ``order`` = k when x is itself
    the k-th derivative of a position (v: 1, a: 2), so that x^(j) scales as |.|^(1/(j + k))."""
    rho = 1.0
    for k, d in enumerate(derivs, start=1 + order):
        m = _inf(d)
        if m > 0.0:
            rho = max(rho, m ** (1.0 / k))
    return rho


class RigidBodyRates:
    """Inverse dynamics and its time derivatives, link acceleration and jerk (see module doc).

    Holds preallocated pinocchio data for ``model`` (an ``ArmModel``); one instance per user
    (thread). Gravity is the model's.
    """

    def __init__(self, model, rate_step: float = RATE_STEP) -> None:
        if not (math.isfinite(rate_step) and 0.0 < rate_step < 0.1):
            raise ValueError(f"rate_step must be in (0, 0.1), got {rate_step}")
        self.arm = model
        self.n = model.n
        self.pm = model.model
        self.data = self.pm.createData()
        # gravity-free copy: ABA(q, 0, x) = M^-1 x exactly, in O(n)
        self.pm0 = self.pm.copy()
        self.pm0.gravity.linear[:] = 0.0
        self.data0 = self.pm0.createData()
        self.K = np.asarray(model.sea.K, dtype=float)
        self.D = np.asarray(model.sea.D, dtype=float)
        self.J = np.asarray(model.sea.J, dtype=float)
        self.rate_step = float(rate_step)
        self._zero = np.zeros(self.n)

    # ------------------------------------------------------------ building blocks
    def _id_dot(self, q, v, a, dq, dv, da) -> np.ndarray:
        """d/dt ID(q(t), v(t), a(t)) = dID/dq q' + dID/dv v' + M a' (exact)."""
        dtau_dq, dtau_dv, M = pin.computeRNEADerivatives(self.pm, self.data, q, v, a)
        # pinocchio fills only the upper triangle of M
        M = np.triu(M) + np.triu(M, 1).T
        return dtau_dq @ dq + dtau_dv @ dv + M @ da

    def path_rates(self, q, dq, ddq, d3q, v, dv, ddv, d3v, a, da, dda, d3a):
        """ID(q(t), v(t), a(t)) and its 1st/2nd time derivatives for independent paths q, v, a,
        each given by its value and derivatives up to 3rd order at t (3rd order only sets the
        Taylor polynomial used for the difference; the result does not depend on it beyond the
        truncation error). ``v`` need not be q'.
        """
        tau = pin.rnea(self.pm, self.data, q, v, a).copy()
        dtau = self._id_dot(q, v, a, dq, dv, da)
        rho = max(time_scale(dq, ddq, d3q), time_scale(dv, ddv, d3v, order=1), time_scale(da, dda, d3a, order=2))
        h = self.rate_step / rho
        h2 = 0.5 * h * h
        h3 = h * h * h / 6.0
        # Taylor polynomial at +-h of each path and of its first derivative
        fp = self._id_dot(
            q + h * dq + h2 * ddq + h3 * d3q, v + h * dv + h2 * ddv + h3 * d3v, a + h * da + h2 * dda + h3 * d3a,
            dq + h * ddq + h2 * d3q, dv + h * ddv + h2 * d3v, da + h * dda + h2 * d3a,
        )
        fm = self._id_dot(
            q - h * dq + h2 * ddq - h3 * d3q, v - h * dv + h2 * ddv - h3 * d3v, a - h * da + h2 * dda - h3 * d3a,
            dq - h * ddq + h2 * d3q, dv - h * ddv + h2 * d3v, da - h * dda + h2 * d3a,
        )
        ddtau = (fp - fm) / (2.0 * h)
        return tau, dtau, ddtau

    # ------------------------------------------------------------ (a) along a trajectory
    def inverse_dynamics_rates(self, q, dq, ddq, d3q, d4q):
        """(ID, d/dt ID, d2/dt2 ID) along a trajectory q(t) with derivatives up to order 4.

        ID = M(q) q'' + C(q, q') q' + g(q). d/dt ID exact; d2/dt2 ID ~1e-9 relative (module doc).
        """
        z = self._zero
        return self.path_rates(q, dq, ddq, d3q, dq, ddq, d3q, d4q, ddq, d3q, d4q, z)

    def mixed_dynamics_rates(self, q, dq, ddq, d3q, w, dw, ddw, a, da, dda):
        """F = M(q) a + C(q, q') w + g(q) and its 1st/2nd time derivatives along q(t) (up to q'''),
        w(t) (up to w'') and a(t) (up to a''). Uses C(q, v) w = C(q, w) v (Christoffel C):
        4 (M a + C(q, v) w) = ID(q, v + w, 2a) - ID(q, v - w, -2a); gravity cancels and is added
        back with ``gravity_rates``.
        """
        z = self._zero
        p = self.path_rates(q, dq, ddq, d3q, dq + w, ddq + dw, d3q + ddw, z, 2 * a, 2 * da, 2 * dda, z)
        m = self.path_rates(q, dq, ddq, d3q, dq - w, ddq - dw, d3q - ddw, z, -2 * a, -2 * da, -2 * dda, z)
        g, gd, gdd = self.gravity_rates(q, dq, ddq, d3q)
        return 0.25 * (p[0] - m[0]) + g, 0.25 * (p[1] - m[1]) + gd, 0.25 * (p[2] - m[2]) + gdd

    def gravity_rates(self, q, dq, ddq, d3q):
        """g, d/dt g, d2/dt2 g along q(t): the ID path with v = a = 0 (d/dt g exact, d2/dt2 g by
        the difference above; ~1e-10 relative, vs ~1e-8 for ``ArmModel.gravity_rates``'s
        difference of G)."""
        z = self._zero
        return self.path_rates(q, dq, ddq, d3q, z, z, z, z, z, z, z, z)

    # ------------------------------------------------------------ (b) from the measured state
    def joint_torque(self, q, dq, theta, dtheta) -> np.ndarray:
        """tau_J = K (th - q) + D (th' - q')."""
        return self.K * (theta - q) + self.D * (dtheta - dq)

    def link_acceleration(self, q, dq, theta, dtheta, damping: bool = True) -> np.ndarray:
        """q'' = M^-1 [K (th - q) + D (th' - q') - C q' - g] (ABA; tau_e = 0). ``damping=False``:
        the D = 0 design model (drops the D term)."""
        tau_J = self.K * (theta - q)
        if damping:
            tau_J = tau_J + self.D * (dtheta - dq)
        return pin.aba(self.pm, self.data, q, dq, tau_J).copy()

    def minv(self, q, x) -> np.ndarray:
        """M(q)^-1 x (ABA of the gravity-free model at zero velocity)."""
        return pin.aba(self.pm0, self.data0, q, self._zero, x).copy()

    def beta1(self, q, dq, ddq) -> np.ndarray:
        """beta_1 = d/dt ID with q''' = 0, i.e. dID/dq q' + dID/dv q'' (note sec. 2)."""
        dtau_dq, dtau_dv, _ = pin.computeRNEADerivatives(self.pm, self.data, q, dq, ddq)
        return dtau_dq @ dq + dtau_dv @ ddq

    def link_jerk(self, q, dq, ddq, theta, dtheta, tau_m=None) -> np.ndarray:
        """q''' = M^-1 [K (th' - q') + D (th'' - q'') - beta_1(q, q', q'')].

        ``tau_m is None``: D = 0 design model (the D term is dropped; static in the state).
        Otherwise th'' = J^-1 (tau_m - tau_J) with the given motor torque (input dependence of
        the D > 0 plant; pass the last command for a one-step-delayed estimate).
        """
        rhs = self.K * (dtheta - dq) - self.beta1(q, dq, ddq)
        if tau_m is not None:
            tau_J = self.K * (theta - q) + self.D * (dtheta - dq)
            ddtheta = (np.asarray(tau_m, dtype=float) - tau_J) / self.J
            rhs = rhs + self.D * (ddtheta - ddq)
        return self.minv(q, rhs)


class TustinDifferentiator:
    """Dirty derivative s / (tau s + 1) per channel, Tustin-discretised (note sec. 8.3):

        v_k = 2 / (2 tau + T) (x_k - x_{k-1}) + (2 tau - T) / (2 tau + T) v_{k-1}

    n channels, preallocated; ``update`` returns an internal buffer (copy what you keep).
    ``tau`` (s) is scalar or per channel; the cutoff 1 / (2 pi tau) should be several times the
    closed-loop bandwidth. The sample time T is given per update (so a jittery loop is handled);
    T <= 0 (a repeated sample) leaves the output unchanged. Cascade two for a second derivative.
    """

    def __init__(self, n: int, tau) -> None:
        tau = np.broadcast_to(np.asarray(tau, dtype=float), (n,)).copy()
        if not np.all(np.isfinite(tau)) or np.any(tau <= 0.0):
            raise ValueError(f"TustinDifferentiator: tau must be finite and > 0, got {tau.tolist()}")
        self.n = n
        self.tau = tau
        self._x = np.zeros(n)
        self._v = np.zeros(n)
        self._tmp = np.zeros(n)
        self.initialised = False

    @classmethod
    def from_cutoff(cls, n: int, cutoff_hz) -> "TustinDifferentiator":
        c = np.asarray(cutoff_hz, dtype=float)
        if not np.all(np.isfinite(c)) or np.any(c <= 0.0):
            raise ValueError(f"TustinDifferentiator: cutoff_hz must be finite and > 0, got {c.tolist()}")
        return cls(n, 1.0 / (2.0 * np.pi * c))

    def reset(self, x0: np.ndarray, v0: np.ndarray | None = None) -> None:
        """Start from sample x0 with derivative v0 (default 0)."""
        self._x[:] = x0
        if v0 is None:
            self._v[:] = 0.0
        else:
            self._v[:] = v0
        self.initialised = True

    @property
    def value(self) -> np.ndarray:
        return self._v

    def update(self, x: np.ndarray, dt: float) -> np.ndarray:
        """Feed sample x taken dt seconds after the previous one; returns the derivative."""
        if not self.initialised:
            self.reset(x)
            return self._v
        if dt > 0.0:
            den = 2.0 * self.tau + dt
            np.subtract(x, self._x, out=self._tmp)
            self._tmp *= 2.0 / den
            self._v *= (2.0 * self.tau - dt) / den
            self._v += self._tmp
            self._x[:] = x
        return self._v
