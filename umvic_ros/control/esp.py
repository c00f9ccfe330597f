"""ESP tracking control (Elastic Structure Preserving; Keppler, Lakatos, Ott, Albu-Schaeffer,
IEEE T-RO 34(2), 2018), linear springs, D = 0 design model: registered as ``"esp"``.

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

Parameters: the ``esp`` section of the controller mapping (keys below; per-joint arrays in the
mapping's ``joints`` order, model order if absent), each key defaulting to the frozen, tuned
values of ``config/controllers/esp.yaml``. ``ramp_time`` and ``ramp_from`` fall back to
``gains.ramp_time`` and ``gains.initial_scale`` when the mapping has them.
Unknown keys, wrong lengths, non-finite or out-of-range values raise ``ValueError`` naming
``esp.<key>`` (and the joint).

Contact trigger (issue 6: every controller gets the same trigger and safety layer). ESP has no
K_PJ; its link-side stiffness analogue is K_P (the eta loop's stiffness, which with the spring
sets the link error mode's stiffness K K_P / (K + K_P)). ``set_gain_targets({"K_PJ": k}, t)``
scales K_P of each joint by the factor the request asks of the nominal ``gains.K_PJ``:
K_P,i <- c_i K_P,i with c_i = k_i / K_PJ,i(nominal); so the trigger's contact values lower
ESP's stiffness by the same factor as UMVIC's, and its restore gives back exactly the frozen
K_P. Decreases apply at once, increases ramp over ``ramp_time`` along the same quintic (their
K_P' enters the recorded ``P_ramp`` term of V'); K_D and D_q are not changed. Other gain names
raise ``KeyError``; a request without a nominal ``gains.K_PJ`` in the parameters raises
``ValueError``.

Measured (test/esp_tuning.py; reference plant with D > 0, Baxter limits clamped, sensors of
config/worlds/free.yaml): RMS tracking error s1 / e1 2.7e-5 / 3.6e-5 rad on the slow and
2.2e-5 / 3.7e-5 rad on the fast (periods x 0.4) reference, no saturation; 3.6e-6 / 2.6e-6 rad
with ideal sensors (the residual is the D term the D = 0 design omits).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Mapping

import numpy as np
import pinocchio as pin
import yaml

from umvic_ros.control.interface import ControlOutput, Controller, MeasuredState, Reference, register
from umvic_ros.model.derivatives import FastRigidBodyRates, TustinDifferentiator
from umvic_ros.paths import config_path

#: per-joint gains (> 0), scalar options and their checks
_PER_JOINT = ("K_P", "K_D", "D_q")
_OPTIONS = {
    "ramp_time": "a number >= 0 (s)",
    "ramp_from": "a number in [0, 1]",
    "accel_source": "'model' or 'filtered'",
    "accel_damping": "true or false",
    "jerk_damping": "true or false",
    "filter_cutoff_hz": "a number > 0 (Hz)",
}
DEFAULTS_FILE = ("controllers", "esp.yaml")


@lru_cache(maxsize=1)
def _defaults() -> dict:
    """The frozen, tuned ``esp`` section of config/controllers/esp.yaml (and its joint order)."""
    with open(config_path(*DEFAULTS_FILE)) as f:
        data = yaml.safe_load(f)
    return {"joints": list(data["joints"]), "esp": dict(data["esp"])}


def _smoothstep(x: float) -> tuple[float, float, float]:
    """Quintic smoothstep and its first two derivatives w.r.t. x (clamped to [0, 1])."""
    if x <= 0.0:
        return 0.0, 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0, 0.0
    x2 = x * x
    return x2 * x * (10.0 - 15.0 * x + 6.0 * x2), 30.0 * x2 * (1.0 - x) ** 2, 60.0 * x - 180.0 * x2 + 120.0 * x2 * x


class EspConfig:
    """Validated ESP parameters in model joint order."""

    def __init__(self, model, params: Mapping | None) -> None:
        params = dict(params or {})
        names = list(model.joint_names)
        d = _defaults()
        section = params.get("esp", {}) or {}
        if not isinstance(section, Mapping):
            raise ValueError(f"esp: must be a mapping of {sorted(_PER_JOINT + tuple(_OPTIONS))}, got {section!r}")
        unknown = set(section) - set(_PER_JOINT) - set(_OPTIONS)
        if unknown:
            raise ValueError(f"esp: unknown keys {sorted(unknown)}; known: {sorted(_PER_JOINT + tuple(_OPTIONS))}")
        order = params.get("joints")
        order = list(order) if order is not None else names
        if sorted(order) != sorted(names) or len(order) != len(names):
            raise ValueError(f"joints: {order} is not a permutation of the model's joints {names}")
        for key in _PER_JOINT:
            src, src_order = (section[key], order) if key in section else (d["esp"][key], d["joints"])
            arr = _per_joint(key, src, src_order, names)
            setattr(self, key, arr)
        opt = {k: d["esp"].get(k) for k in _OPTIONS}
        gains = params.get("gains")
        if isinstance(gains, Mapping):  # bring-up defaults shared with the other controllers
            for key, gkey in (("ramp_time", "ramp_time"), ("ramp_from", "initial_scale")):
                if key not in section and gkey in gains:
                    opt[key] = gains[gkey]
        opt.update({k: v for k, v in section.items() if k in _OPTIONS})
        self.ramp_time = _number("ramp_time", opt["ramp_time"], lo=0.0)
        self.ramp_from = _number("ramp_from", opt["ramp_from"], lo=0.0, hi=1.0)
        self.filter_cutoff_hz = _number("filter_cutoff_hz", opt["filter_cutoff_hz"], lo=0.0, strict=True)
        if opt["accel_source"] not in ("model", "filtered"):
            raise ValueError(f"esp.accel_source is {opt['accel_source']!r}; must be {_OPTIONS['accel_source']}")
        self.accel_source = opt["accel_source"]
        for key in ("accel_damping", "jerk_damping"):
            if not isinstance(opt[key], bool):
                raise ValueError(f"esp.{key} is {opt[key]!r}; must be {_OPTIONS[key]}")
            setattr(self, key, opt[key])


def _number(key, v, lo=None, hi=None, strict=False) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"esp.{key} is {v!r}; must be {_OPTIONS[key]}") from None
    if isinstance(v, bool) or not math.isfinite(x) or (lo is not None and (x <= lo if strict else x < lo)) or (
        hi is not None and x > hi
    ):
        raise ValueError(f"esp.{key} is {v!r}; must be {_OPTIONS[key]}")
    return x


def _per_joint(key, values, order, names) -> np.ndarray:
    try:
        arr = np.array(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"esp.{key}: not a list of numbers: {values!r}") from None
    if arr.shape != (len(order),):
        raise ValueError(f"esp.{key}: {arr.size} values for {len(order)} joints {order}")
    for j, v in zip(order, arr):
        if not math.isfinite(v) or v <= 0.0:
            raise ValueError(f"esp.{key} of {j} is {v}; must be finite and > 0")
    out = arr[[order.index(j) for j in names]]
    out.setflags(write=False)
    return out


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


def _nominal_K_PJ(model, params: Mapping | None) -> np.ndarray | None:
    """The nominal ``gains.K_PJ`` (model order, > 0) of the parameter mapping, None if absent."""
    gains = (params or {}).get("gains")
    if not isinstance(gains, Mapping) or gains.get("K_PJ") is None:
        return None
    names = list(model.joint_names)
    order = list((params or {}).get("joints") or names)
    arr = np.array(gains["K_PJ"], dtype=float).reshape(-1)
    if arr.shape != (len(order),) or sorted(order) != sorted(names):
        raise ValueError(f"gains.K_PJ: {arr.size} values for the joints {order}")
    out = arr[[order.index(j) for j in names]]
    if not np.all(np.isfinite(out)) or np.any(out <= 0):
        raise ValueError(f"gains.K_PJ: {out.tolist()} must be finite and > 0 for the trigger's factor on K_P")
    return out


_STATE_KEYS = ("q", "dq", "theta", "dtheta")
_REF_KEYS = ("q", "dq", "ddq", "d3q", "d4q")


@register("esp")
class EspController(Controller):
    """ESP tracking (module docstring). ``step`` returns the unclamped tau_m and a record of
    n_E, n_E', n_E'', eta, eta', the q'' and q''' estimates, V and its balance terms, gains."""

    name = "esp"

    def __init__(self, model, params: Mapping | None = None) -> None:
        self.model = model
        self.n = model.n
        self.cfg = EspConfig(model, params)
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
        self._K_PJ_nominal = _nominal_K_PJ(model, params)
        self._contact_reset()

    # ------------------------------------------------------- contact trigger
    def _contact_reset(self) -> None:
        one = np.ones(self.n)
        self._c_from, self._c_to, self._c_t0 = one.copy(), one.copy(), np.full(self.n, -np.inf)
        self._contact_idle = True

    def contact_scale(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(c, c') per joint at time t: the factor on K_P asked by the trigger (module docstring)."""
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
        """The trigger's ``{"K_PJ": array (model order)}`` as a K_P factor (module docstring)."""
        unknown = sorted(set(targets) - {"K_PJ"})
        if unknown:
            raise KeyError(f"esp has no adjustable gains {unknown} (only the trigger's K_PJ, mapped to K_P)")
        if "K_PJ" not in targets:
            return
        if self._K_PJ_nominal is None:
            raise ValueError("esp: a K_PJ request needs the nominal gains.K_PJ in the parameters")
        k = np.asarray(targets["K_PJ"], dtype=float).reshape(-1)
        if k.shape != (self.n,) or not np.all(np.isfinite(k)) or np.any(k < 0):
            raise ValueError(f"esp: K_PJ request {k.tolist()} must be {self.n} finite values >= 0")
        tt = float(t) if t is not None else (self._t_prev if self._t_prev is not None else 0.0)
        want = k / self._K_PJ_nominal
        c, _ = self.contact_scale(tt)
        for i in range(self.n):
            if want[i] < c[i]:  # decreases at once
                self._c_from[i] = self._c_to[i] = want[i]
            elif want[i] > c[i]:  # increases ramp from the present value
                self._c_from[i], self._c_to[i], self._c_t0[i] = c[i], want[i], tt
        self._contact_idle = bool(np.all(self._c_to == 1.0) and np.all(self._c_from == 1.0))

    # ------------------------------------------------------------------ gains
    def gains_at(self, t: float):
        """(s, K_P, K_D, D_q, K_P', D_q', D_q'') at time t on the bring-up ramp."""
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


# ------------------------------------------------------------ config section
def _register_section() -> None:
    """The ``esp`` section of config/umvic.yaml: validated by ``EspConfig`` (one parser), declared
    here so that the node gets ROS parameter descriptors (defaults = the frozen tuned values)."""
    from umvic_ros.control.config import Param, register_section

    d = _defaults()["esp"]
    params = [
        Param("K_P", "per_joint", list(d["K_P"]), "ESP motor-coordinate stiffness (eta loop)", "Nm/rad",
              lo=0.0, lo_open=True, read_only=True),
        Param("K_D", "per_joint", list(d["K_D"]), "ESP motor-coordinate damping (eta' loop)", "Nms/rad",
              lo=0.0, lo_open=True, read_only=True),
        Param("D_q", "per_joint", list(d["D_q"]), "ESP link-side damping injected on q~'", "Nms/rad",
              lo=0.0, lo_open=True, read_only=True),
        Param("ramp_time", "float", float(d["ramp_time"]), "bring-up ramp of K_P, K_D, D_q", "s", lo=0.0,
              read_only=True),
        Param("ramp_from", "float", float(d["ramp_from"]), "fraction of the nominal gains at reset", lo=0.0, hi=1.0,
              read_only=True),
        Param("accel_source", "str", d["accel_source"], "link q'', q''' from the model or by filtered "
              "differentiation of q'", choices=("model", "filtered"), read_only=True),
        Param("accel_damping", "bool", bool(d["accel_damping"]), "q'' includes the flexure damping D (th' - q')",
              read_only=True),
        Param("jerk_damping", "bool", bool(d["jerk_damping"]), "q''' adds D (th'' - q'') with th'' from the "
              "previous command", read_only=True),
        Param("filter_cutoff_hz", "float", float(d["filter_cutoff_hz"]), "cutoff of the Tustin dirty derivatives "
              "(accel_source: filtered)", "Hz", lo=0.0, lo_open=True, read_only=True),
    ]

    def parse(section: Mapping, ctx) -> EspConfig:
        return EspConfig(ctx.model, {"esp": dict(section), "joints": list(ctx.param_joints)})

    register_section("esp", params, parse=parse, owner="control/esp.py",
                     description="ESP baseline gains/options (defaults: config/controllers/esp.yaml)")


_register_section()
