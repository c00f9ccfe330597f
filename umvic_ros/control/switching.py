"""The switching link-to-motor conversion of the UMVIC law (paper (26)/(30), (34), (35), tau_C0 (7),
Appendix B switches): ``SwitchingConversion``, selected by ``umvic.conversion: switching | linear_c0``
(``umvic._make_conversion``). The law itself is ``umvic.UmvicController``."""

from __future__ import annotations

import numpy as np

from umvic_ros.control.umvic import SimplifiedConversion, UmvicConfigError


class SwitchingConversion:
    """The paper's switching conversion (26) with (9)/(32)/(33) when th_E' != 0 (a_v1 = 1) and
    (30)/(34)/(35) when th_E' == 0 (a_v0 = 1), tau_C0 and the switches of Appendix B.

    ``variant``: "switching" -> tau_C0 of (7), K (th_e - q_e) + J th_e'' - D q_e';
                 "linear_c0" -> the linear-K alternative, J th_e'' - D q_e' - K q_e (with 30, eq. 31).
    Switches ("== 0" means every element at or below ``eps_switch``, rad/s):
        a_v1 = 1 if th_E' != 0, where th_E' uses the a_v1-branch th_d' (reference-only): the
               decision cannot use the branch it selects; a_v0 = 1 - a_v1;
        a_a1 = 1 if q' != 0;
        a_vs = (1 - a_a1 + a_v1)(1 - a_a1 + a_v1)^+ (eq. 6) with ``a_vs = "appendix_b"``, i.e. 0
               only when th_E' == 0 and q' != 0; or a_vs = 1 always (``a_vs = "one"``, default).
    The a_v0 branch needs motor acceleration and jerk and link acceleration (tau_C0, 34, 35): they
    come from filtered differentiation inside the controller (``TustinDifferentiator`` of
    ``model.derivatives``, cutoff ``filter_cutoff_hz``): th'' = d/dt th', th''' = d/dt th'',
    q'' = d/dt q', updated every step from the measured velocities. The a_v1 branch is
    reference-only and prepared like ``simplified``. Linear spring only: with K(t) the a_v0
    branch needs K'' of Appendix C (53), i.e. the deflection acceleration th'' - q'' inside th_d'',
    and (39) the switch a_vc of (51) on [q_FT''; q_FT'] -- refused (``UmvicConfigError``).
    """

    state_dependent = True

    def __init__(self, model, spring, variant: str, a_vs_rule: str, eps_switch: float, cutoff_hz: float) -> None:
        if spring.nonlinear:
            raise UmvicConfigError(
                f"umvic.conversion {variant}: not offered with a nonlinear spring: the a_v0 branch (30) with "
                "K(t) needs K'' (Appendix C, eq. 53), i.e. the deflection acceleration th'' - q'', and tau_C0 (39) "
                "the switch a_vc of eq. (51) on [q_FT''; q_FT'] (link acceleration); use conversion simplified")
        from umvic_ros.model.derivatives import TustinDifferentiator

        n = model.n
        self.name = variant
        self.model = model
        self.base = SimplifiedConversion(model, spring)
        self.K = self.base.K
        self.J = self.base.J
        self.D = self.base.D
        self.variant = variant
        self.a_vs_rule = a_vs_rule
        self.eps = float(eps_switch)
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
        self.n_a_v0 = 0
        self.n_a_vs0 = 0
        self._t_meas: float | None = None

    @property
    def n_prepared_hits(self):
        return self.base.n_prepared_hits

    def reset(self) -> None:
        self.base.reset()
        for f in (self.ddtheta, self.d3theta, self.ddq):
            f.initialised = False
        self._t_meas = None
        self.n_a_v0 = 0
        self.n_a_vs0 = 0

    def evaluate(self, t, ref) -> None:
        """The reference-only a_v1 branch (prepared)."""
        self.base.evaluate(t, ref)

    def evaluate_state(self, t, ref, state) -> None:
        """Filters, switches and the active branch at (t, ref, measured state)."""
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
