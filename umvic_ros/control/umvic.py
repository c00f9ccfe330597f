"""The UMVIC control law (paper sections IV-V), ROS-free: ``umvic``, ``motor_pd``, ``umvic_full_model``.

Notation and corrected equations: ``../shared/design/umvic-control-law.md``. Per step, with
th_E = th_d - th, q_E = q_d - q, q_ES = a_vs q_d - q, th_e' = -th_E':

    tau_m = K_PM th_E + K_DM th_E' + K_PJ q_ES + a_v1 K_DJ q_E' + tau_MD + a_v0 tau_C0 + tau_PSS   (5)
    tau_MD = J th_d'' + D (th_d' - q_d') + K (th_d - q_d)                                           (8)
    p_ss  = q'^T (g(q) - D th' - K (th - q))                                                        (17)
            + th_E'^T (K th_E + K_PJ q_ES + (K_DJ - D) q_E' - K q_E) - q_ES'^T K_PJ q_ES
    p_sse = p_ss - 0.5 th_E^T K_PM' th_E - 0.5 q_ES^T K_PJ' q_ES                                   (38)
    tau_PSS: p_sse distributed over the joints (``pss.py``), |tau_PSS_i| <= p_d_i, power p_sl

(17) is the paper's expression rearranged with th_e = -th_E, q_e = -q_E (same terms). With the
unbounded PSS (p_sl = p_sse) and a_v1 = 1 the closed loop of plant (1)-(2) obeys exactly

    V' = -q'^T D q' - th_e'^T (D + K_DM) th_e' + q'^T tau_e,
    V  = 0.5 q'^T M q' + 0.5 th_e'^T J th_e' + 0.5 th_E^T K_PM th_E + 0.5 q_ES^T K_PJ q_ES     (13)

for any th_d whose derivatives are consistent (test/test_umvic_law.py checks it at random
states of the 7-joint arm). The law uses only J, D, K and g; M enters V, which is evaluated for
the record only (``log_energy``).

Saturation prevention (V.D, eqs. 41-42) as a virtual energy store
-----------------------------------------------------------------
E_psi = 0.5 psi^2 |q_FT'|^2 >= 0 is the controller state, with E_psi' = p_sse - p_sl: the power
the bounded PSS cannot deliver is paid from (or, when p_sse > p_sl > 0, banked into) the store,
so V + E_psi obeys the same identity as V does with the unbounded PSS. p_sl is always the power
the bounded tau_PSS actually delivers (sign of p_sse, |p_sl| <= |p_sse|); psi = sqrt(2 E_psi) /
|q_FT'| is recorded for comparison with the paper's Fig. 15. Integration over each sample
interval by the trapezoid rule, with the power the HELD tau_PSS actually delivered at
both ends of the interval (th_e'(t_k-1)^T tau_PSS(t_k-1) and th_e'(t_k)^T tau_PSS(t_k-1)). Measured
on the closed loop (SpongPlant, 2 kHz, slow sinusoid): with the plain forward-Euler ledger
(p_sse - p_sl at the sample instant) V + E_psi - E_deficit rose by up to 0.14 J over 6 s, because
tau_PSS changes sign within a sample where th_e' crosses zero; with this rule the largest rise
was 2e-20 J (dissipation dominates the remaining zero-order-hold error).

* ``E_psi0`` (J, default 0.0): the initial value, part of the guarantee; restored at ``reset``.
* When E_psi would go negative (the store is empty and the bounded PSS still cannot absorb the
  power that the non-collocated terms pump into V) the law does NOT change the torque (the only
  other lever would be a gain modulation, which V.D is meant to avoid): E_psi is held at 0, the
  unfunded energy is accumulated in ``E_deficit`` (J) and the steps are counted
  (``n_store_empty``). The guarantee then reads V + E_psi - E_deficit non-increasing (plus the
  energy released by abrupt gain decreases, ``E_released``, which lowers V). Every clamp of a
  tau_PSS element is counted (``n_pss_clamp`` per joint, ``n_pss_clamp_steps``).
* ``E_psi_max`` (J, default inf): an upper bound; power that would fill the store beyond it is
  dropped (counted in ``E_spilled``), which only makes the ledger more conservative.
* Delivered fraction: per step ``pss_fraction`` = p_sl / p_sse (1 when p_sse = 0) and since
  reset ``pss_fraction_cum`` = int |p_sl| dt / int |p_sse| dt.

Link-to-motor conversions (option ``conversion``; strategies below, one shared law)
-----------------------------------------------------------------------------------
``simplified`` (default): eqs. (9), (32), (33), the a_v1 branch at all times, a_vs = 1,
    a_v0 = 0: th_d = q_d + K^-1 g(q_d) and its time derivatives. Reference-only, so
    ``prepare(t_next, ref_next)`` computes th_d, th_d', th_d'' and tau_MD off the critical path.
    With a nonlinear spring (option ``spring``), th_d - q_d = f^-1(g(q_d)), the static
    deflection, i.e. (9) with the secant K taken at the desired deflection; (52)-(53) with
    a_v1 = 1 then reduce to the exact derivatives of that (reference-only) expression. tau_MD (8)
    and p_ss (17) use the secant K(t) = f(delta)/delta at the MEASURED deflection delta = th - q
    (the paper's "replace K by K(t)"), which keeps the V' identity exact.
``full_model`` (controller ``umvic_full_model``): th_d = q_d + phi with the filter state
    K phi + D phi' = ID(q_d) = M(q_d) q_d'' + C q_d' + g(q_d); th_d' = q_d' + phi',
    th_d'' = q_d'' + phi'', phi'' = D^-1 (ID' - K phi') (ID, ID' from
    ``umvic_ros.model.derivatives.RigidBodyRates``). Also reference-only (prepared). phi starts
    at ID/K of the first reference (a reference at rest); it is advanced exactly for ID varying
    linearly over each sample interval.
``switching`` / ``linear_c0``: see ``switching.SwitchingConversion`` (options, with a safety test).

``motor_pd``: the same class with link terms and PSS switched off: tau_m = tau_MD + K_PM th_E
+ K_DM th_E' (the ablation).

Measured (SpongPlant, exact model, 2 kHz ZOH, Baxter limits; s1 0.15 rad / e1 0.3 rad sinusoids
+ w1 ramp about a pose with |g_s1| <= 35 Nm; RMS over 2-12 s; numbers in the A1 report)
-------------------------------------------------------------------------------------
* The store is the motion budget: with E_psi0 = 0 the unfunded energy was 0.6-1.0 J (slow, 8 s
  period) and 7-8 J (fast, 2.5 s) per 12 s run; the delivered fraction of |p_sse| 0.8 (slow) and
  0.5 (fast) with sign_l1, p_d = 0.2 tau_max. E_psi0 stays 0.0 by default (stated; the deficit is
  reported, not hidden); 5 J covered the slow run with V + E_psi non-increasing.
* The exact PSS forms are bang-bang under the bound; they cost accuracy on joints that should
  hold (0.7-1.7 mrad RMS against 0.01-0.04 for motor_pd) and make the loop sensitive to rounding.
  See ``pss.py`` (``min_norm_reg``) for a Lipschitz alternative and its gain dependence.
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np
import pinocchio as pin

from umvic_ros.control.interface import ControlOutput, Controller, MeasuredState, Reference, register
from umvic_ros.control.pss import DISTRIBUTIONS, EPS_DTHETA, PSS_REG, PssDistribution

#: Why a_vs of eq. (6) / Appendix B is refused (measured by test/test_umvic_switching.py).
A_VS_REFUSED = (
    "umvic.a_vs: 'appendix_b' is refused: when a_vs drops to 0 the link term becomes K_PJ (-q), a pull "
    "towards the joint zero. Measured at rest at a non-zero pose (|g_s1| = 34 Nm) with sensor noise "
    "(1e-4 rad, 1e-3 rad/s), 2 kHz, conversion switching: with eps_switch = 1e-3 rad/s a_vs dropped 3 "
    "times in 2 s, each time the law asked for 288 Nm (limit 50 Nm) and the arm jumped 3.3 mrad (0.07 "
    "mrad otherwise); with eps_switch = 1e-9 rad/s it never switched (noise keeps th_E' != 0), i.e. it "
    "behaved as a_vs = 'one'. Use a_vs: one (the default)")
#: tests only: let parse_umvic_options accept a_vs = appendix_b, to measure the hazard above
ALLOW_A_VS_DROP = False

CONVERSIONS = ("simplified", "full_model", "switching", "linear_c0")

# rows of UmvicController._B: X = [th, th', q, q'] 0-3, E = [th_E, th_E', q_ES, q_E'] 4-7,
# P = [C_E * E; K * E; C_X * X] 8-19, R = W P 20-22, w = g - R_2 23, tau_PSS 24, K' * E 25-28
_B_W, _B_TAU_PSS, _B_ROWS = 23, 24, 29
#: the entries of F = [X; E] B^T the step uses (flat index row * _B_ROWS + column), in the order
#: q'.w, th_E'.R_1, q_E'.(K_PJ q_ES), th_E.(K_PM' th_E), q_ES.(K_PJ' q_ES), th_E'.tau_PSS(held),
#: th_E'.(J th_E'), th_E.(K_PM th_E), q_ES.(K_PJ q_ES), q'.q', th_E'.th_E'
_F_INDEX = tuple(r * _B_ROWS + c for r, c in (
    (3, _B_W), (5, 21), (7, 14), (4, 25), (6, 27), (5, _B_TAU_PSS), (5, 9), (4, 12), (6, 14), (3, 3), (5, 5)))


class UmvicConfigError(ValueError):
    """An option of the ``umvic`` section is invalid; the message names the key and the reason."""


# ============================================================================ springs
class LinearSpring:
    """tau_s = K delta (the SEA file's constant K)."""

    nonlinear = False

    def __init__(self, K: np.ndarray) -> None:
        self.K = np.asarray(K, dtype=float)

    def secant(self, delta: np.ndarray, out: np.ndarray) -> np.ndarray:
        out[:] = self.K
        return out


class CubicSpring:
    """Hardening spring f(delta) = K0 delta + K3 delta^3 per joint (K0 = the SEA file's K).

    Secant K(delta) = f(delta)/delta = K0 + K3 delta^2 (the K(t) of section V.B); tangent
    f'(delta) = K0 + 3 K3 delta^2; f'' = 6 K3 delta. ``inverse`` solves f(delta) = tau (Newton,
    monotone f, converges to rounding in a few iterations from delta = tau / K0).
    Belongs with the SEA parameters of ``umvic_ros.model`` once a robot has such a spring.
    """

    nonlinear = True

    def __init__(self, K0: np.ndarray, K3: np.ndarray) -> None:
        self.K0 = np.asarray(K0, dtype=float)
        self.K3 = np.asarray(K3, dtype=float)

    def torque(self, delta):
        return self.K0 * delta + self.K3 * delta**3

    def secant(self, delta, out=None):
        r = self.K0 + self.K3 * delta * delta
        if out is None:
            return r
        out[:] = r
        return out

    def tangent(self, delta):
        return self.K0 + 3.0 * self.K3 * delta * delta

    def curvature(self, delta):
        return 6.0 * self.K3 * delta

    def inverse(self, tau):
        d = tau / self.K0
        for _ in range(30):
            step = (self.torque(d) - tau) / self.tangent(d)
            d = d - step
            if np.max(np.abs(step)) <= 1e-15 * (1.0 + np.max(np.abs(d))):
                break
        return d


# ======================================================================= conversions
class _ReferenceConversion:
    """Base of the reference-only conversions: th_d, th_d', th_d'' and tau_MD's reference part
    ``tau_md_ref`` = J th_d'' + D (th_d' - q_d') (+ K (th_d - q_d) for a linear spring), cached
    per (t, reference) so that ``prepare`` and ``step`` share one evaluation."""

    state_dependent = False

    def __init__(self, model, spring) -> None:
        n = model.n
        self.model = model
        self.spring = spring
        self.J = np.asarray(model.sea.J, dtype=float)
        self.D = np.asarray(model.sea.D, dtype=float)
        self.K = np.asarray(model.sea.K, dtype=float)
        # rows th_d, th_d', q_d, q_d' (the law subtracts the measured [th, th', q, q'] in one call)
        self.Dref = np.full((4, n), np.nan)
        self.theta_d, self.dtheta_d = self.Dref[0], self.Dref[1]
        self.ddtheta_d = np.zeros(n)
        self.tau_md_ref = np.zeros(n)
        self._w_md = np.zeros(n)
        self._t: float | None = None
        self._ref: Reference | None = None
        self._q, self._dq = self.Dref[2], self.Dref[3]
        self._ddq = np.full(n, np.nan)
        self.n_prepared_hits = 0
        self.n_computed = 0

    def reset(self) -> None:
        self._t = None
        self._ref = None
        self.n_prepared_hits = 0
        self.n_computed = 0

    def evaluate(self, t: float, ref: Reference) -> None:
        """Make theta_d, dtheta_d, ddtheta_d, tau_md_ref those of (t, ref) (cached)."""
        if t == self._t and (ref is self._ref or (
                np.array_equal(ref.q, self._q) and np.array_equal(ref.dq, self._dq)
                and np.array_equal(ref.ddq, self._ddq))):
            self.n_prepared_hits += 1
            return
        self._compute(t, ref)
        self.n_computed += 1
        self._t = t
        self._ref = ref
        self._q[:] = ref.q
        self._dq[:] = ref.dq
        self._ddq[:] = ref.ddq

    def _finish(self, ref: Reference) -> None:
        # tau_MD (8), reference part; the K (th_d - q_d) term for a nonlinear spring uses the
        # measured secant and is added by the law
        T, w = self.tau_md_ref, self._w_md
        np.subtract(self.dtheta_d, ref.dq, out=T)
        T *= self.D
        T += np.multiply(self.J, self.ddtheta_d, out=w)
        if not self.spring.nonlinear:
            w = np.subtract(self.theta_d, ref.q, out=w)
            w *= self.K
            T += w


class SimplifiedConversion(_ReferenceConversion):
    """Eqs. (9), (32), (33): th_d = q_d + K^-1 g(q_d), th_d' = q_d' + K^-1 d/dt g(q_d),
    th_d'' = q_d'' + K^-1 d2/dt2 g(q_d) (ArmModel.gravity_rates). Nonlinear spring: the static
    deflection delta_d = f^-1(g_d), delta_d' = g_d'/f'(delta_d),
    delta_d'' = (g_d'' - f''(delta_d) delta_d'^2)/f'(delta_d) (= (52)-(53) with a_v1 = 1 and the
    secant at delta_d)."""

    name = "simplified"

    def __init__(self, model, spring) -> None:
        super().__init__(model, spring)
        from umvic_ros.model.arm import GravityRates

        self._gravity_rates = GravityRates(model)  # = model.gravity_rates, preallocated
        self._g3 = np.zeros((3, model.n))  # g, d/dt g, d2/dt2 g at q_d
        self._d3 = np.zeros((3, model.n))  # K^-1 of those (linear spring)

    def _compute(self, t, ref) -> None:
        g3 = self._g3
        g, gd, gdd = g3
        self._gravity_rates(ref.q, ref.dq, ref.ddq, g, gd, gdd)
        if self.spring.nonlinear:
            sp = self.spring
            d = sp.inverse(g)
            ft = sp.tangent(d)
            dd = gd / ft
            ddd = (gdd - sp.curvature(d) * dd * dd) / ft
        else:
            d, dd, ddd = np.divide(g3, self.K, out=self._d3)
        np.add(ref.q, d, out=self.theta_d)
        np.add(ref.dq, dd, out=self.dtheta_d)
        np.add(ref.ddq, ddd, out=self.ddtheta_d)
        self._finish(ref)


class FullModelConversion(_ReferenceConversion):
    """th_d = q_d + phi, K phi + D phi' = ID(q_d)(t) (link equation at q = q_d), see module doc.

    Exact discretisation for ID linear over the interval [t0, t1] (u = ID/K, a = K/D):
    phi1 = u1 - c/a + (phi0 - u0 + c/a) exp(-a h), c = (u1 - u0)/h. Re-evaluating the same t
    with a different reference restarts from the previous sample (no double advance).
    """

    name = "full_model"

    def __init__(self, model, spring) -> None:
        if spring.nonlinear:
            raise UmvicConfigError("umvic_full_model: conversion full_model supports the linear spring only")
        super().__init__(model, spring)
        from umvic_ros.model.derivatives import FastRigidBodyRates

        self.rb = FastRigidBodyRates(model)  # = RigidBodyRates, preallocated
        n = model.n
        self.a = self.K / self.D
        self.phi = np.zeros(n)
        self.dphi = np.zeros(n)
        self._u = np.zeros(n)
        # the previous sample (t0, phi0, u0), from which the current one was advanced
        self._t0: float | None = None
        self._phi0 = np.zeros(n)
        self._u0 = np.zeros(n)
        self._tc: float | None = None  # time of phi

    def reset(self) -> None:
        super().reset()
        self._t0 = None
        self._tc = None

    def _compute(self, t, ref) -> None:
        ID, dID, _ = self.rb.inverse_dynamics_rates(ref.q, ref.dq, ref.ddq, ref.d3q, ref.d4q)
        u1 = ID / self.K
        if self._tc is None:
            self.phi[:] = u1
            self._t0, self._phi0[:], self._u0[:] = t, u1, u1
        else:
            if t != self._tc:  # advance from the current sample
                self._t0 = self._tc
                self._phi0[:] = self.phi
                self._u0[:] = self._u
            h = t - self._t0
            if h > 0.0:
                c = (u1 - self._u0) / h
                ca = c / self.a
                self.phi[:] = u1 - ca + (self._phi0 - self._u0 + ca) * np.exp(-self.a * h)
            else:
                self.phi[:] = self._phi0
        self._tc = t
        self._u[:] = u1
        np.subtract(ID, self.K * self.phi, out=self.dphi)
        self.dphi /= self.D
        ddphi = (dID - self.K * self.dphi) / self.D
        np.add(ref.q, self.phi, out=self.theta_d)
        np.add(ref.dq, self.dphi, out=self.dtheta_d)
        np.add(ref.ddq, ddphi, out=self.ddtheta_d)
        self._finish(ref)


def _make_conversion(name: str, model, spring, opt=None):
    if name == "simplified":
        return SimplifiedConversion(model, spring)
    if name == "full_model":
        return FullModelConversion(model, spring)
    if name in ("switching", "linear_c0"):
        from umvic_ros.control.switching import SwitchingConversion

        o = opt or _DEFAULTS
        return SwitchingConversion(model, spring, name, o["a_vs"], o["eps_switch"], o["filter_cutoff_hz"])
    raise UmvicConfigError(f"umvic.conversion: {name!r} is not available; one of {CONVERSIONS}")


# =========================================================================== options
_DEFAULTS = {
    "conversion": "simplified",
    "pss_distribution": "sign_l1",
    "p_d": None,  # per joint (Nm), in `joints` order; default 0.2 * tau_max
    "E_psi0": 0.0,
    "E_psi_max": math.inf,
    "eps_dtheta": EPS_DTHETA,
    "pss_reg": PSS_REG,  # rad/s, min_norm_reg only
    "log_energy": True,
    "spring": None,  # None | {"type": "cubic", "K3": [...]} (Nm/rad^3, `joints` order)
    # switching / linear_c0 only (SwitchingConversion)
    "a_vs": "one",  # one | appendix_b
    "eps_switch": 1e-9,  # rad/s: numerical zero of th_E' (a_v1) and q' (a_a1)
    "filter_cutoff_hz": 100.0,  # motor acceleration/jerk, link acceleration by filtered differentiation
}


def _vec(v, n, key, order):
    try:
        a = np.array(v, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise UmvicConfigError(f"{key}: {v!r} is not a list of numbers") from None
    if a.shape != (n,):
        raise UmvicConfigError(f"{key}: {a.size} values for {n} joints")
    return a[order] if order is not None else a


class UmvicOptions(dict):
    """The validated ``umvic`` section: a dict with attribute access (``opts.conversion``)."""

    def __getattr__(self, k):
        try:
            return self[k]
        except KeyError:
            raise AttributeError(k) from None


def parse_umvic_options(section: Mapping | None, model, order=None) -> dict:
    """Validate the ``umvic`` section (per-joint arrays reordered to model order by ``order``)."""
    section = dict(section or {})
    unknown = sorted(set(section) - set(_DEFAULTS))
    if unknown:
        raise UmvicConfigError(f"umvic: unknown keys {unknown}; known: {sorted(_DEFAULTS)}")
    o = dict(_DEFAULTS)
    o.update(section)
    n = model.n
    if o["conversion"] not in CONVERSIONS:
        raise UmvicConfigError(f"umvic.conversion: {o['conversion']!r}; one of {CONVERSIONS}")
    if o["pss_distribution"] not in DISTRIBUTIONS:
        raise UmvicConfigError(f"umvic.pss_distribution: {o['pss_distribution']!r}; one of {DISTRIBUTIONS}")
    o["p_d"] = 0.2 * np.asarray(model.sea.tau_max, float) if o["p_d"] is None else _vec(o["p_d"], n, "umvic.p_d", order)
    for i, v in enumerate(o["p_d"]):
        if not (v > 0.0):  # inf allowed (unbounded PSS, for tests)
            raise UmvicConfigError(f"umvic.p_d of {model.joint_names[i]}: {v}; must be > 0")
    for key in ("E_psi0", "E_psi_max", "eps_dtheta", "pss_reg"):
        v = float(o[key])
        if math.isnan(v) or v < 0.0 or (key != "E_psi_max" and not math.isfinite(v)):
            raise UmvicConfigError(f"umvic.{key}: {o[key]}; must be finite and >= 0")
        o[key] = v
    if o["E_psi0"] > o["E_psi_max"]:
        raise UmvicConfigError(f"umvic.E_psi0 = {o['E_psi0']} exceeds umvic.E_psi_max = {o['E_psi_max']}")
    o["log_energy"] = bool(o["log_energy"])
    if o["a_vs"] not in ("one", "appendix_b"):
        raise UmvicConfigError(f"umvic.a_vs: {o['a_vs']!r}; one of ['one', 'appendix_b']")
    if o["a_vs"] == "appendix_b" and not ALLOW_A_VS_DROP:
        raise UmvicConfigError(A_VS_REFUSED)
    for key in ("eps_switch", "filter_cutoff_hz"):
        v = float(o[key])
        if not (math.isfinite(v) and v > 0.0):
            raise UmvicConfigError(f"umvic.{key}: {o[key]}; must be finite and > 0")
        o[key] = v
    sp = o["spring"]
    if sp is None:
        o["spring"] = LinearSpring(model.sea.K)
    else:
        if not isinstance(sp, Mapping) or sp.get("type") != "cubic" or set(sp) != {"type", "K3"}:
            raise UmvicConfigError(f"umvic.spring: {sp!r}; expected {{type: cubic, K3: [...]}}")
        K3 = _vec(sp["K3"], n, "umvic.spring.K3", order)
        if np.any(~np.isfinite(K3)) or np.any(K3 < 0):
            raise UmvicConfigError(f"umvic.spring.K3: {K3.tolist()}; must be finite and >= 0 (hardening)")
        o["spring"] = CubicSpring(model.sea.K, K3)
    return UmvicOptions(o)


# ============================================================================= gains
class _FixedGains:
    """Constant gains behind the ``GainSchedule.update`` signature, for tests and
    ``gains=`` injection: update(t, th_E, th_E', q_ES) -> (K, K', released)."""

    def __init__(self, K_PM, K_DM, K_PJ, K_DJ):
        from umvic_ros.control.gains import GainSet

        self.gains = GainSet(np.array([K_PM, K_DM, K_PJ, K_DJ], dtype=float))
        self.rates = GainSet(self.gains.array.shape[1])

    def reset(self, t, initial=None):
        pass

    def set_targets(self, targets, t=None):
        raise KeyError(f"fixed gains cannot change {sorted(targets)}")

    def update(self, t, theta_E, dtheta_E, q_ES):
        return self.gains, self.rates, 0.0


def _options_and_gains(params: Mapping, model):
    """(umvic options, GainSchedule) from the parameters (see ``UmvicController``)."""
    if "joints" in params or any(isinstance(k, str) and k.startswith("umvic_controller") for k in params):
        from umvic_ros.control.config import load_config

        cfg = load_config(params, model)
        return cfg.section("umvic"), cfg.section("gains").make_schedule(model.joint_names)
    return parse_umvic_options(params.get("umvic"), model), _make_schedule(params, model, None)


def _make_schedule(params: Mapping, model, order):
    from umvic_ros.control.gains import GAIN_NAMES, GainSchedule

    g = dict(params.get("gains") or {})
    if not g:
        raise UmvicConfigError("gains: missing (need K_PM, K_DM, K_PJ, K_DJ per joint)")
    ramp_time = float(g.pop("ramp_time", 2.0))
    extra = {k: g.pop(k) for k in ("initial_scale", "rest_velocity", "rest_error") if k in g}
    targets = {k: _vec(g[k], model.n, f"gains.{k}", order) for k in GAIN_NAMES if k in g}
    return GainSchedule(targets if len(targets) == 4 else g, ramp_time=ramp_time,
                        joint_names=model.joint_names, **extra)


# ========================================================================== the law
class UmvicController(Controller):
    """UMVIC (eq. 5 with 8, 16-18, 38 and the E_psi store); see the module docstring.

    ``UmvicController(model, params, *, gains=None, link_terms=True, pss=True, conversion=None)``:
    params is the ``ros__parameters`` mapping. With a ``joints`` key it is validated as a whole by
    ``control.config.load_config`` (the node's file); without one (unit tests, benchmarks) only
    ``gains`` (model order, ``GainSchedule`` keywords) and ``umvic`` are read. ``gains=`` injects an
    object with the ``GainSchedule`` interface (tests).

    The step path the node calls: ``step(t, state, ref)`` then, right after publishing,
    ``prepare(t_next, ref_next)`` (optional: without it ``step`` computes th_d itself; both paths
    give identical results, test_umvic_law.py).

    Implementation (speed, n = 7): the measured [th, th', q, q'] are copied into the rows of one
    (4, n) array, the errors E = [th_E, th_E', q_ES, q_E'] are one subtraction from the prepared
    [th_d, th_d', q_d, q_d'], and the products needed by eq. (5), p_ss (17) and V (13) are three
    element-wise products into one (12, n) array P = [C_E * E; K * E; C_X * X] reduced by one
    (3, 12) matrix product: row 0 the feedback torque, row 1 the bracket of p_ss's th_E' term, row
    2 the spring + damper torque K (th - q) + D th'. Record arrays are views of persistent buffers
    (keys fixed at construction); only scalars are written per step.
    """

    name = "umvic"
    _link_terms = True
    _pss = True
    _conversion: str | None = None

    def __init__(self, model, params: Mapping | None = None, *, gains=None, link_terms: bool | None = None,
                 pss: bool | None = None, conversion: str | None = None) -> None:
        params = params or {}
        self.model = model
        n = self.n = model.n
        opt, schedule = _options_and_gains(params, model)
        self.link_terms = self._link_terms if link_terms is None else bool(link_terms)
        self.use_pss = (self._pss if pss is None else bool(pss)) and self.link_terms
        conv = conversion or self._conversion or opt["conversion"]
        self.options = opt
        self.spring = opt["spring"]
        self.conversion = _make_conversion(conv, model, self.spring, opt)
        self.conversion_name = conv
        self.gains = gains if gains is not None else schedule
        self._rates_always = not hasattr(self.gains, "ramping")
        self._validate_gains()
        # one (29, n) block B (views below): X, E, P, R, w = g - R2, tau_PSS, K' * E. The scalar
        # products of p_ss (17), (38), the held power and V (13) are entries of F = B[0:8] B^T
        B = self._B = np.zeros((_B_ROWS, n))
        self.pss = PssDistribution(opt["pss_distribution"], opt["p_d"], opt["eps_dtheta"], opt["pss_reg"],
                                   out=B[_B_TAU_PSS])
        self.log_energy = opt["log_energy"]
        self.E_psi0 = opt["E_psi0"]
        self.E_psi_max = opt["E_psi_max"]
        sea = model.sea
        self.J = np.asarray(sea.J, float)
        self.D = np.asarray(sea.D, float)
        self.K0 = np.asarray(sea.K, float)
        self._half_lt = 0.5 if self.link_terms else 0.0
        self._want_F = self.use_pss or self.log_energy
        self._pm = model.model
        self._gdata = self._pm.createData()
        self._vdata = self._pm.createData()
        self._shape = (n,)
        # X = [th, th', q, q'], E = [th_E, th_E', q_ES, q_E'] (views below)
        self._X = B[0:4]
        self._E = B[4:8]
        self._XE = B[0:8]
        self.theta_E, self.dtheta_E, self.q_ES, self.dq_E = self._E
        # a_vs = 1: q_ES = q_E; the switching conversion keeps q_E itself (a_vs can drop)
        self.q_E = self.conversion.q_E if self.conversion.state_dependent else self.q_ES
        # P = [C_E * E; K * E; C_X * X]; C_E = [K, J, -K, -D], C_X = [K, D, -K, 0] (J th_E' for V only)
        self._P = B[8:20]
        self._CE = np.array([self.K0, self.J, -self.K0, -self.D])
        self._CX = np.array([self.K0, self.D, -self.K0, np.zeros(n)])
        self.Kt = self._CE[0]  # K(t) (secant at the measured deflection; constant if linear)
        lt = 1.0 if self.link_terms else 0.0
        self._Wm = np.zeros((3, 12))
        self._Wm[0, 4:8] = [1.0, 1.0, lt, lt]  # K_PM th_E + K_DM th_E' + K_PJ q_ES + a_v1 K_DJ q_E'
        self._Wm[1, 0:4] = [1.0, 0.0, 1.0, 1.0]  # K th_E - K q_E - D q_E' ...
        self._Wm[1, 6:8] = 1.0  # ... + K_PJ q_ES + K_DJ q_E'
        self._Wm[2, 8:12] = 1.0  # K (th - q) + D th'
        self._R = B[20:23]
        self._w_pss = B[_B_W]  # g - K (th - q) - D th'
        self._P_dKE = B[25:29]  # K' * E, when a ramp runs
        self._F = np.zeros((8, _B_ROWS))
        self._F_flat = self._F.reshape(-1)
        self._F_B_T = B.T
        self._Fi = np.array(_F_INDEX)
        # persistent views (a slice costs as much as a small numpy call)
        self._P_CE, self._P_KE, self._P_CX = self._P[0:4], self._P[4:8], self._P[8:12]
        self._P4, self._P6 = self._P[4], self._P[6]
        self._R0, self._R1, self._R2 = self._R
        self.tau = np.zeros(n)
        self.tau_md = np.zeros(n)
        self._w = np.zeros(n)
        self._ones_n = np.ones(n)
        self._Jd = np.zeros(n)
        self.record: dict = {}
        self._rec_gains = self._rec_rates = None
        self.reset_state()
        self._init_record()
        self._out = ControlOutput(self.tau, self.record)

    # ------------------------------------------------------------------ setup
    def _validate_gains(self):
        from umvic_ros.control.gains import validate_gains

        self.gain_report = validate_gains(self.gains.targets if hasattr(self.gains, "targets") else self.gains.gains,
                                          self.model, conversion=self.conversion_name,
                                          link_terms=self.link_terms)

    def reset_state(self) -> None:
        self.E_psi = self.E_psi0
        self.E_deficit = 0.0
        self.E_spilled = 0.0
        self.E_released = 0.0
        self.n_store_empty = 0
        self.n_steps = 0
        self._int_sse = 0.0
        self._int_sl = 0.0
        self._p_sse = 0.0
        self._p_sl = 0.0
        self._t_prev: float | None = None
        self.conversion.reset()
        self.pss.reset()

    def reset(self, t: float, state: MeasuredState) -> None:
        """Restart at t: E_psi = E_psi0, counters cleared, gains ramp in (GainSchedule.reset)."""
        self._check_state(state)
        self.reset_state()
        self.gains.reset(t)
        self._t_prev = float(t)

    def set_gain_targets(self, targets: Mapping[str, np.ndarray], t: float | None = None) -> None:
        """Decreases apply at the next step, increases ramp (GainSchedule); the resulting set is
        validated first (as a contact set: K_PJ = 0 allowed)."""
        from umvic_ros.control.gains import GAIN_NAMES, GainSet, validate_gains

        if not hasattr(self.gains, "targets"):
            return self.gains.set_targets(targets, t)
        new = self.gains.targets.copy()
        for k, v in targets.items():
            if k not in GAIN_NAMES:
                raise KeyError(f"{self.name}: unknown gain {k!r}; known: {list(GAIN_NAMES)}")
            new.array[GAIN_NAMES.index(k)] = np.asarray(v, float)
        validate_gains(GainSet(new.array), self.model, conversion=self.conversion_name,
                       label="contact", link_terms=self.link_terms)
        self.gains.set_targets(targets, t)

    def prepare(self, t: float, ref: Reference) -> None:
        """Compute th_d, th_d', th_d'' and tau_MD's reference part for (t, ref) ahead of
        ``step(t, ..., ref)`` (off the critical path)."""
        self.conversion.evaluate(t, ref)

    # ------------------------------------------------------------------- step
    def _check_state(self, s: MeasuredState) -> None:
        for key in ("q", "dq", "theta", "dtheta"):
            a = getattr(s, key)
            if getattr(a, "shape", None) != self._shape:
                raise ValueError(f"{self.name}: state.{key} has shape {np.shape(a)}, expected ({self.n},)")

    def _bad_input(self, t, state, ref) -> ValueError:
        msgs = []
        for owner, obj, keys in (("state", state, ("q", "dq", "theta", "dtheta")),
                                 ("ref", ref, ("q", "dq", "ddq", "d3q", "d4q"))):
            for k in keys:
                a = np.asarray(getattr(obj, k))
                bad = np.flatnonzero(~np.isfinite(a))
                if bad.size:
                    msgs.append(f"{owner}.{k} of {[self.model.joint_names[i] for i in bad]} = {a[bad].tolist()}")
        if not math.isfinite(t):
            msgs.append(f"t = {t}")
        return ValueError(f"{self.name}: non-finite torque at t = {t}: " + ("; ".join(msgs) or "internal overflow"))

    def step(self, t: float, state: MeasuredState, ref: Reference) -> ControlOutput:
        q, dq, th, dth = state.q, state.dq, state.theta, state.dtheta
        sh = self._shape
        if q.shape != sh or dq.shape != sh or th.shape != sh or dth.shape != sh:
            self._check_state(state)
        conv = self.conversion
        sd = conv.state_dependent
        if sd:
            conv.evaluate_state(t, ref, state)
            self._Wm[0, 7] = conv.a_v1 if self.link_terms else 0.0  # a_v1 K_DJ q_E'
        else:
            conv.evaluate(t, ref)
        X, E, P = self._X, self._E, self._P
        X[0] = th
        X[1] = dth
        X[2] = q
        X[3] = dq
        np.subtract(conv.Dref, X, out=E)
        th_E, dth_E, q_ES, dq_E = self.theta_E, self.dtheta_E, self.q_ES, self.dq_E
        Kg, dKg, released = self.gains.update(t, th_E, dth_E, q_ES)
        dt = t - self._t_prev if self._t_prev is not None else 0.0
        self._t_prev = t
        if released:
            self.E_released += released
        if self.spring.nonlinear:  # K(t) = f(delta)/delta at the measured deflection
            self._secant_update(th, q, conv)
            tau_md = self.tau_md
        else:
            tau_md = conv.tau_md_ref
        # P = [C_E * E; K * E; C_X * X]; R = W P: feedback torque, p_ss bracket, spring + damper
        np.multiply(self._CE, E, out=self._P_CE)
        np.multiply(Kg.array, E, out=self._P_KE)
        np.multiply(self._CX, X, out=self._P_CX)
        np.dot(self._Wm, P, out=self._R)
        tau = np.add(self._R0, tau_md, out=self.tau)
        if sd and conv.a_v0:
            tau += conv.tau_c0  # a_v0 tau_C0 (5)
        p_ss = p_sse = p_sl = 0.0
        V = v2 = 0.0
        ramp = self._rates_always or self.gains.ramping
        if self._want_F:
            if self.use_pss:
                g = pin.computeGeneralizedGravity(self._pm, self._gdata, q)
                np.subtract(g, self._R2, out=self._w_pss)
                if ramp:
                    np.multiply(dKg.array, E, out=self._P_dKE)
            # every scalar product at once (F = [X; E] B^T), picked by _F_INDEX
            np.dot(self._XE, self._F_B_T, out=self._F)
            (dq_w, dthE_R1, dqE_P6, thE_dK_thE, qES_dK_qES, dthE_tau,
             dthE_J_dthE, thE_KPM_thE, qES_KPJ_qES, dq_dq, dthE_dthE) = self._F_flat[self._Fi].tolist()
            if self.log_energy:
                V = (pin.computeKineticEnergy(self._pm, self._vdata, q, dq)
                     + 0.5 * (dthE_J_dthE + thE_KPM_thE) + self._half_lt * qES_KPJ_qES)
                v2 = dq_dq + dthE_dthE
        if self.use_pss:
            # (17): q'^T (g - K (th - q) - D th') + th_E'^T (K th_E - K q_E + K_PJ q_ES + (K_DJ - D) q_E')
            #       - q_ES'^T K_PJ q_ES
            P6 = self._P6
            p_ss = dq_w + dthE_R1 - dqE_P6
            if sd and not conv.a_vs:  # q_ES = -q: -K q_E = -K q_ES - K q_d; q_ES' = q_E' - q_d'
                p_ss += float(ref.dq @ P6) - float(dth_E @ (self.K0 * ref.q))
            if sd and conv.a_v0:  # tau_C0's power, no K_DJ q_E' (switching.SwitchingConversion.power_c0)
                p_ss += conv.power_c0(dth_E, dq_E, Kg.K_DJ)
            p_sse = p_ss
            if ramp:  # (38); K' = 0 unless a ramp runs
                p_sse -= 0.5 * (thE_dK_thE + qES_dK_qES)
            # th_e' = -th_E': the power the held tau_PSS of the last interval delivers at its end
            pss = self.pss
            p_held = -dthE_tau
            # every distribution is odd: tau_PSS(th_e', p) = tau_PSS(-th_E', p) = tau_PSS(th_E', -p)
            p_sl = -pss(dth_E, -p_sse)
            tau += pss.tau
            if dt > 0.0:
                self._store(dt, p_sse, p_held)
        self._p_sse = p_sse
        self._p_sl = p_sl
        self.n_steps += 1
        if not math.isfinite(sum(tau.tolist())):  # any NaN or inf
            raise self._bad_input(t, state, ref)
        self._fill_record(Kg, dKg, p_ss, p_sse, p_sl, V, v2)
        return self._out  # the same object each step: tau and record are overwritten next call

    def _secant_update(self, th, q, conv) -> None:
        Kt = self.Kt
        w = self._w
        np.subtract(th, q, out=w)
        self.spring.secant(w, out=Kt)
        self._CE[2] = -Kt
        self._CX[0] = Kt
        self._CX[2] = -Kt
        np.subtract(conv.theta_d, conv.Dref[2], out=w)
        np.multiply(Kt, w, out=self.tau_md)
        self.tau_md += conv.tau_md_ref

    def _store(self, dt: float, p_sse: float, p_held: float) -> None:
        """E_psi over the last interval [t - dt, t] (trapezoid): the power asked for, p_sse,
        at both ends; the power the HELD tau_PSS delivered, at the start (p_sl of the last step)
        and at the end (p_held = th_e'(t)^T tau_PSS(t - dt))."""
        d_sse = 0.5 * (self._p_sse + p_sse)
        d_sl = 0.5 * (self._p_sl + p_held)
        self._int_sse += dt * abs(d_sse)
        self._int_sl += dt * abs(d_sl)
        E = self.E_psi + dt * (d_sse - d_sl)
        if E < 0.0:
            self.E_deficit -= E
            self.n_store_empty += 1
            E = 0.0
        elif E > self.E_psi_max:
            self.E_spilled += E - self.E_psi_max
            E = self.E_psi_max
        self.E_psi = E

    # ----------------------------------------------------------------- record
    def _init_record(self) -> None:
        conv = self.conversion
        r = self.record
        r.update(theta_d=conv.theta_d, dtheta_d=conv.dtheta_d, ddtheta_d=conv.ddtheta_d,
                 theta_E=self.theta_E, dtheta_E=self.dtheta_E, q_E=self.q_E, dq_E=self.dq_E, q_ES=self.q_ES,
                 tau_md=self.tau_md if self.spring.nonlinear else conv.tau_md_ref, tau_pss=self.pss.tau,
                 K_t=self.Kt, n_pss_clamp=self.pss.n_clamp, a_v0=0.0, a_v1=1.0, a_vs=1.0)
        if conv.state_dependent:
            r["tau_c0"] = conv.tau_c0
        self._fill_record(self.gains.gains, self.gains.rates, 0.0, 0.0, 0.0, 0.0, 0.0)

    def _fill_record(self, Kg, dKg, p_ss, p_sse, p_sl, V, v2) -> dict:
        """Scalars of the step into the record (arrays are persistent views). V (13) and
        v2 = |q'|^2 + |th_E'|^2 come from the step (0 before the first one)."""
        r = self.record
        if Kg is not self._rec_gains or dKg is not self._rec_rates:  # persistent views otherwise
            self._rec_gains, self._rec_rates = Kg, dKg
            r["K_PM"], r["K_DM"], r["K_PJ"], r["K_DJ"] = Kg.K_PM, Kg.K_DM, Kg.K_PJ, Kg.K_DJ
            r["dK_PM"], r["dK_PJ"] = dKg.K_PM, dKg.K_PJ
        r["p_ss"] = p_ss
        r["p_sse"] = p_sse
        r["p_sl"] = p_sl
        r["pss_fraction"] = p_sl / p_sse if p_sse != 0.0 else 1.0
        r["pss_fraction_cum"] = self._int_sl / self._int_sse if self._int_sse > 0.0 else 1.0
        r["E_psi"] = self.E_psi
        r["E_deficit"] = self.E_deficit
        r["E_spilled"] = self.E_spilled
        r["E_released"] = self.E_released
        r["n_store_empty"] = self.n_store_empty
        r["n_pss_clamp_steps"] = self.pss.n_clamp_calls
        r["pss_clamped"] = self.pss.clamped_last
        conv = self.conversion
        if conv.state_dependent:
            r["a_v0"], r["a_v1"], r["a_vs"], r["a_a1"] = conv.a_v0, conv.a_v1, conv.a_vs, conv.a_a1
            r["n_a_v0"], r["n_a_vs0"], r["a_vc"], r["n_a_vc0"] = conv.n_a_v0, conv.n_a_vs0, conv.a_vc, conv.n_a_vc0
        if self.log_energy:
            if self.n_steps == 0:
                psi = 0.0
            else:
                psi = math.sqrt(2.0 * self.E_psi / v2) if v2 > 0.0 else (0.0 if self.E_psi == 0.0 else math.inf)
            r["V"] = V
            r["V_plus_E_psi"] = V + self.E_psi
            r["psi"] = psi
        return r

    def lyapunov(self, state: MeasuredState) -> float:
        """V of eq. (13) at the errors of the last step, by separate products (the record's V is
        the same sum from the step's F = [X; E] B^T; test/test_umvic_fast.py compares both):
        0.5 q'^T M q' + 0.5 th_e'^T J th_e' + 0.5 th_E^T K_PM th_E + 0.5 q_ES^T K_PJ q_ES
        (the K_PJ term only with link terms). Uses P = K * E of the last step."""
        ke = pin.computeKineticEnergy(self._pm, self._vdata, state.q, state.dq)
        d = self.dtheta_E
        np.multiply(self.J, d, out=self._Jd)
        V = ke + 0.5 * (float(d @ self._Jd) + float(self.theta_E @ self._P4))
        if self.link_terms:
            V += 0.5 * float(self.q_ES @ self._P6)
        return V


@register("umvic")
class Umvic(UmvicController):
    """UMVIC with the ``umvic`` section's conversion (default ``simplified``)."""

    name = "umvic"


@register("motor_pd")
class MotorPD(UmvicController):
    """UMVIC's tau_MD feed-forward with motor PD only (K_PM th_E + K_DM th_E'): no link terms,
    no PSS. The ablation of the non-collocated terms and their power shaping."""

    name = "motor_pd"
    _link_terms = False
    _pss = False


@register("umvic_full_model")
class UmvicFullModel(UmvicController):
    """UMVIC with the full-model link-to-motor conversion (``FullModelConversion``), identical
    gains: the paper's Fig. 7 comparator."""

    name = "umvic_full_model"
    _conversion = "full_model"


# ==================================================================== config section
def _register_section() -> None:
    from umvic_ros.control.config import Param, register_section

    register_section(
        "umvic",
        [
            Param("conversion", "str", "simplified", "link-to-motor conversion: simplified (9, 32, 33; a_v1 always, "
                  "a_vs = 1) | full_model (the umvic_full_model controller) | switching | linear_c0",
                  choices=CONVERSIONS),
            Param("pss_distribution", "str", "sign_l1", "how p_sse is spread over the joints: paper (16) | "
                  "min_norm | sign_l1 (max-norm optimal, weighted by p_d) | min_norm_reg (Lipschitz, partial)", choices=DISTRIBUTIONS),
            Param("p_d", "per_joint", [], "bound on |tau_PSS_i| (empty: 0.2 tau_max)", "Nm", lo=0.0, lo_open=True,
                  allow_empty=True),
            Param("E_psi0", "float", 0.0, "initial virtual energy store E_psi (restored at reset)", "J", lo=0.0),
            Param("E_psi_max", "float", math.inf, "upper bound of E_psi (power beyond it is dropped)", "J", lo=0.0),
            Param("eps_dtheta", "float", EPS_DTHETA, "numerical zero of |th_e'_i| for the PSS", "rad/s", lo=0.0),
            Param("pss_reg", "float", PSS_REG, "regularisation of min_norm_reg: th_e' p / (|th_e'|^2 + reg^2)",
                  "rad/s", lo=0.0),
            Param("log_energy", "bool", True, "evaluate V (eq. 13, link kinetic energy in O(n)) and psi for the record"),
            Param("a_vs", "str", "one", "switching / linear_c0: a_vs of eq. (6): one (always 1) | appendix_b "
                  "(refused: see A_VS_REFUSED)", choices=("one", "appendix_b")),
            Param("eps_switch", "float", 1e-9, "switching / linear_c0: numerical zero of th_E' (a_v1), q' (a_a1) "
                  "and of the velocity entries of a_vst (51)", "rad/s", lo=0.0, lo_open=True),
            Param("filter_cutoff_hz", "float", 100.0, "switching / linear_c0: cutoff of the filtered "
                  "derivatives of the a_v0 branch (motor acceleration and jerk, link acceleration)", "Hz",
                  lo=0.0, lo_open=True),
            Param("spring.type", "str", "cubic", "nonlinear spring model (omit the spring section for the "
                  "SEA file's linear K)", choices=("cubic",)),
            Param("spring.K3", "per_joint", [], "cubic coefficient, f = K delta + K3 delta^3", "Nm/rad^3", lo=0.0,
                  allow_empty=True),
        ],
        parse=lambda nested, ctx: parse_umvic_options(nested, ctx.model, ctx.from_param),
        owner="control/umvic.py",
        description="UMVIC law options (eqs. 5, 9, 16-18, 32-33, 38, 41-42)",
    )


_register_section()
