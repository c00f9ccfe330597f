"""ESP tracking control (Elastic Structure Preserving; Keppler, Lakatos, Ott, Albu-Schaeffer,
IEEE T-RO 34(2), 2018), linear springs, D = 0 design model: ``"esp"`` in ``factory.CONTROLLERS``.

This is the STAND-IN for the paper's comparator [20] (Spyrakos-Papastavridis et al., RA-L 2022,
"link-jerk feedback", whose equations could not be retrieved): a full-model, energy-based
tracking law that needs M, C, g and the link acceleration and jerk. It is not a reproduction
of [20]. Derivation and checks: ../shared/design/baseline-controllers.md sec. 4 (baseline B).

Target closed loop (q~ = q - q_d, eta the new motor coordinates, tau_e = 0):

    M(q) q~'' + C(q, q') q~' + D_q q~' + K (q~ - eta) = 0
    J eta'' + K (eta - q~) + K_P eta + K_D eta'       = 0

obtained with (note sec. 4)

    n_E   = g(q) - D_q (q' - q_d') + M(q) q_d'' + C(q, q') q_d'
    eta   = th  - q_d  - K^-1 n_E,      eta' = th' - q_d' - K^-1 n_E'
    tau_m = n_E + J (q_d'' + K^-1 n_E'') - K_P eta - K_D eta'

and the storage function (recorded as ``V``)

    V = 1/2 q~'^T M q~' + 1/2 eta'^T J eta' + 1/2 (eta - q~)^T K (eta - q~) + 1/2 eta^T K_P eta
    V' = -q~'^T D_q q~' - eta'^T K_D eta' + 1/2 eta^T K_P' eta       (last term: gain ramp only)

n_E' needs the link acceleration q'' and n_E'' the link jerk q''' and q_d up to q_d''''. They are
computed with ``umvic_ros.model.derivatives.RigidBodyRates`` (7-point Taylor-polynomial stencil,
~1e-11 / 1e-10 relative for the first / second time derivative of n_E):

* ``accel_source: model`` (default): q'' = M^-1 [K (th - q) + D (th' - q') - C q' - g] (the D term
  with ``accel_damping: true``, default) and q''' from the D = 0 design model
  M q''' = K (th' - q') - beta_1; with ``jerk_damping: true`` the plant's D (th'' - q'') is added
  with th'' from the PREVIOUS motor command (one-step delay; the D > 0 plant's jerk depends on
  the current input, note sec. 2). Both assume tau_e = 0: in contact they are biased by M^-1 tau_e.
* ``accel_source: filtered``: q'' and q''' by two cascaded Tustin dirty derivatives of the
  measured link velocity q' (i.e. the 2nd and 3rd filtered derivatives of the link position),
  cutoff ``filter_cutoff_hz``; initialised at ``reset`` from the model-based values.

Bring-up (``reset``): the law starts from the measured state; K_P, K_D and D_q ramp from
``ramp_from`` x their nominal value to the nominal value over ``ramp_time`` s along the quintic
smoothstep s(x) = 10x^3 - 15x^4 + 6x^5 (C^2, so D_q'' stays finite in n_E''), with D_q' and D_q''
entering n_E', n_E'' exactly. Started at a static equilibrium with a reference that starts there
at rest (the trajectory module's contract), eta = q~ = 0 and the law's first command is g(q):
bumpless. ``ramp_time: 0`` applies nominal gains at once.

Parameters: the ``esp`` section (``EspConfig``, validated and reordered to the model's joints by
``umvic_ros.params``; defaults: the frozen free-motion tuning of
``config/controllers/esp.yaml``, how it was tuned: docs/decisions/esp-tuning.md). ``ramp_time``
and ``ramp_from`` fall back to ``gains.ramp_time`` and ``gains.initial_scale`` when those are
given and the ``esp`` ones are not. Unknown keys, wrong lengths, non-finite or out-of-range
values raise ``ConfigError`` (a ValueError) naming ``esp.<key>`` (and the joint).

Contact trigger (every controller gets the same trigger and safety layer). ESP has no
K_PM / K_PJ; its link-side stiffness analogue is K_P (the eta loop's stiffness, which with the
spring sets the link error mode's stiffness K K_P / (K + K_P)). ``set_gain_targets`` takes the
trigger's UMVIC gain request ({"K_PM", "K_PJ", ...: (n,)}, a gain left out at its nominal) and
scales K_P of each joint by the factor the request asks of UMVIC's static link stiffness
k = K (K_PM + K_PJ) / (K + K_PM) (``gains.validation.link_stiffness``):
K_P,i <- c_i K_P,i with c_i = k_i(request) / k_i(nominal ``gains``); so the trigger's contact
set lowers ESP's stiffness by the factor it lowers UMVIC's hold stiffness, and its restore
gives back exactly the frozen K_P. Decreases apply at once, increases ramp over ``ramp_time``
along the same quintic (their K_P' enters the recorded ``P_ramp`` term of V'); K_D and D_q are
not changed (K_DM, K_DJ requests have no ESP analogue and are ignored). Other gain names raise
``KeyError``; a K_PM / K_PJ request without the nominal ``gains`` in the parameters raises
``ValueError``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np
import pinocchio as pin

from umvic_ros.control.gains.gainset import GAIN_NAMES, GainSet
from umvic_ros.control.gains.validation import link_stiffness
from umvic_ros.control.interface import ControlOutput, Controller, MeasuredState, Reference
from umvic_ros.model.derivatives import FastRigidBodyRates, TustinDifferentiator

def _smoothstep(x: float) -> tuple[float, float, float]:
    """Quintic smoothstep and its first two derivatives w.r.t. x (clamped to [0, 1])."""
    if x <= 0.0:
        return 0.0, 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0, 0.0
    x2 = x * x
    return x2 * x * (10.0 - 15.0 * x + 6.0 * x2), 30.0 * x2 * (1.0 - x) ** 2, 60.0 * x - 180.0 * x2 + 120.0 * x2 * x


@dataclass(frozen=True)
class EspConfig:
    """The validated ``esp`` section (per-joint arrays in model order, built by ``umvic_ros.params``).

    K_P, K_D, D_q: (n,) > 0 (Nm/rad, Nms/rad, Nms/rad); ramp_time: s (>= 0); ramp_from: [0, 1];
    accel_source: "model" | "filtered"; accel_damping, jerk_damping: bool; filter_cutoff_hz: Hz (> 0).
    """

    K_P: np.ndarray
    K_D: np.ndarray
    D_q: np.ndarray
    ramp_time: float
    ramp_from: float
    accel_source: str
    accel_damping: bool
    jerk_damping: bool
    filter_cutoff_hz: float


def _check(what: str, arrays, keys, n: int, names) -> list:
    """Arrays as float (n,), or ValueError naming the field and the non-finite joints."""
    out = [np.asarray(x, dtype=float) for x in arrays]
    for k, x in zip(keys, out):
        if x.shape != (n,):
            raise ValueError(f"{what}.{k}: shape {x.shape}, expected ({n},)")
    # a finite sum proves all finite (cheap, Python floats); otherwise the exact test per array
    if not math.isfinite(sum(sum(x.tolist()) for x in out)):
        for k, x in zip(keys, out):
            if not np.isfinite(x).all():
                bad = [names[i] for i in np.flatnonzero(~np.isfinite(x))]
                raise ValueError(f"{what}.{k}: non-finite value for joints {bad}")
    return out


_STATE_KEYS = ("q", "dq", "theta", "dtheta")
_REF_KEYS = ("q", "dq", "ddq", "d3q", "d4q")


class EspController(Controller):
    """ESP tracking (module docstring). ``step`` returns the unclamped tau_m and a record of
    n_E, n_E', n_E'', eta, eta', the q'' and q''' estimates, V and its balance terms, gains."""

    name = "esp"

    def __init__(self, model, cfg: EspConfig, nominal: GainSet | None = None) -> None:
        """Args:
            model: ``ArmModel`` (M, C, g and the SEA parameters).
            cfg: the ``esp`` section.
            nominal: the nominal UMVIC ``gains`` (model order; K_PM > 0), against whose static
                link stiffness the trigger's requests are turned into factors on K_P; None:
                K_PM / K_PJ requests raise ValueError.
        """
        self.model = model
        self.n = model.n
        self.cfg = cfg
        self.rb = FastRigidBodyRates(model)  # = RigidBodyRates, preallocated
        self.K = np.asarray(model.sea.K, dtype=float)
        self.J = np.asarray(model.sea.J, dtype=float)
        self.Kinv = 1.0 / self.K
        f = self.cfg.filter_cutoff_hz
        self._f_acc = TustinDifferentiator.from_cutoff(self.n, f)
        self._f_jerk = TustinDifferentiator.from_cutoff(self.n, f)
        self._t0 = None
        self._t_prev = None
        self._tau_prev = None
        self._pm, self._pd = model.model, model.model.createData()
        self._nominal = None  # (1, K_P, K_D, D_q, 0, 0, 0) after the ramp (read-only arrays)
        self._gains_nominal = None if nominal is None else GainSet(nominal.array)
        self._contact_reset()

    @classmethod
    def from_config(cls, model, cfg) -> "EspController":
        """Build from a loaded parameter set (``cfg.esp``: ``EspConfig``; ``cfg.gains`` as the
        trigger's nominal when the gains section is present)."""
        gains = getattr(cfg, "gains", None)
        return cls(model, cfg.esp, None if gains is None else gains.targets)

    # ------------------------------------------------------- contact trigger
    def _contact_reset(self) -> None:
        one = np.ones(self.n)
        self._c_from, self._c_to, self._c_t0 = one.copy(), one.copy(), np.full(self.n, -np.inf)
        self._contact_idle = True

    def contact_scale(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(c, c') (n,) at time t (s): the factor on K_P asked by the trigger and its rate (1/s)
        along the ramp of an increase (module docstring). Fresh arrays."""
        T = self.cfg.ramp_time
        c, dc = self._c_to.copy(), np.zeros(self.n)
        for i in np.flatnonzero(self._c_from != self._c_to):
            if T <= 0.0 or t >= self._c_t0[i] + T:
                continue
            sv, ds, _ = _smoothstep((t - self._c_t0[i]) / T)
            c[i] = self._c_from[i] + (self._c_to[i] - self._c_from[i]) * sv
            dc[i] = (self._c_to[i] - self._c_from[i]) * ds / T
        if np.all(self._c_to == 1.0) and np.all(c == 1.0):  # restored: back to the nominal fast path
            self._contact_reset()
        return c, dc

    def set_gain_targets(self, targets: Mapping[str, np.ndarray], t: float | None = None) -> None:
        """The trigger's UMVIC gain request ``{name: (n,), model order}`` at time t (s; default
        the last step's) as a factor on K_P, k(request) / k(nominal) with k the static link
        stiffness (module docstring): decreases at once, increases ramp.

        Raises:
            KeyError: a name not in ``GAIN_NAMES``.
            ValueError: a K_PM / K_PJ request without the nominal ``gains``, or one that is not
                n finite values (K_PM > 0, K_PJ >= 0).
        """
        unknown = sorted(set(targets) - set(GAIN_NAMES))
        if unknown:
            raise KeyError(f"esp has no adjustable gains {unknown} (the trigger's {list(GAIN_NAMES)} map to K_P)")
        if "K_PJ" not in targets and "K_PM" not in targets:
            return  # K_DM / K_DJ have no ESP analogue
        nom = self._gains_nominal
        if nom is None:
            raise ValueError("esp: a K_PM / K_PJ request needs the nominal gains in the parameters")
        req = nom.copy()
        for name, lo in (("K_PM", 0.0), ("K_PJ", 0.0)):
            if name not in targets:
                continue
            k = np.asarray(targets[name], dtype=float).reshape(-1)
            if k.shape != (self.n,) or not np.all(np.isfinite(k)) or np.any(k < lo) or (name == "K_PM" and np.any(k == 0)):
                raise ValueError(f"esp: {name} request {k.tolist()} must be {self.n} finite values "
                                 f"{'> 0' if name == 'K_PM' else '>= 0'}")
            getattr(req, name)[:] = k
        tt = float(t) if t is not None else (self._t_prev if self._t_prev is not None else 0.0)
        want = link_stiffness(req, self.K) / link_stiffness(nom, self.K)
        c, _ = self.contact_scale(tt)
        for i in range(self.n):
            if want[i] < c[i]:  # decreases at once
                self._c_from[i] = self._c_to[i] = want[i]
            elif want[i] > c[i]:  # increases ramp from the present value
                self._c_from[i], self._c_to[i], self._c_t0[i] = c[i], want[i], tt
        self._contact_idle = bool(np.all(self._c_to == 1.0) and np.all(self._c_from == 1.0))

    # ------------------------------------------------------------------ gains
    def gains_at(self, t: float):
        """(s, K_P, K_D, D_q, K_P', D_q', D_q'') at time t (s): s in [0, 1] the bring-up ramp's
        progress, the (n,) gains in use (the trigger's factor on K_P included) and their first
        (K_P', D_q') and second (D_q'') time derivatives. Arrays may be shared read-only ones."""
        c = self.cfg
        if self._t0 is None or c.ramp_time <= 0.0 or t >= self._t0 + c.ramp_time:
            if self._nominal is None:
                z = np.zeros(self.n)
                z.setflags(write=False)
                self._nominal = (1.0, c.K_P, c.K_D, c.D_q, z, z, z)
            if self._contact_idle:
                return self._nominal
            s, w, dw, ddw = 1.0, 1.0, 0.0, 0.0
        else:
            s, ds, dds = _smoothstep((t - self._t0) / c.ramp_time)
            ds /= c.ramp_time
            dds /= c.ramp_time**2
            f0 = c.ramp_from
            w, dw, ddw = f0 + (1.0 - f0) * s, (1.0 - f0) * ds, (1.0 - f0) * dds
        if self._contact_idle:
            return s, c.K_P * w, c.K_D * w, c.D_q * w, c.K_P * dw, c.D_q * dw, c.D_q * ddw
        cs, dcs = self.contact_scale(t)  # the trigger's factor on K_P (set_gain_targets)
        return (s, c.K_P * w * cs, c.K_D * w, c.D_q * w, c.K_P * (dw * cs + w * dcs), c.D_q * dw, c.D_q * ddw)

    # --------------------------------------------------------------- estimates
    def _model_estimates(self, st: MeasuredState):
        c = self.cfg
        ddq = self.rb.link_acceleration(st.q, st.dq, st.theta, st.dtheta, damping=c.accel_damping)
        tau_m = self._tau_prev if c.jerk_damping else None
        d3q = self.rb.link_jerk(st.q, st.dq, ddq, st.theta, st.dtheta, tau_m=tau_m)
        return ddq, d3q

    def reset(self, t: float, state: MeasuredState) -> None:
        """Start at time t (s) from the measured state: the bring-up ramp starts, the trigger's
        factor is cleared, the filters start from the model-based q'', q'''. Raises ValueError
        for a state of the wrong shape or with non-finite values."""
        st = self._checked(state)
        self._t0 = float(t)
        self._t_prev = float(t)
        self._tau_prev = None
        self._contact_reset()
        ddq, d3q = self._model_estimates(st)
        self._f_acc.reset(st.dq, ddq)
        self._f_jerk.reset(ddq, d3q)

    def _checked(self, state: MeasuredState) -> MeasuredState:
        arrays = _check("state", [getattr(state, k) for k in _STATE_KEYS], _STATE_KEYS, self.n, self.model.joint_names)
        return MeasuredState(*arrays, wrench=state.wrench)

    # ------------------------------------------------------------------- step
    def step(self, t: float, state: MeasuredState, ref: Reference) -> ControlOutput:
        """One step at time t (s): tau_m = n_E + J (q_d'' + K^-1 n_E'') - K_P eta - K_D eta' (Nm,
        unclamped) and its record (class docstring).

        Raises:
            RuntimeError: before ``reset``.
            ValueError: state or reference of the wrong shape or with non-finite values.
        """
        if self._t0 is None:
            raise RuntimeError("esp: step() before reset()")
        st = self._checked(state)
        qd, dqd, ddqd, d3qd, d4qd = _check("ref", [getattr(ref, k) for k in _REF_KEYS], _REF_KEYS, self.n,
                                           self.model.joint_names)
        c = self.cfg
        q, dq, th, dth = st.q, st.dq, st.theta, st.dtheta
        dt = float(t) - self._t_prev
        self._t_prev = float(t)

        # link acceleration and jerk (model-based, or filtered differentiation of q')
        if c.accel_source == "model":
            ddq, d3q = self._model_estimates(st)
        else:
            ddq = self._f_acc.update(dq, dt).copy()
            d3q = self._f_jerk.update(ddq, dt).copy()

        s, K_P, K_D, D_q, dK_P, dD_q, ddD_q = self.gains_at(t)

        # n_E = M q_d'' + C(q, q') q_d' + g - D_q (q' - q_d') and its time derivatives
        F, dF, ddF = self.rb.mixed_dynamics_rates(q, dq, ddq, d3q, dqd, ddqd, d3qd, ddqd, d3qd, d4qd)
        e1, e2, e3 = dq - dqd, ddq - ddqd, d3q - d3qd  # q~', q~'', q~'''
        n_E = F - D_q * e1
        dn_E = dF - dD_q * e1 - D_q * e2
        ddn_E = ddF - ddD_q * e1 - 2.0 * dD_q * e2 - D_q * e3

        q_t = q - qd
        eta = th - qd - self.Kinv * n_E
        deta = dth - dqd - self.Kinv * dn_E
        tau_ff = n_E + self.J * (ddqd + self.Kinv * ddn_E)
        tau_fb = -K_P * eta - K_D * deta
        tau = tau_ff + tau_fb
        self._tau_prev = tau

        # storage function and its balance terms
        ke = pin.computeKineticEnergy(self._pm, self._pd, q, e1)
        de = eta - q_t
        V = float(ke + 0.5 * (self.J @ deta**2) + 0.5 * (self.K @ de**2) + 0.5 * (K_P @ eta**2))
        P_diss = float(D_q @ e1**2 + K_D @ deta**2)
        P_ramp = float(0.5 * (dK_P @ eta**2))
        record = {
            "q_tilde": q_t,
            "dq_tilde": e1,
            "ddq_hat": ddq,
            "d3q_hat": d3q,
            "n_E": n_E,
            "dn_E": dn_E,
            "ddn_E": ddn_E,
            "eta": eta,
            "deta": deta,
            "tau_ff": tau_ff,
            "tau_fb": tau_fb,
            "K_P": K_P,
            "K_D": K_D,
            "D_q": D_q,
            "ramp": s,
            "V": V,
            "P_diss": P_diss,
            "P_ramp": P_ramp,
        }
        return ControlOutput(tau, record)
