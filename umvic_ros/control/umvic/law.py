"""The UMVIC control law (paper sections IV-V): ``umvic``, ``motor_pd``, ``umvic_full_model``.

Notation: ``../shared/design/umvic-control-law.md``. Per step, with th_E = th_d - th,
q_E = q_d - q, q_ES = a_vs q_d - q, th_e' = -th_E':

    tau_m = K_PM th_E + K_DM th_E' + K_PJ q_ES + a_v1 K_DJ q_E' + tau_MD + a_v0 tau_C0 + tau_PSS   (5)
    tau_MD = J th_d'' + D (th_d' - q_d') + K (th_d - q_d)                                           (8)
    p_ss  = q'^T (g(q) - D th' - K (th - q))                                                        (17)
            + th_E'^T (K th_E + K_PJ q_ES + (K_DJ - D) q_E' - K q_E) - q_ES'^T K_PJ q_ES
    p_sse = p_ss - 0.5 th_E^T K_PM' th_E - 0.5 q_ES^T K_PJ' q_ES                                   (38)
    tau_PSS: p_sse distributed over the joints (``pss.py``), |tau_PSS_i| <= p_d_i, power p_sl

With the unbounded PSS and a_v1 = 1 the closed loop of plant (1)-(2) obeys

    V' = -q'^T D q' - th_e'^T (D + K_DM) th_e' + q'^T tau_e,
    V  = 0.5 q'^T M q' + 0.5 th_e'^T J th_e' + 0.5 th_E^T K_PM th_E + 0.5 q_ES^T K_PJ q_ES     (13)

The law uses only J, D, K and g; M enters V, evaluated for the record only (``log_energy``).

Saturation prevention (V.D, eqs. 41-42) as an energy tank E_psi (``tank.py``: the tank's rules,
its discrete ledger and the floor): filled by the power the law's damping dissipates and by the
energy of abrupt gain decreases, it pays the shortfall p_sse - p_sl of the bounded PSS, so that
(V + E_psi)' <= q'^T tau_e; when it would go below 0 the law scales its link terms and boosts the
PSS for that step (counted: ``floor_steps``). ``applied(tau)`` tells the tank the command actually
sent. ``umvic.tank_ledger: legacy`` is the pre-tank store (bit-identical; test/test_umvic_fast.py).

``motor_pd``: the same class with link terms and PSS off, tau_m = tau_MD + K_PM th_E + K_DM th_E'.
``umvic_full_model``: the ``full_model`` conversion (``reference.FullModelConversion``).

Arrays are (n,) float64 in the model's joint order; rad, rad/s, Nm, J, W.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np
import pinocchio as pin

from umvic_ros.control.gains.gainset import GAIN_NAMES, GainSet
from umvic_ros.control.gains.validation import validate_gains
from umvic_ros.control.interface import ControlOutput, Controller, MeasuredState, Reference
from umvic_ros.control.umvic.pss import PssDistribution
from umvic_ros.control.umvic.reference import CONVERSIONS, ConversionError, FullModelConversion, SimplifiedConversion
from umvic_ros.control.umvic.switching import SwitchingConversion
from umvic_ros.control.umvic.tank import EnergyTank
from umvic_ros.model.springs import CubicSpring, LinearSpring

#: why ``umvic.a_vs: appendix_b`` is refused (docs/decisions/a_vs-appendix-b.md has the measurement)
A_VS_REFUSED = ("umvic.a_vs: 'appendix_b' is refused: when a_vs drops to 0 the link term K_PJ q_ES becomes "
                "-K_PJ q, a pull towards the joint zero instead of q_d; use a_vs: one")
#: tests only: let the loader accept a_vs = appendix_b, to measure the hazard above
ALLOW_A_VS_DROP = False

# rows of UmvicController._B: X = [th, th', q, q'] 0-3, E = [th_E, th_E', q_ES, q_E'] 4-7,
# P = [C_E * E; K * E; C_X * X] 8-19 (row 19 = D_c q'), R = W P 20-22, w = g - R_2 23, tau_PSS 24,
# K' * E 25-28, tau (the law's torque, then the command) 29, the held command 30, D_c th_E' 31
_B_W, _B_TAU_PSS, _B_TAU, _B_HELD, _B_DC, _B_ROWS = 23, 24, 29, 30, 31, 32
#: the entries of F = [X; E] B^T the step uses (flat index row * _B_ROWS + column), in the order
#: q'.w, th_E'.R_1, q_E'.(K_PJ q_ES), th_E.(K_PM' th_E), q_ES.(K_PJ' q_ES), th_E'.tau_PSS(held),
#: th_E'.(J th_E'), th_E.(K_PM th_E), q_ES.(K_PJ q_ES), q'.q', th_E'.th_E'; the tank's:
#: th_E'.tau_law, th_E'.tau(held), q'.(D_c q'), th_E'.(D_c th_E'), th_E'.(K_DM th_E'),
#: th_E'.(K_PJ q_ES), th_E'.(K_DJ q_E')
_F_INDEX = tuple(r * _B_ROWS + c for r, c in (
    (3, _B_W), (5, 21), (7, 14), (4, 25), (6, 27), (5, _B_TAU_PSS), (5, 9), (4, 12), (6, 14), (3, 3), (5, 5),
    (5, _B_TAU), (5, _B_HELD), (3, 19), (5, _B_DC), (5, 13), (5, 14), (5, 15)))


@dataclass(frozen=True)
class UmvicOptions:
    """The validated ``umvic`` section (arrays in model order; built by ``umvic_ros.params``).

    conversion: one of ``reference.CONVERSIONS``; pss_distribution: one of ``pss.DISTRIBUTIONS``;
    p_d: (n,) PSS bound per joint (Nm, > 0); E_psi0, E_psi_max: J; eps_dtheta, pss_reg, eps_switch:
    rad/s; log_energy: evaluate V (13) for the record; a_vs: "one" | "appendix_b";
    filter_cutoff_hz: Hz; spring: ``LinearSpring`` or ``CubicSpring``; the tank (``tank.py``):
    tank_inflow (credit sigma Psi_c), tank_D_c_fraction (D_c = fraction x the model's D, [0, 1]),
    tank_floor (one of ``tank.FLOORS``), tank_ledger (one of ``tank.LEDGERS``).
    """

    conversion: str
    pss_distribution: str
    p_d: np.ndarray
    E_psi0: float
    E_psi_max: float
    eps_dtheta: float
    pss_reg: float
    log_energy: bool
    a_vs: str
    eps_switch: float
    filter_cutoff_hz: float
    spring: LinearSpring | CubicSpring
    tank_inflow: bool = True
    tank_D_c_fraction: float = 1.0
    tank_floor: str = "gamma_pss"
    tank_ledger: str = "held_command"


def make_conversion(name: str, model, options: UmvicOptions):
    """The link-to-motor conversion ``name`` (``reference.CONVERSIONS``) with the options' spring
    and switching settings. Raises ``ConversionError`` for an unknown name or an unsupported spring."""
    spring = options.spring
    if name == "simplified":
        return SimplifiedConversion(model, spring)
    if name == "full_model":
        return FullModelConversion(model, spring)
    if name in ("switching", "linear_c0"):
        return SwitchingConversion(model, spring, name, options.a_vs, options.eps_switch, options.filter_cutoff_hz)
    raise ConversionError(f"umvic.conversion: {name!r} is not available; one of {CONVERSIONS}")


class UmvicController(Controller):
    """UMVIC (eq. 5 with 8, 16-18, 38 and the E_psi store); see the module docstring.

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

    def __init__(self, model, options: UmvicOptions, gains, *, link_terms: bool | None = None,
                 pss: bool | None = None, conversion: str | None = None) -> None:
        """Args:
            model: ``ArmModel`` (J, D, K, g; M for the record's V).
            options: the ``umvic`` section (``UmvicOptions``).
            gains: a ``GainSchedule`` (or an object with its ``reset/update/set_targets`` interface).
            link_terms, pss: override the class's K_PJ/K_DJ terms and PSS (``motor_pd`` has neither).
            conversion: override ``options.conversion``.
        Raises:
            ConversionError: the conversion does not support the options' spring.
        """
        self.model = model
        n = self.n = model.n
        opt = options
        self.link_terms = self._link_terms if link_terms is None else bool(link_terms)
        self.use_pss = (self._pss if pss is None else bool(pss)) and self.link_terms
        conv = conversion or self._conversion or opt.conversion
        self.options = opt
        self.spring = opt.spring
        self.conversion = make_conversion(conv, model, opt)
        self.conversion_name = conv
        self.gains = gains
        self._rates_always = not hasattr(self.gains, "ramping")
        # one (29, n) block B (views below): X, E, P, R, w = g - R2, tau_PSS, K' * E. The scalar
        # products of p_ss (17), (38), the held power and V (13) are entries of F = B[0:8] B^T
        B = self._B = np.zeros((_B_ROWS, n))
        self.pss = PssDistribution(opt.pss_distribution, opt.p_d, opt.eps_dtheta, opt.pss_reg, out=B[_B_TAU_PSS])
        self.log_energy = opt.log_energy
        sea = model.sea
        self.J = np.asarray(sea.J, float)
        self.D = np.asarray(sea.D, float)
        self.K0 = np.asarray(sea.K, float)
        self.tank = EnergyTank(opt.E_psi0, opt.E_psi_max, opt.tank_inflow, opt.tank_D_c_fraction * self.D,
                               opt.tank_ledger, opt.tank_floor, opt.p_d, opt.eps_dtheta, B[_B_HELD])
        self._legacy = opt.tank_ledger == "legacy"
        self._held_ledger = opt.tank_ledger == "held_command"
        self._inflow = self.tank.inflow
        self._tank_on = 1.0 if (self.use_pss and not self._legacy) else 0.0
        self._sched = hasattr(self.gains, "suspended_updates")  # GainSchedule: suspension toggles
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
        # P = [C_E * E; K * E; C_X * X]; C_E = [K, J, -K, -D], C_X = [K, D, -K, D_c] (J th_E' for V,
        # D_c q' for the tank's Psi_c only: not in R)
        self._P = B[8:20]
        self._CE = np.array([self.K0, self.J, -self.K0, -self.D])
        self._CX = np.array([self.K0, self.D, -self.K0, self.tank.D_c])
        self.Kt = self._CE[0]  # K(t) (secant at the measured deflection; constant if linear)
        lt = 1.0 if self.link_terms else 0.0
        self._Wm = np.zeros((3, 12))
        self._Wm[0, 4:8] = [1.0, 1.0, lt, lt]  # K_PM th_E + K_DM th_E' + K_PJ q_ES + a_v1 K_DJ q_E'
        self._Wm[1, 0:4] = [1.0, 0.0, 1.0, 1.0]  # K th_E - K q_E - D q_E' ...
        self._Wm[1, 6:8] = 1.0  # ... + K_PJ q_ES + K_DJ q_E'
        self._Wm[2, 8:11] = 1.0  # K (th - q) + D th'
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
        # the law's torque (eq. 5 without tau_PSS) and the command: with the PSS the command is the
        # held-command row, which holds the last command until the step writes the new one
        self._tau_law = B[_B_TAU]
        self.tau = B[_B_HELD] if self.use_pss else self._tau_law
        self._Dc_dthE = B[_B_DC]
        self._tau_L = np.zeros(n)
        self._delta = np.zeros(n)
        self._K_prev = np.zeros((4, n))
        self._dK = np.zeros((4, n))
        self._dK_prev = np.zeros((4, n))
        self._sus_prev = np.zeros((4, n), dtype=bool)
        self.tau_md = np.zeros(n)
        self._w = np.zeros(n)
        self._ones_n = np.ones(n)
        self._Jd = np.zeros(n)
        self.record: dict = {}
        self._rec_gains = self._rec_rates = None
        self.reset_state()
        self._init_record()
        self._out = ControlOutput(self.tau, self.record)

    @classmethod
    def from_config(cls, model, cfg) -> "UmvicController":
        """Build from a loaded parameter set (``cfg.umvic``: ``UmvicOptions``, ``cfg.gains``: ``GainsConfig``)."""
        return cls(model, cfg.umvic, cfg.gains.make_schedule(model.joint_names))

    # ------------------------------------------------------------------ setup
    def reset_state(self) -> None:
        """The tank at E_psi0 with every ledger counter cleared; the conversion and the PSS reset."""
        self.tank.reset()
        self.n_steps = 0
        self._p_sse = 0.0
        self._p_sl = 0.0
        self._V_pot = 0.0
        self._t_prev: float | None = None
        self._targets_set = True  # a gain decrease may come at the next update (reset, set_gain_targets)
        self._su_prev = getattr(self.gains, "suspended_updates", 0)
        self._held_prev = False
        self._sus_prev.fill(False)  # the held-ramp ledger's suspension and rates of the last interval
        self._dK_prev.fill(0.0)
        self.conversion.reset()
        self.pss.reset()

    def reset(self, t: float, state: MeasuredState) -> None:
        """Restart at t (s): E_psi = E_psi0, counters cleared, gains ramp in (GainSchedule.reset).
        Raises ValueError for state arrays that are not (n,)."""
        self._check_state(state)
        self.reset_state()
        self.gains.reset(t)
        self._su_prev = getattr(self.gains, "suspended_updates", 0)
        self._t_prev = float(t)

    def set_gain_targets(self, targets: Mapping[str, np.ndarray], t: float | None = None) -> None:
        """New gain targets, e.g. ``{"K_PJ": (n,) Nm/rad}`` (model order), at time t (s):
        decreases apply at the next step, increases ramp (GainSchedule); the resulting set is
        validated first (as a contact set: K_PJ = 0 allowed).

        Raises:
            KeyError: a name not in ``GAIN_NAMES``.
            GainError: the resulting set is unsafe for this conversion (``validate_gains``).
        """
        self._targets_set = True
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
        ``step(t, ..., ref)`` (off the critical path); ``step`` reuses them only for the same t
        and an equal reference."""
        self.conversion.evaluate(t, ref)

    # ------------------------------------------------------------------- step
    def _check_state(self, s: MeasuredState) -> None:
        for key in ("q", "dq", "theta", "dtheta"):
            a = getattr(s, key)
            if getattr(a, "shape", None) != self._shape:
                raise ValueError(f"{self.name}: state.{key} has shape {np.shape(a)}, expected ({self.n},)")

    def _bad_input(self, t, state, ref) -> ValueError:
        msgs = []
        for what, obj, keys in (("state", state, ("q", "dq", "theta", "dtheta")),
                                 ("ref", ref, ("q", "dq", "ddq", "d3q", "d4q"))):
            for k in keys:
                a = np.asarray(getattr(obj, k))
                bad = np.flatnonzero(~np.isfinite(a))
                if bad.size:
                    msgs.append(f"{what}.{k} of {[self.model.joint_names[i] for i in bad]} = {a[bad].tolist()}")
        if not math.isfinite(t):
            msgs.append(f"t = {t}")
        return ValueError(f"{self.name}: non-finite torque at t = {t}: " + ("; ".join(msgs) or "internal overflow"))

    def step(self, t: float, state: MeasuredState, ref: Reference) -> ControlOutput:
        """One step of eq. (5) at time t (s); returns the unclamped tau_m and the record (persistent
        buffers, overwritten by the next call). Raises ValueError naming the non-finite inputs
        when the torque is not finite."""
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
        targets_set = self._targets_set
        if targets_set:  # the gains that held over the last interval, for the tank's end value
            np.copyto(self._K_prev, self.gains.gains.array)
        Kg, dKg, released = self.gains.update(t, th_E, dth_E, q_ES)
        dt = t - self._t_prev if self._t_prev is not None else 0.0
        self._t_prev = t
        if released and (self._legacy or not self.use_pss):  # logged only; the tank credits it (_tank_step)
            self.tank.log_released(released)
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
        tau = np.add(self._R0, tau_md, out=self._tau_law)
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
            if self._inflow:
                np.multiply(self.tank.D_c, dth_E, out=self._Dc_dthE)
            np.dot(self._XE, self._F_B_T, out=self._F)
            (dq_w, dthE_R1, dqE_P6, thE_dK_thE, qES_dK_qES, dthE_tau,
             dthE_J_dthE, thE_KPM_thE, qES_KPJ_qES, dq_dq, dthE_dthE, *tank_F) = self._F_flat[self._Fi].tolist()
            if self.log_energy:
                self._V_pot = 0.5 * thE_KPM_thE + self._half_lt * qES_KPJ_qES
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
            pss = self.pss
            # every distribution is odd: tau_PSS(th_e', p) = tau_PSS(-th_E', p) = tau_PSS(th_E', -p)
            p_sl = -pss(dth_E, -p_sse)
            if self._legacy:  # th_e' = -th_E': the power the held tau_PSS of the last interval delivers at its end
                np.add(tau, pss.tau, out=self.tau)
                if dt > 0.0:
                    self.tank.legacy_store(dt, self._p_sse, p_sse, self._p_sl, -dthE_tau)
            else:
                p_sl = self._tank_step(dt, tau, p_sse, p_sl, released, Kg, dKg, ramp, targets_set, tank_F)
            tau = self.tau
        self._targets_set = False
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

    def _tank_step(self, dt, tau_law, p_sse, p_sl, released, Kg, dKg, ramp, targets_set, tank_F) -> float:
        """The tank's part of the step (``tank.py``; ledgers held_command and sampled): close the last
        interval with the power of the command held over it, decide the floor, write the command
        tau_law + tau_PSS (+ the floor's change) into ``self.tau``, which the tank holds.
        ``tank_F``: the tank's entries of F (``_F_INDEX``). Returns the power the PSS actually
        delivers (the floor's boosted form where it acted)."""
        dthE_law, dthE_held, dq_Dc_dq, dthE_Dc_dthE, dthE_KDM_dthE, dthE_KPJ_qES, dthE_KDJ_dqE = tank_F
        tank, pss = self.tank, self.pss
        dth_E = self.dtheta_E
        s_now = dq_Dc_dq + dthE_Dc_dthE + dthE_KDM_dthE if self._inflow else 0.0
        # end of the last interval: P with the command held over it (held_command) or the held
        # shaping torque (sampled), with the gains and rates that held over it
        b = p_sse + (dthE_held - dthE_law if self._held_ledger else float(dth_E @ tank.delta_held))
        s_end = s_now
        if self._sched and (ramp or self._held_prev):
            b += self._held_rates_correction(dKg)
        if targets_set:  # an abrupt decrease at this step: P and Psi_c of the old gains (closed form)
            dK = np.subtract(self._K_prev, Kg.array, out=self._dK)
            np.maximum(dK, 0.0, out=dK)
            if dK.any():
                th_E, q_ES, dq_E = self.theta_E, self.q_ES, self.dq_E
                kdm = float(dth_E @ (dK[1] * dth_E))
                b -= float(dq_E @ (dK[2] * q_ES)) + float(dth_E @ (dK[0] * th_E)) + kdm
                if self._inflow:
                    s_end += kdm
        # start of the next interval: the default command, then the floor if the tank needs it
        a = p_sse - p_sl
        need = tank.close(dt, b, s_end, released, 0.5 * (self._p_sse + p_sse), 0.5 * (self._p_sl + p_sl), a, s_now)
        tau = np.add(tau_law, pss.tau, out=self.tau)  # the held-command row: the last command is read (F)
        delta = None
        if need > 0.0:
            a_v1 = self._Wm[0, 7]
            tL = np.multiply(a_v1, self._P_KE[3], out=self._tau_L)
            tL += self._P6  # K_PJ q_ES + a_v1 K_DJ q_E'
            c = dthE_KPJ_qES + a_v1 * dthE_KDJ_dqE
            a = tank.floor(need, a, c, tau, tL, dth_E, p_sl, pss.tau)
            p_sl = -float(dth_E @ pss.tau)
            if not self._held_ledger:
                delta = np.subtract(pss.tau, (1.0 - tank.gamma) * tL, out=self._delta)
        elif not self._held_ledger:
            delta = pss.tau
        tank.open(s_now, a, delta)
        return p_sl

    def _held_rates_correction(self, dKg) -> float:
        """p_sse at the end of the last interval with the eq. (38) rates that held over it, minus
        the one computed with the rates for the next interval (W). They differ only where the V.C
        suspension toggled: a ramp held over the interval had K' = 0; one that ran and is held from
        now is taken at its rate at the start of the interval (its end rate is not exposed)."""
        g = self.gains
        su = g.suspended_updates
        held_now = su != self._su_prev
        corr = 0.0
        sus_now = g.suspended
        # no toggle (the same entries held as over the last interval, whose K' is 0 on both sides):
        # dKn - dKe is 0 everywhere, and so is the correction
        if (held_now or self._held_prev) and sus_now.tobytes() != self._sus_prev.tobytes():
            dKn = dKg.array
            dKe = np.where(self._sus_prev, 0.0, np.where(sus_now, self._dK_prev, dKn))
            dd = dKn - dKe
            th_E, q_ES = self.theta_E, self.q_ES
            corr = 0.5 * (float(th_E @ (dd[0] * th_E)) + float(q_ES @ (dd[2] * q_ES)))
            np.copyto(self._sus_prev, sus_now)
        np.copyto(self._dK_prev, dKg.array)
        self._su_prev = su
        self._held_prev = held_now
        return corr

    def applied(self, tau: np.ndarray) -> None:
        """The command actually sent for the last step (model order, Nm), after the runtime's scale,
        clamp and rate limit (runtime/loop.py): the tank charges the power of THIS torque over the
        coming interval (``EnergyTank.applied``). Without the call the law's own output is assumed.
        A no-op without the tank (``motor_pd``, ``tank_ledger: legacy``)."""
        if self._tank_on:
            self.tank.applied(tau, self.dtheta_E)

    # ----------------------------------------------------------------- record
    def _init_record(self) -> None:
        conv = self.conversion
        r = self.record
        r["tank_on"] = self._tank_on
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
        tk = self.tank
        E = tk.fill(r)
        r["n_pss_clamp_steps"] = self.pss.n_clamp_calls
        r["pss_clamped"] = self.pss.clamped_last
        conv = self.conversion
        if conv.state_dependent:
            r["a_v0"], r["a_v1"], r["a_vs"], r["a_a1"] = conv.a_v0, conv.a_v1, conv.a_vs, conv.a_a1
            r["n_a_v0"], r["n_a_vs0"], r["a_vc"], r["n_a_vc0"] = conv.n_a_v0, conv.n_a_vs0, conv.a_vc, conv.n_a_vc0
        if self.log_energy:
            r["V"] = V
            r["V_pot"] = self._V_pot
            r["V_plus_E_psi"] = V + E
            r["psi"] = tk.psi(v2, self.n_steps > 0)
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


class Umvic(UmvicController):
    """UMVIC with the ``umvic`` section's conversion (default ``simplified``)."""

    name = "umvic"


class MotorPD(UmvicController):
    """UMVIC's tau_MD feed-forward with motor PD only (K_PM th_E + K_DM th_E'): no link terms,
    no PSS. The ablation of the non-collocated terms and their power shaping."""

    name = "motor_pd"
    _link_terms = False
    _pss = False


class UmvicFullModel(UmvicController):
    """UMVIC with the full-model link-to-motor conversion (``FullModelConversion``), identical
    gains: the paper's Fig. 7 comparator."""

    name = "umvic_full_model"
    _conversion = "full_model"
