"""The energy tank E_psi of the UMVIC law: section V.D's store (eqs. 41-42) as an energy tank in
the sense of the paper's ref. [31] (design note ``umvic-control-law.md`` section 7;
docs/decisions/energy-tank.md has the measurements and what is guaranteed).

Continuous time. For ANY motor torque tau_m, with tau_law the law's torque without tau_PSS and
without the floor (eq. 5), the closed loop of plant (1)-(2) obeys

    V' = -Psi + q'^T tau_e - P,        P = p_sse + th_E'^T (tau_m - tau_law),
    Psi = q'^T D q' + th_e'^T (D + K_DM) th_e'                       (V of eq. 13, p_sse of 38)

(with tau_m = tau_law + tau_PSS: P = p_sse - p_sl). The tank integrates

    E_psi' = sigma Psi_c + P,     Psi_c = q'^T D_c q' + th_e'^T (D_c + K_DM) th_e',  D_c = f D

(f = ``umvic.tank_D_c_fraction`` in [0, 1]; K_DM is the law's own, exact) plus the energy
``released`` by every abrupt decrease of K_PM, K_PJ (``gains/schedule.py``), with sigma = 0 above
E_psi_max (the excess is spilled, counted in ``E_spilled``). Hence

    (V + E_psi)' = -(Psi - sigma Psi_c) + q'^T tau_e <= q'^T tau_e    while the plant's D >= D_c,

whatever the PSS delivers: E_psi = E_psi0 + V(0) - V + int q'^T tau_e - int (Psi - sigma Psi_c) - spill.

Discrete time (``umvic.tank_ledger``):

* ``held_command`` (default): the command tau_k is HELD over [t_k, t_k+1] and P(t) is smooth
  inside the interval, so E_psi advances by the trapezoid of P and sigma Psi_c with both ends
  evaluated for the held command: start a_k = P(x_k, tau_k) (``applied`` corrects it to the
  command actually sent), end b_k = p_sse(x_k+1) + th_E'(t_k+1)^T (tau_k - tau_law(x_k+1)) with
  the gains and the eq. (38) rates that held over the interval. The energy the zero-order hold
  injects is charged to the tank; V + E_psi - int q'^T tau_e rises per step only by the
  quadrature error, O(dt^3) (test/test_umvic_tank.py).
* ``sampled``: b_k = p_sse(x_k+1) + th_E'(t_k+1)^T (tau_k - tau_law(x_k)), the shaping torque held,
  its power sampled (the pre-tank rule with inflow and floor): leaves the ZOH error, O(dt^2).
* ``legacy``: the pre-tank store, kept bit-identical (``legacy_store``): no inflow, no floor, no
  ``applied``; E_psi held at 0 when it would go negative, the shortfall in ``E_deficit``.

Floor (``umvic.tank_floor: gamma_pss``): when E_psi + dt (sigma Psi_c + a) < 0 for the coming
interval, the law changes for that step: the non-collocated link terms tau_L = K_PJ q_ES + a_v1
K_DJ q_E' are scaled by the largest gamma in [0, 1] that keeps the prediction >= 0 (gamma = 0 adds
-th_E'^T tau_L to P when that is positive), then tau_PSS is replaced by the ``sign_l1`` form
delivering the missing power up to its bound p_d. Counted: ``floor_steps`` (the law was changed),
``floor_unmet_steps`` (it did not suffice). The law reaches V' only through th_e'^T tau_m, nil at
th_e' = 0, so no torque-only floor can keep E_psi >= 0 on every step: that rests on the budget
E_psi0 (the task's reserve); E_psi is not clamped at 0, the steps below 0 are counted
(``store_empty_steps``) and the minimum kept (``E_psi_min``).

All energies J, powers W, torques Nm (model order).
"""

from __future__ import annotations

import math

import numpy as np

from umvic_ros.control.umvic.pss import PssDistribution

LEDGERS = ("held_command", "sampled", "legacy")
FLOORS = ("gamma_pss", "none")
#: W, a floor need at or below this is met (the rounding of the power sums)
NEED_TOL = 1e-12


class EnergyTank:
    """E_psi and its ledger (module docstring). The law calls, per step: ``close`` (end of the last
    interval), ``floor`` when ``need`` > 0, ``open`` (start of the next); ``applied`` from the
    runtime; ``legacy_store`` instead of all of them for ``ledger: legacy``.

    Attributes (J unless stated): E_psi, E_psi_min, E_in_diss (sigma Psi_c integrated),
    E_in_shaping / E_out_shaping (positive / negative part of the integrated shaping power P),
    E_released, E_spilled, E_deficit (legacy only), p_tank (W, mean P over the last interval),
    psi_c (W, sigma Psi_c at the last step), gamma (the floor's link-term scale of the last step,
    1 = unchanged), floor_steps, floor_unmet_steps, store_empty_steps, applied_changed_steps
    (steps whose command the runtime changed), int_sse / int_sl (J, integrated |p_sse| / |p_sl|).
    """

    def __init__(self, E_psi0: float, E_psi_max: float, inflow: bool, D_c: np.ndarray, ledger: str, floor: str,
                 p_d: np.ndarray, eps_dtheta: float, tau_held: np.ndarray) -> None:
        """Args: E_psi0, E_psi_max: J (0 <= E_psi0 <= E_psi_max); inflow: credit sigma Psi_c;
        D_c: (n,) Nms/rad; ledger: one of ``LEDGERS``; floor: one of ``FLOORS``; p_d: (n,) PSS
        bound (Nm; the floor's boosted PSS needs it finite); eps_dtheta: rad/s; tau_held: (n,)
        the held command: the law's command buffer (a row of its product block), which ``applied``
        overwrites with the command actually sent.
        Raises ValueError for an unknown ledger or floor, or E_psi0 outside [0, E_psi_max]."""
        if ledger not in LEDGERS:
            raise ValueError(f"umvic.tank_ledger: {ledger!r}; one of {list(LEDGERS)}")
        if floor not in FLOORS:
            raise ValueError(f"umvic.tank_floor: {floor!r}; one of {list(FLOORS)}")
        if not (0.0 <= E_psi0 <= E_psi_max):
            raise ValueError(f"umvic.E_psi0 = {E_psi0} must be in [0, E_psi_max = {E_psi_max}]")
        self.E_psi0 = float(E_psi0)
        self.E_psi_max = float(E_psi_max)
        self.inflow = bool(inflow) and ledger != "legacy"
        self.D_c = np.asarray(D_c, dtype=float)
        self.ledger = ledger
        self.held_command = ledger == "held_command"
        self.floor_on = floor == "gamma_pss" and ledger != "legacy"
        bounded = bool(np.all(np.isfinite(p_d)))
        self.pss_floor = PssDistribution("sign_l1", p_d, eps_dtheta) if self.floor_on and bounded else None
        self.tau_held = tau_held
        self._d = np.zeros_like(tau_held)
        self.delta_held = np.zeros_like(tau_held)  # sampled ledger: tau_k - tau_law(x_k)
        self.reset()

    def reset(self) -> None:
        """E_psi = E_psi0, every counter cleared, no interval open."""
        self.E_psi = self.E_psi_min = self.E_psi0
        self.E_in_diss = self.E_in_shaping = self.E_out_shaping = 0.0
        self.E_released = self.E_spilled = self.E_deficit = 0.0
        self.int_sse = self.int_sl = 0.0
        self.p_tank = self.psi_c = 0.0
        self.gamma = 1.0
        self.floor_steps = self.floor_unmet_steps = self.store_empty_steps = self.applied_changed_steps = 0
        self._rare = True  # a counter, E_released / E_spilled / E_deficit or gamma changed (``fill``)
        self._a = self._s = 0.0  # shaping power and credit at the start of the open interval
        self._open = False
        self._dt = 0.0  # length of the last interval (the floor's prediction horizon)
        self.tau_held[:] = 0.0
        self.delta_held[:] = 0.0

    # ------------------------------------------------------------ the step
    def close(self, dt: float, b: float, s_end: float, released: float, d_sse: float, d_sl: float, a_next: float,
              s_next: float) -> float:
        """End of the interval of length ``dt`` (s): E_psi += dt/2 (s_start + s_end) + dt/2 (a + b)
        (``b``: P at its end, ``s_end``: sigma Psi_c at its end), then + ``released``, then the
        spill above E_psi_max. ``d_sse``, ``d_sl``: the trapezoid means of p_sse and p_sl (W) for the
        delivered fraction. Nothing is integrated without an open interval or for dt <= 0.

        Returns the floor's ``need`` (W) for the coming interval with start power ``a_next`` and
        credit ``s_next``: the power the law must add to P so that the forward prediction
        E_psi + dt (s_next + a_next) stays >= 0 (<= 0: nothing to do; 0 before the first interval
        or with the floor off)."""
        E = self.E_psi
        if dt > 0.0 and self._open:
            h = 0.5 * dt
            d_diss = h * (self._s + s_end)
            d_sh = h * (self._a + b)
            self.p_tank = 0.5 * (self._a + b)
            self.E_in_diss += d_diss
            if d_sh >= 0.0:
                self.E_in_shaping += d_sh
            else:
                self.E_out_shaping -= d_sh
            self.int_sse += dt * abs(d_sse)
            self.int_sl += dt * abs(d_sl)
            E += d_diss + d_sh
            self._dt = dt
        if released:
            E += released
            self.E_released += released
            self._rare = True
        if E > self.E_psi_max:
            self.E_spilled += E - self.E_psi_max
            E = self.E_psi_max
            self._rare = True
        elif E < 0.0:
            self.store_empty_steps += 1
            self._rare = True
        if E < self.E_psi_min:
            self.E_psi_min = E
        self.E_psi = E
        if self.gamma != 1.0:
            self.gamma = 1.0
            self._rare = True
        hn = self._dt
        if not self.floor_on or hn <= 0.0:
            return 0.0
        return -(E / hn + s_next + a_next)

    def floor(self, need: float, a: float, c: float, tau: np.ndarray, tau_L: np.ndarray, dtheta_E: np.ndarray,
              p_sl: float, pss_tau: np.ndarray) -> float:
        """Change the law for this step (module docstring) and return the new start power a.

        Args: need: W (> 0); a: P at the start with the default command; c = th_E'^T tau_L (W);
        tau: the command (modified in place: - (1 - gamma) tau_L, and the boosted PSS instead of
        ``pss_tau``); tau_L: (n,) the link terms (Nm); dtheta_E: th_E' (rad/s); p_sl: the power the
        default tau_PSS delivers (W); pss_tau: the default tau_PSS (Nm, overwritten by the boosted
        one where that acts, so the record shows what was sent).
        """
        self.floor_steps += 1
        self._rare = True
        gamma = 1.0
        if -c > 0.0:  # gamma = 0 adds -c to P
            gamma = max(0.0, 1.0 - need / -c)
            add = (1.0 - gamma) * -c
            a += add
            need -= add
            tau -= (1.0 - gamma) * tau_L
        if need > NEED_TOL and self.pss_floor is not None:
            # the boosted PSS delivers p_sl - need (th_e' = -th_E': odd distribution)
            p2 = -self.pss_floor(dtheta_E, -(p_sl - need))
            if p_sl - p2 > 0.0:
                a += p_sl - p2
                need -= p_sl - p2
                tau -= pss_tau
                tau += self.pss_floor.tau
                pss_tau[:] = self.pss_floor.tau
        if need > NEED_TOL:
            self.floor_unmet_steps += 1
        self.gamma = gamma
        return a

    def open(self, s_now: float, a: float, tau_law_delta: np.ndarray | None = None) -> None:
        """Start of the interval: P = ``a`` and sigma Psi_c = ``s_now`` at its start; the command held
        over it is ``tau_held`` (the law writes its command there); ``tau_law_delta`` (sampled
        ledger): that command minus tau_law at this state."""
        self._a = a
        self._s = s_now
        self.psi_c = s_now
        self._open = True
        if tau_law_delta is not None:
            np.copyto(self.delta_held, tau_law_delta)

    def applied(self, tau: np.ndarray, dtheta_E: np.ndarray) -> None:
        """The command actually sent (after the runtime's scale, clamp and rate limit): the open
        interval's start power is corrected by th_E'(t_k)^T (tau - tau_held) and ``tau`` is held.
        The floor cannot act on what is changed after it, so a clamp may take E_psi below 0
        (counted in ``store_empty_steps`` at the next step)."""
        if not self._open or self.ledger == "legacy":
            return
        d = np.subtract(tau, self.tau_held, out=self._d)
        if d.any():
            self.applied_changed_steps += 1
            self._rare = True
            self._a += float(dtheta_E @ d)
            np.copyto(self.tau_held, tau)
            self.delta_held += d

    def log_released(self, released: float) -> None:
        """Log the energy of an abrupt gain decrease without crediting it (legacy store, motor_pd)."""
        self.E_released += released
        self._rare = True

    # ------------------------------------------------------------ legacy
    def legacy_store(self, dt: float, p_sse_prev: float, p_sse: float, p_sl_prev: float, p_held: float) -> None:
        """The pre-tank store over [t - dt, t] (trapezoid): the power asked for, p_sse, at both ends;
        the power the HELD tau_PSS delivered, at the start (``p_sl_prev``) and at the end
        (``p_held`` = th_e'(t)^T tau_PSS(t - dt)). Below 0: E_psi = 0, the shortfall in
        ``E_deficit``, the step counted; above E_psi_max: spilled."""
        d_sse = 0.5 * (p_sse_prev + p_sse)
        d_sl = 0.5 * (p_sl_prev + p_held)
        self.int_sse += dt * abs(d_sse)
        self.int_sl += dt * abs(d_sl)
        E = self.E_psi + dt * (d_sse - d_sl)
        if E < 0.0:
            self.E_deficit -= E
            self.store_empty_steps += 1
            E = 0.0
            self._rare = True
        elif E > self.E_psi_max:
            self.E_spilled += E - self.E_psi_max
            E = self.E_psi_max
            self._rare = True
        self.E_psi = E
        if E < self.E_psi_min:
            self.E_psi_min = E

    # ------------------------------------------------------------ record
    def fill(self, r: dict) -> float:
        """Write the tank's signals into the law's record ``r`` (keys as the attributes, and
        ``pss_delivered_frac``); the counters and the rarely changing energies only when one
        changed. Returns E_psi."""
        E = r["E_psi"] = self.E_psi
        r["E_psi_min"] = self.E_psi_min
        r["E_in_diss"] = self.E_in_diss
        r["E_in_shaping"] = self.E_in_shaping
        r["E_out_shaping"] = self.E_out_shaping
        r["p_tank"] = self.p_tank
        r["psi_c"] = self.psi_c
        r["pss_delivered_frac"] = self.delivered_fraction()
        if self._rare:
            self._rare = False
            r["E_released"] = self.E_released
            r["E_spilled"] = self.E_spilled
            r["E_deficit"] = self.E_deficit
            r["gamma"] = self.gamma
            r["floor_steps"] = self.floor_steps
            r["floor_unmet_steps"] = self.floor_unmet_steps
            r["store_empty_steps"] = self.store_empty_steps
            r["applied_changed_steps"] = self.applied_changed_steps
        return E

    def delivered_fraction(self) -> float:
        """int |p_sl| dt / int |p_sse| dt since reset (1 before any shaping power was asked for)."""
        return self.int_sl / self.int_sse if self.int_sse > 0.0 else 1.0

    def psi(self, v2: float, started: bool) -> float:
        """psi = sqrt(2 E_psi / |q_FT'|^2) of eq. (41) (``v2`` = |q'|^2 + |th_e'|^2), for comparison
        with the paper's Fig. 15; E_psi < 0 counts as 0."""
        if not started:
            return 0.0
        E = max(self.E_psi, 0.0)
        return math.sqrt(2.0 * E / v2) if v2 > 0.0 else (0.0 if E == 0.0 else math.inf)
