"""The switching link-to-motor conversion of the UMVIC law (paper (26)/(30), (34), (35), tau_C0 (7)
and (39), Appendix B switches, Appendix C for a nonlinear spring): ``SwitchingConversion``, selected
by ``umvic.conversion: switching | linear_c0`` (``law.make_conversion``). The law itself is
``law.UmvicController``.

Numerical zeros used here:

* ``eps_switch`` (rad/s, option ``umvic.eps_switch``, default 1e-9): "th_E' == 0" (a_v1) and
  "q' == 0" (a_a1) mean every element at or below it; also the velocity entries of a_vst (51).
* ``eps_switch * 2 pi filter_cutoff_hz`` (rad/s^2, derived; 6.3e-7 with the defaults): the
  acceleration entries [q''; th_e''] of a_vst (51). An acceleration below it changes the velocity
  by less than eps_switch within one time constant of the filter that measures it.
* the secant K(delta) = f(delta)/delta needs none for the cubic spring (closed form
  K0 + K3 delta^2, no division by delta).
"""

from __future__ import annotations

import math

import numpy as np

from umvic_ros.control.umvic.reference import ConversionError, SimplifiedConversion
from umvic_ros.model.springs import CubicSpring


def secant_rates(spring, delta, ddelta, dddelta):
    """K, K', K'' of the secant stiffness K(delta) = f(delta)/delta along delta(t) = th - q
    (the K(t) of section V.B and its derivatives in Appendix C (52), (53)). Cubic spring:
    K = K0 + K3 delta^2, K' = 2 K3 delta delta', K'' = 2 K3 (delta'^2 + delta delta'')."""
    if not isinstance(spring, CubicSpring):
        raise ConversionError(f"umvic.spring: secant rates of {type(spring).__name__} are not implemented")
    K3 = spring.K3
    K = spring.K0 + K3 * delta * delta
    dK = 2.0 * K3 * delta * ddelta
    ddK = 2.0 * K3 * (ddelta * ddelta + delta * dddelta)
    return K, dK, ddK


class SwitchingConversion:
    """The paper's switching conversion (26) with (9)/(32)/(33) when th_E' != 0 (a_v1 = 1) and
    (30)/(34)/(35) when th_E' == 0 (a_v0 = 1), tau_C0 and the switches of Appendix B.

    ``variant``: "switching" -> tau_C0 of (7), K (th_e - q_e) + J th_e'' - D q_e' (linear spring);
                                (39) with the switch a_vc of (51) (nonlinear spring);
                 "linear_c0" -> the linear-K alternative, J th_e'' - D q_e' - K q_e (with 30, eq. 31),
                                i.e. (39) with a_vc = 0 (K = K(t) with a nonlinear spring).
    Switches ("== 0": every element at or below the numerical zeros of the module docstring):
        a_v1 = 1 if th_E' != 0, where th_E' uses the a_v1-branch th_d' (reference-only): the
               decision cannot use the branch it selects; a_v0 = 1 - a_v1;
        a_a1 = 1 if q' != 0;
        a_vs = (1 - a_a1 + a_v1)(1 - a_a1 + a_v1)^+ (eq. 6) with ``a_vs = "appendix_b"``, i.e. 0
               only when th_E' == 0 and q' != 0; or a_vs = 1 always (``a_vs = "one"``, default);
        a_vc = (a_v0 - 1 - a_vst)(a_v0 - 1 - a_vst)^+ (Appendix B, 51), a_vst = 1 if any element of
               [q_FT''; q_FT'] = [q''; th_e''; q'; th_e'] != 0 (th_e', th_e'' of the a_v1 branch, as
               for a_v1). So a_vc = 0 only when a_v0 = 1 and q' = q'' = th_e'' = 0 (at rest); it
               acts only in the a_v0 branch, on the K th_e term of (39). Nonlinear spring with
               ``switching`` only; 1 for the linear spring's (7), 0 for ``linear_c0`` (recorded).
    The a_v0 branch needs motor acceleration and jerk and link acceleration (tau_C0, 34, 35): they
    come from filtered differentiation inside the controller (``TustinDifferentiator`` of
    ``model.derivatives``, cutoff ``filter_cutoff_hz``): th'' = d/dt th', th''' = d/dt th'',
    q'' = d/dt q', updated every step from the measured velocities. The a_v1 branch is
    reference-only and prepared like ``simplified`` (nonlinear spring: the static deflection
    f^-1(g(q_d)), see ``SimplifiedConversion``).

    Nonlinear spring, a_v0 branch, with K = K(t) = f(delta)/delta at the MEASURED deflection
    delta = th - q (as the law's tau_MD and p_ss use it) and u = g(q) - D th' (D constant):
        th_d   = q_d   + K^-1 u                                                     (30)
        th_d'  = q_d'  + K^-1 (u' - K' (th_d - q_d))                                (52)
        th_d'' = q_d'' + K^-1 (u'' - K'' (th_d - q_d) - 2 K' (th_d' - q_d'))        (53)
        u' = G(q) q' - D th'',  u'' = d2/dt2 g(q) - D th''' (the printed (53) has D th'' for the
        motor jerk term, design note sec. 6); K', K'' (``secant_rates``) need delta' = th' - q' and
        the deflection acceleration delta'' = th'' - q'' (filtered);
        tau_C0 = J th_e'' - D q_e' + K (a_vc th_e - q_e)                            (39)
    The law adds K(t) (th_d - q_d) = u to tau_MD (8); J th_d'' of tau_MD cancels against the
    J th_e'' of tau_C0, so th''' and K'' enter V's bookkeeping (record ``ddtheta_d``), not the torque.

    Power of the a_v0 branch (``power_c0``, added to p_ss by the law): the PSS must cancel
    th_e'^T (a_v0 tau_C0 + a_v1 K_DJ q_E' + ...) in V'. Eq. (17) is written for a_v1 = 1; in the a_v0
    branch th_E' of the ACTIVE th_d' (34)/(52) is not zero (only the a_v1-branch one is), so
    p_ss gets th_E'^T tau_C0 - th_E'^T K_DJ q_E'. With it the V' identity holds in both branches
    (test/test_switching_nonlinear.py, linear and cubic spring).

    Nonlinear spring: offered, with the paper's (39) + a_vc (51) as the default of ``switching``
    (``linear_c0``: a_vc = 0), but not the default conversion (``simplified`` stays): safe, and
    no better in tracking (docs/decisions/switching-nonlinear-spring.md). a_vc dropping removes
    K th_e = K (th - th_d) from (39), a term that vanishes at the equilibrium th = th_d (a step of
    K th_E, not a pull towards q = 0 as with a_vs = 0). ``a_vs = "appendix_b"`` stays refused
    (``law.A_VS_REFUSED``); with a nonlinear spring it is refused even for tests (tau_MD's
    K(t) (th_d - a_vs q_d) would be wrong).
    """

    state_dependent = True

    def __init__(self, model, spring, variant: str, a_vs_rule: str, eps_switch: float, cutoff_hz: float) -> None:
        """Args: model: ``ArmModel``; spring: ``LinearSpring`` or ``CubicSpring``; variant:
        "switching" | "linear_c0"; a_vs_rule: "one" | "appendix_b"; eps_switch: rad/s;
        cutoff_hz: Hz of the filtered derivatives. Raises ``ConversionError`` for a spring
        without secant rates, or a nonlinear spring with ``a_vs_rule`` other than "one"."""
        from umvic_ros.model.derivatives import TustinDifferentiator

        n = model.n
        self.name = variant
        self.model = model
        self.spring = spring
        self.nonlinear = bool(spring.nonlinear)
        if self.nonlinear:
            secant_rates(spring, np.zeros(n), np.zeros(n), np.zeros(n))  # refuses an unknown spring
            if a_vs_rule != "one":
                raise ConversionError(f"umvic.a_vs: {a_vs_rule!r} with a nonlinear spring is not offered (not "
                                       "measured; the law's K(t) (th_d - q_d) assumes a_vs = 1); use a_vs: one")
        self.base = SimplifiedConversion(model, spring)
        self.K = self.base.K
        self.J = self.base.J
        self.D = self.base.D
        self.variant = variant
        self.a_vs_rule = a_vs_rule
        self.eps = float(eps_switch)
        #: numerical zero of the accelerations in a_vst (51), rad/s^2 (module docstring)
        self.eps_accel = self.eps * 2.0 * math.pi * float(cutoff_hz)
        self.Dref = np.zeros((4, n))
        self.theta_d, self.dtheta_d = self.Dref[0], self.Dref[1]
        self.ddtheta_d = np.zeros(n)
        self.tau_md_ref = np.zeros(n)
        self.tau_c0 = np.zeros(n)
        self.q_E = np.zeros(n)
        self.ddtheta = TustinDifferentiator.from_cutoff(n, cutoff_hz)  # th''
        self.d3theta = TustinDifferentiator.from_cutoff(n, cutoff_hz)  # th'''
        self.ddq = TustinDifferentiator.from_cutoff(n, cutoff_hz)  # q''
        self.a_v0, self.a_v1, self.a_a1, self.a_vs = 0.0, 1.0, 0.0, 1.0
        self.a_vc = 0.0 if variant == "linear_c0" else 1.0
        self.n_a_v0 = 0
        self.n_a_vs0 = 0
        self.n_a_vc0 = 0  # steps in the a_v0 branch with a_vc = 0
        self._t_meas: float | None = None

    @property
    def n_prepared_hits(self):
        """Evaluations of the a_v1 branch served by the ``prepare`` cache (count)."""
        return self.base.n_prepared_hits

    def reset(self) -> None:
        """Restart: cache, filters (restarted by the next sample), switches (a_v1 = a_vs = 1) and
        counters cleared."""
        self.base.reset()
        for f in (self.ddtheta, self.d3theta, self.ddq):
            f.initialised = False
        self._t_meas = None
        self.a_v0, self.a_v1, self.a_a1, self.a_vs = 0.0, 1.0, 0.0, 1.0
        self.a_vc = 0.0 if self.variant == "linear_c0" else 1.0
        self.n_a_v0 = 0
        self.n_a_vs0 = 0
        self.n_a_vc0 = 0

    def evaluate(self, t, ref) -> None:
        """The reference-only a_v1 branch at (t, ref) (``SimplifiedConversion.evaluate``, cached)."""
        self.base.evaluate(t, ref)

    def power_c0(self, dtheta_E, dq_E, K_DJ) -> float:
        """th_E'^T tau_C0 - th_E'^T K_DJ q_E' (W): what p_ss (17) gains in the a_v0 branch (class
        docstring), for th_E', q_E' (n,) rad/s and K_DJ (n,) Nms/rad."""
        return float(dtheta_E @ self.tau_c0) - float(dtheta_E @ (K_DJ * dq_E))

    def _a_vst(self, state, ddth, ddq) -> float:
        """a_vst of (51): 1 if any element of [q''; th_e''; q'; th_e'] is non-zero (a_v1-branch th_d)."""
        b = self.base
        ev, ea = self.eps, self.eps_accel
        if (float(np.max(np.abs(state.dq))) > ev or float(np.max(np.abs(state.dtheta - b.dtheta_d))) > ev
                or float(np.max(np.abs(ddq))) > ea or float(np.max(np.abs(ddth - b.ddtheta_d))) > ea):
            return 1.0
        return 0.0

    def evaluate_state(self, t, ref, state) -> None:
        """At time t (s): update the filtered th'', th''', q'' from the measured state, decide
        a_v1, a_v0, a_a1, a_vs (and a_vc), and compute th_d, th_d', th_d'', tau_md_ref, tau_C0 and
        q_E of the active branch (the law reads them)."""
        b = self.base
        b.evaluate(t, ref)
        dt = 0.0 if self._t_meas is None else t - self._t_meas
        self._t_meas = t
        ddth = self.ddtheta.update(state.dtheta, dt)
        d3th = self.d3theta.update(ddth, dt)
        ddq = self.ddq.update(state.dq, dt)
        eps = self.eps
        a_v1 = 1.0 if float(np.max(np.abs(b.dtheta_d - state.dtheta))) > eps else 0.0
        a_a1 = 1.0 if float(np.max(np.abs(state.dq))) > eps else 0.0
        if self.a_vs_rule == "appendix_b":
            x = 1.0 - a_a1 + a_v1
            a_vs = 1.0 if x > 0.0 else 0.0  # x (x)^+ with x in {0, 1, 2}
        else:
            a_vs = 1.0
        self.a_v1, self.a_v0, self.a_a1, self.a_vs = a_v1, 1.0 - a_v1, a_a1, a_vs
        K, D, J = self.K, self.D, self.J
        if a_v1:
            self.theta_d[:] = b.theta_d
            self.dtheta_d[:] = b.dtheta_d
            self.ddtheta_d[:] = b.ddtheta_d
            self.tau_md_ref[:] = b.tau_md_ref
            self.tau_c0[:] = 0.0
            if self.variant != "linear_c0":
                self.a_vc = 1.0  # (51) with a_v0 = 0
        elif self.nonlinear:
            self.n_a_v0 += 1
            self._a_v0_nonlinear(ref, state, ddth, d3th, ddq)
        else:
            self.n_a_v0 += 1
            # (30), (34), (35): th_d = q_d + K^-1 (g(q) - D th'), th_d' = q_d' + K^-1 (d/dt g(q) - D th''),
            # th_d'' = q_d'' + K^-1 (d2/dt2 g(q) - D th''')
            g, gd, gdd = self.model.gravity_rates(state.q, state.dq, ddq)
            self.theta_d[:] = ref.q + (g - D * state.dtheta) / K
            self.dtheta_d[:] = ref.dq + (gd - D * ddth) / K
            self.ddtheta_d[:] = ref.ddq + (gdd - D * d3th) / K
            self.tau_md_ref[:] = J * self.ddtheta_d + D * (self.dtheta_d - ref.dq) + K * (self.theta_d - ref.q)
            # tau_C0: (7) K (th_e - q_e) + J th_e'' - D q_e', or the linear-K form J th_e'' - D q_e' - K q_e
            q_e = state.q - ref.q
            c0 = J * (ddth - self.ddtheta_d) - D * (state.dq - ref.dq)
            if self.variant == "linear_c0":
                c0 -= K * q_e
            else:
                c0 += K * (state.theta - self.theta_d - q_e)
            self.tau_c0[:] = c0
        self.Dref[2] = ref.q if a_vs else 0.0
        if not a_vs:
            self.n_a_vs0 += 1
        self.Dref[3] = ref.dq
        np.subtract(ref.q, state.q, out=self.q_E)

    def _a_v0_nonlinear(self, ref, state, ddth, d3th, ddq) -> None:
        """(30), (52), (53) and (39) with K(t) (class docstring)."""
        D, J = self.D, self.J
        Kt, dK, ddK = secant_rates(self.spring, state.theta - state.q, state.dtheta - state.dq, ddth - ddq)
        g, gd, gdd = self.model.gravity_rates(state.q, state.dq, ddq)
        e0 = (g - D * state.dtheta) / Kt  # th_d - q_d        (30)
        e1 = (gd - D * ddth - dK * e0) / Kt  # th_d' - q_d'   (52)
        e2 = (gdd - D * d3th - ddK * e0 - 2.0 * dK * e1) / Kt  # th_d'' - q_d''   (53)
        np.add(ref.q, e0, out=self.theta_d)
        np.add(ref.dq, e1, out=self.dtheta_d)
        np.add(ref.ddq, e2, out=self.ddtheta_d)
        # tau_MD (8) without K(t) (th_d - q_d): the law adds it with the same secant
        self.tau_md_ref[:] = J * self.ddtheta_d + D * (self.dtheta_d - ref.dq)
        if self.variant == "linear_c0":
            a_vc = 0.0
        else:
            a_vc = 1.0 if self._a_vst(state, ddth, ddq) else 0.0  # (51) with a_v0 = 1
            if not a_vc:
                self.n_a_vc0 += 1
        self.a_vc = a_vc
        th_e = state.theta - self.theta_d
        q_e = state.q - ref.q
        self.tau_c0[:] = J * (ddth - self.ddtheta_d) - D * (state.dq - ref.dq) + Kt * (a_vc * th_e - q_e)  # (39)
