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
    g, dg, ddg = rb.gravity_rates(q, dq, ddq, d3q)

    # (b) link acceleration and jerk from the measured state through the model (tau_e = 0):
    ddq = rb.link_acceleration(q, dq, theta, dtheta)            # includes D (th' - q')
    d3q = rb.link_jerk(q, dq, ddq, theta, dtheta)               # D = 0 design model
    d3q = rb.link_jerk(q, dq, ddq, theta, dtheta, tau_m=u)      # adds D (th'' - q''), th'' from u

    # (c) filtered (dirty) differentiation, n channels, preallocated:
    f = TustinDifferentiator(n, tau=1 / (2 pi 200));  f.reset(x0);  v = f.update(x, dt)

Method for (a) (the Taylor-polynomial differences of note sec. 2 item 3, made high order):
f(s) = ID(q(s), q'(s), q''(s)) along the Taylor polynomial of the trajectory at t (q(s) = q +
s q' + ... + s^4/24 q''''; its derivatives are exact, so f'(0), f''(0) are the true rates) is
sampled at 7 points s = -3h..3h and differentiated with the 6th-order central stencils. The step
h = ``RATE_STEP`` / rho uses the trajectory's own time scale rho = max(1, |q'|, |q''|^(1/2),
|q'''|^(1/3), |q''''|^(1/4)) (inf norms, 1/s), so it is scale invariant. Cost: 7 RNEA.
Relative error about 1e-11 (d/dt ID) and 1e-10 (d2/dt2 ID), tested by test/test_derivatives.py;
the figures and the methods not chosen: docs/decisions/rigid-body-rates.md. The mixed form
F = M a + C(q, q') w + g uses the symmetry of pinocchio's Christoffel-based
C(q, v) w = C(q, w) v (checked in the tests): 4 (M a + C(q, v) w) = ID(q, v + w, 2 a) -
ID(q, v - w, -2 a), so each stencil point costs 2 RNEA + 1 gravity.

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

#: Relative step of the 7-point stencil (dimensionless; h = RATE_STEP / rho seconds). Smaller
#: steps lose to rounding (~ 1/step^2), larger ones to truncation (~ step^6); the error scan
#: behind 1e-2: docs/decisions/rigid-body-rates.md.
RATE_STEP = 1e-2

#: 7-point central stencil: offsets, 1st and 2nd derivative weights (6th order)
_OFF = np.array([-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0])
_CENTER = 3
_C1 = np.array([-1.0, 9.0, -45.0, 0.0, 45.0, -9.0, 1.0]) / 60.0
_C2 = np.array([2.0, -27.0, 270.0, -490.0, 270.0, -27.0, 2.0]) / 180.0
_POW = np.arange(5)
_FACT = np.array([1.0, 1.0, 2.0, 6.0, 24.0])
#: time-scale exponents of (q', w, a, q'', w', a', q''', w'', a'') in mixed_dynamics_rates
_MIXED_POW = 1.0 / np.array([1.0, 2.0, 3.0, 2.0, 3.0, 4.0, 3.0, 4.0, 5.0])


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
    (thread). Gravity is the model's. Returned arrays are fresh.
    """

    def __init__(self, model, rate_step: float = RATE_STEP) -> None:
        """Args: model: ``ArmModel`` (pinocchio model, SEA K, D, J); rate_step: the stencil's
        relative step (``RATE_STEP``). Raises ValueError unless 0 < rate_step < 0.1."""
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

    # ------------------------------------------------------------ stencil machinery
    def _taylor(self, h: float) -> np.ndarray:
        """Rows [1, s, s^2/2, s^3/6, s^4/24] at the stencil points s = _OFF h."""
        return (_OFF * h)[:, None] ** _POW / _FACT

    @staticmethod
    def _finish(F: np.ndarray, h: float):
        return F[_CENTER], (_C1 @ F) / h, (_C2 @ F) / (h * h)

    # ------------------------------------------------------------ (a) along a trajectory
    def inverse_dynamics_rates(self, q, dq, ddq, d3q, d4q):
        """(ID, d/dt ID, d2/dt2 ID) along a trajectory q(t) given q, q', q'', q''', q'''' (n,)
        (rad, rad/s, ...). ID = M(q) q'' + C(q, q') q' + g(q) in Nm, its rates in Nm/s, Nm/s^2;
        relative error about 1e-11 / 1e-10 (module docstring). Fresh arrays."""
        h = self.rate_step / time_scale(dq, ddq, d3q, d4q)
        P = self._taylor(h)
        X = np.stack((q, dq, ddq, d3q, d4q))
        Qs, Vs, As = P @ X, P[:, :4] @ X[1:], P[:, :3] @ X[2:]
        m, d = self.pm, self.data
        return self._finish(np.array([pin.rnea(m, d, Qs[j], Vs[j], As[j]) for j in range(_OFF.size)]), h)

    def mixed_dynamics_rates(self, q, dq, ddq, d3q, w, dw, ddw, a, da, dda):
        """(F, F', F'') with F = M(q) a + C(q, q') w + g(q) (Nm), along q(t) (q, q', q'', q''')
        and the paths w(t) (w, w', w'') and a(t) (a, a', a''), all (n,). Uses C(q, v) w =
        C(q, w) v: 4 (M a + C(q, v) w) = ID(q, v + w, 2a) - ID(q, v - w, -2a) (gravity cancels;
        added back). ESP's n_E takes w = q_d', a = q_d''. Fresh arrays.
        """
        n = self.n
        X = np.stack((dq, w, a, ddq, dw, da, d3q, ddw, dda))  # rows: 1st, 2nd, 3rd Taylor terms
        rho = max(1.0, float(np.max(np.abs(X).max(axis=1) ** _MIXED_POW)))
        h = self.rate_step / rho
        P = self._taylor(h)
        Qs = q + P[:, 1:4] @ X[[0, 3, 6]]
        Y = P[:, :3] @ X.reshape(3, 3 * n)  # the v = q', w and a paths at the stencil points
        Vq, Vw, A2 = Y[:, :n], Y[:, n:2 * n], 2.0 * Y[:, 2 * n:]
        Vp, Vm, Am = Vq + Vw, Vq - Vw, -A2
        mdl, d = self.pm, self.data
        rnea, grav = pin.rnea, pin.computeGeneralizedGravity  # both return fresh arrays
        r = range(_OFF.size)
        Fp = np.array([rnea(mdl, d, Qs[j], Vp[j], A2[j]) for j in r])
        Fm = np.array([rnea(mdl, d, Qs[j], Vm[j], Am[j]) for j in r])
        G = np.array([grav(mdl, d, Qs[j]) for j in r])
        return self._finish(0.25 * (Fp - Fm) + G, h)

    def gravity_rates(self, q, dq, ddq, d3q):
        """(g, d/dt g, d2/dt2 g) (Nm, Nm/s, Nm/s^2) along q(t) given q, q', q'', q''' (n,), by the
        same stencil (cf. ``ArmModel.gravity_rates``, which takes the exact first derivative)."""
        h = self.rate_step / time_scale(dq, ddq, d3q)
        Qs = self._taylor(h)[:, :4] @ np.stack((q, dq, ddq, d3q))
        m, d = self.pm, self.data
        return self._finish(np.array([pin.computeGeneralizedGravity(m, d, Qs[j]) for j in range(_OFF.size)]), h)

    # ------------------------------------------------------------ (b) from the measured state
    def joint_torque(self, q, dq, theta, dtheta) -> np.ndarray:
        """tau_J = K (th - q) + D (th' - q') (Nm), the spring torque on the link (paper eq. 1)."""
        return self.K * (theta - q) + self.D * (dtheta - dq)

    def link_acceleration(self, q, dq, theta, dtheta, damping: bool = True) -> np.ndarray:
        """Link acceleration q'' = M^-1 [K (th - q) + D (th' - q') - C q' - g] (rad/s^2; ABA,
        tau_e = 0) from the measured q, q', th, th'. ``damping=False``: the D = 0 design model
        (drops the D term)."""
        tau_J = self.K * (theta - q)
        if damping:
            tau_J = tau_J + self.D * (dtheta - dq)
        return pin.aba(self.pm, self.data, q, dq, tau_J).copy()

    def minv(self, q, x) -> np.ndarray:
        """M(q)^-1 x for an (n,) x (ABA of the gravity-free model at zero velocity)."""
        return pin.aba(self.pm0, self.data0, q, self._zero, x).copy()

    def beta1(self, q, dq, ddq) -> np.ndarray:
        """beta_1 = d/dt ID with q''' = 0, i.e. dID/dq q' + dID/dv q'' (Nm/s; baseline note sec. 2)."""
        dtau_dq, dtau_dv, _ = pin.computeRNEADerivatives(self.pm, self.data, q, dq, ddq)
        return dtau_dq @ dq + dtau_dv @ ddq

    def link_jerk(self, q, dq, ddq, theta, dtheta, tau_m=None) -> np.ndarray:
        """Link jerk q''' = M^-1 [K (th' - q') + D (th'' - q'') - beta_1(q, q', q'')] (rad/s^3).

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
        """Args: n: channels; tau: time constant(s) (s, > 0), scalar or (n,). Raises ValueError."""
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
        """n channels with tau = 1 / (2 pi cutoff_hz); cutoff in Hz (> 0), scalar or (n,).
        Raises ValueError for a non-finite or non-positive cutoff."""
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
        """The last derivative estimate (n,), the internal buffer (overwritten by ``update``)."""
        return self._v

    def update(self, x: np.ndarray, dt: float) -> np.ndarray:
        """Feed sample x (n,) taken dt seconds after the previous one; returns the derivative
        (units of x per s; the internal buffer). The first sample (before any ``reset``) only
        initialises the filter and returns zeros."""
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


def _inf_fast(x: np.ndarray) -> float:
    """``_inf`` with Python floats (the same value; NaN as numpy's max), for n ~ 7."""
    v = x.tolist()
    if not v:
        return 0.0
    t = sum(v)
    return max(map(abs, v)) if t == t else float(np.max(np.abs(x)))


class FastRigidBodyRates(RigidBodyRates):
    """``RigidBodyRates`` for a control loop: ``inverse_dynamics_rates`` and
    ``mixed_dynamics_rates`` with the same floating-point operations (results bit-identical,
    test/test_umvic_fast.py) into preallocated buffers. The returned arrays are views of those
    buffers, overwritten by the next call of the same method (copy what you keep)."""

    def __init__(self, model, rate_step: float = RATE_STEP) -> None:
        """As ``RigidBodyRates``, plus the buffers."""
        super().__init__(model, rate_step)
        n, m = self.n, _OFF.size
        self._X5 = np.zeros((5, n))  # q, q', q'', q''', q''''
        self._X9 = np.zeros((9, n))  # mixed: q', w, a, q'', w', a', q''', w'', a''
        self._Qs, self._Vs, self._As = np.zeros((m, n)), np.zeros((m, n)), np.zeros((m, n))
        self._Y = np.zeros((m, 3 * n))
        self._F = np.zeros((m, n))
        self._Fm = np.zeros((m, n))
        self._G = np.zeros((m, n))
        self._out = np.zeros((2, n))
        self._absX = np.zeros((9, n))
        self._m9 = np.zeros(9)
        self._P = np.zeros((m, _POW.size))

    def _time_scale(self, *derivs: np.ndarray) -> float:
        rho = 1.0
        for k, d in enumerate(derivs, start=1):
            m = _inf_fast(d)
            if m > 0.0:
                rho = max(rho, m ** (1.0 / k))
        return rho

    def _taylor_into(self, h: float) -> np.ndarray:
        """``_taylor`` into a buffer (the same operations)."""
        P = np.power(np.multiply(_OFF, h)[:, None], _POW, out=self._P)
        P /= _FACT
        return P

    def _finish_into(self, F: np.ndarray, h: float):
        d1, d2 = self._out
        np.dot(_C1, F, out=d1)
        d1 /= h
        np.dot(_C2, F, out=d2)
        d2 /= h * h
        return F[_CENTER], d1, d2

    def inverse_dynamics_rates(self, q, dq, ddq, d3q, d4q):
        """``RigidBodyRates.inverse_dynamics_rates``, bit-identical; returns views of this
        instance's buffers (overwritten by the next call)."""
        h = self.rate_step / self._time_scale(dq, ddq, d3q, d4q)
        P = self._taylor_into(h)
        X = self._X5
        X[0], X[1], X[2], X[3], X[4] = q, dq, ddq, d3q, d4q
        Qs, Vs, As = np.matmul(P, X, out=self._Qs), np.matmul(P[:, :4], X[1:], out=self._Vs), np.matmul(
            P[:, :3], X[2:], out=self._As)
        m, d, F = self.pm, self.data, self._F
        for j in range(_OFF.size):
            F[j] = pin.rnea(m, d, Qs[j], Vs[j], As[j])
        return self._finish_into(F, h)

    def mixed_dynamics_rates(self, q, dq, ddq, d3q, w, dw, ddw, a, da, dda):
        """``RigidBodyRates.mixed_dynamics_rates``, bit-identical; returns views of this
        instance's buffers (overwritten by the next call)."""
        n = self.n
        X = self._X9
        X[0], X[1], X[2], X[3], X[4], X[5], X[6], X[7], X[8] = dq, w, a, ddq, dw, da, d3q, ddw, dda
        # as RigidBodyRates (numpy's vectorised power can differ from Python's ** in the last bit)
        m9 = np.maximum.reduce(np.abs(X, out=self._absX), axis=1, out=self._m9)
        rho = max(1.0, float(np.maximum.reduce(np.power(m9, _MIXED_POW, out=m9))))
        h = self.rate_step / rho
        P = self._taylor_into(h)
        Xr = X.reshape(3, 3 * n)  # rows [q' w a], [q'' w' a'], [q''' w'' a'']
        Qs = np.matmul(P[:, 1:4], Xr[:, :n], out=self._Qs)  # X[[0, 3, 6]] = Xr[:, :n]
        Qs += q
        Y = np.matmul(P[:, :3], Xr, out=self._Y)
        Vq, Vw = Y[:, :n], Y[:, n:2 * n]
        A2 = np.multiply(2.0, Y[:, 2 * n:], out=self._As)
        Vp = np.add(Vq, Vw, out=self._Vs)
        mdl, d = self.pm, self.data
        rnea, grav = pin.rnea, pin.computeGeneralizedGravity
        Fp, Fm, G = self._F, self._Fm, self._G
        for j in range(_OFF.size):
            Fp[j] = rnea(mdl, d, Qs[j], Vp[j], A2[j])
        Vm = np.subtract(Vq, Vw, out=self._Vs)
        np.negative(A2, out=A2)
        for j in range(_OFF.size):
            Fm[j] = rnea(mdl, d, Qs[j], Vm[j], A2[j])
            G[j] = grav(mdl, d, Qs[j])
        Fp -= Fm
        Fp *= 0.25
        Fp += G
        return self._finish_into(Fp, h)

