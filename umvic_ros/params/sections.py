"""Typed sections and the cross-section checks of the parameter set.

``BUILDERS[name](values, ctx, built)`` turns a validated section (``values.Values``) into the
type that the code using it in ``umvic_ros.control`` takes (``built``: the sections built before
it, in the schema's order). ``CHECKS`` run once per loaded set, after every section is built;
they return warnings and raise ``ConfigError`` (or ValueError) to refuse the set. Per-joint
arrays are in model order throughout.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from umvic_ros.control.esp import EspConfig
from umvic_ros.control.observer import ObserverConfig
from umvic_ros.control.gains.gainset import GAIN_NAMES, GainSet
from umvic_ros.control.gains.schedule import GainsConfig
from umvic_ros.control.gains.validation import contact_gain_set, validate_gains
from umvic_ros.control.task import TaskConfig
from umvic_ros.control.trajectory import TrajectoryError, make_trajectory
from umvic_ros.control.trigger import TriggerConfig
from umvic_ros.control.umvic import law
from umvic_ros.model.springs import CubicSpring, LinearSpring
from umvic_ros.params.values import ConfigError

#: the share of the actuator limit that ``umvic.p_d`` defaults to
P_D_SHARE = 0.2


def build_gains(v, ctx, built) -> GainsConfig:
    """``gains`` -> ``GainsConfig`` (targets frozen; ``GainSchedule`` copies them)."""
    targets = GainSet(np.stack([v[k] for k in GAIN_NAMES])).freeze()
    return GainsConfig(targets, v.ramp_time, v.initial_scale, v.rest_velocity, v.rest_error)


def build_umvic(v, ctx, built) -> law.UmvicOptions:
    """``umvic`` -> ``UmvicOptions``: p_d (Nm) defaults to ``P_D_SHARE`` x tau_max, the spring from
    ``spring.K3`` (none: linear; else cubic, Nm/rad^3). Raises ``ConfigError`` for E_psi0 >
    E_psi_max and for ``a_vs: appendix_b`` (``law.A_VS_REFUSED``, unless ``law.ALLOW_A_VS_DROP``)."""
    model = ctx.model
    p_d = P_D_SHARE * np.asarray(model.sea.tau_max, float) if v.p_d is None else np.array(v.p_d)
    if v.E_psi0 > v.E_psi_max:
        raise ConfigError(f"umvic.E_psi0 = {v.E_psi0} exceeds umvic.E_psi_max = {v.E_psi_max}")
    if v.a_vs == "appendix_b" and not law.ALLOW_A_VS_DROP:
        raise ConfigError(law.A_VS_REFUSED)
    K3 = v.spring.K3
    spring = LinearSpring(model.sea.K) if K3 is None else CubicSpring(model.sea.K, np.array(K3))
    return law.UmvicOptions(v.conversion, v.pss_distribution, p_d, v.E_psi0, v.E_psi_max, v.eps_dtheta, v.pss_reg,
                            v.log_energy, v.a_vs, v.eps_switch, v.filter_cutoff_hz, spring, tank_inflow=v.tank_inflow,
                            tank_D_c_fraction=v.tank_D_c_fraction, tank_floor=v.tank_floor,
                            tank_ledger=v.tank_ledger)


def build_trigger(v, ctx, built) -> TriggerConfig:
    """``trigger`` -> ``TriggerConfig``. The contact set: every ``contact.<gain>`` given with one
    value per trigger joint; ``K_PJ_contact`` (the older name) is the contact K_PJ when given
    (over ``contact.K_PJ``; ``check_contact_alias`` warns when both are given and differ).
    Raises ``ConfigError`` for a stated gain without one value per trigger joint, whether the
    trigger is enabled or not, and for an enabled trigger with joints and no contact set."""
    joints = tuple(v.joints)
    contact: dict[str, np.ndarray] = {}
    for g in GAIN_NAMES:
        vals = v.contact[g]
        if vals.size:
            contact[g] = (f"trigger.contact.{g}", vals)
    legacy = np.asarray(v.K_PJ_contact, dtype=float)
    if legacy.size:  # the older name wins (check_contact_alias warns when both differ)
        contact["K_PJ"] = ("trigger.K_PJ_contact", legacy)
    if not contact and v.enabled and joints:
        raise ConfigError("trigger.contact: required (per trigger joint, any of K_PM, K_DM, K_PJ, K_DJ; e.g. "
                          "trigger.contact.K_PM and trigger.contact.K_PJ)")
    out = {}
    for g, (key, vals) in contact.items():
        if vals.size != len(joints):
            raise ConfigError(f"{key}: {vals.size} values for {len(joints)} trigger joints {list(joints)}")
        a = np.array(vals, dtype=float)
        a.setflags(write=False)
        out[g] = a
    return TriggerConfig(v.enabled, joints, v.force_threshold, v.window, v.hold_time, v.hysteresis, out,
                         v.wrench_source)


def build_observer(v, ctx, built) -> ObserverConfig:
    """``observer`` -> ``ObserverConfig`` (its frame is checked with the trigger: ``check_observer``)."""
    return ObserverConfig(v.K_O, v.spring_damping, v.frame, v.dls_damping)


def build_esp(v, ctx, built) -> EspConfig:
    """``esp`` -> ``EspConfig``; ``ramp_time`` / ``ramp_from`` fall back to the given
    ``gains.ramp_time`` / ``gains.initial_scale`` (one bring-up for every controller)."""
    ramp_time, ramp_from = v.ramp_time, v.ramp_from
    gains = built.get("gains")
    if gains is not None:
        if "esp.ramp_time" not in ctx.given and "gains.ramp_time" in ctx.given:
            ramp_time = gains.ramp_time
        if "esp.ramp_from" not in ctx.given and "gains.initial_scale" in ctx.given:
            ramp_from = gains.initial_scale
    return EspConfig(v.K_P, v.K_D, v.D_q, ramp_time, ramp_from, v.accel_source, v.accel_damping, v.jerk_damping,
                     v.filter_cutoff_hz)


def build_task(v, ctx, built) -> TaskConfig:
    """``task`` -> ``TaskConfig`` (the bar normal normalised). When enabled, raises
    ``ConfigError`` for a bar center or normal that is not 3 values, a zero normal, waypoints
    and times of different counts or none, times that do not increase, or a waypoint outside
    the joint limits."""
    c = np.asarray(v.bar_center, dtype=float)
    nrm = np.asarray(v.bar_normal, dtype=float)
    W = np.asarray(v.then.waypoints, dtype=float).reshape(-1, ctx.n)
    T = np.asarray(v.then.waypoint_times, dtype=float)
    if v.enabled:
        if c.shape != (3,) or nrm.shape != (3,):
            raise ConfigError(f"task.bar_center / task.bar_normal: need 3 values each, got {c.size}, {nrm.size}")
        nn = float(np.linalg.norm(nrm))
        if not nn > 1e-9:
            raise ConfigError(f"task.bar_normal: {nrm.tolist()} has no direction")
        nrm = nrm / nn
        if W.shape[0] == 0 or W.shape[0] != T.size:
            raise ConfigError(f"task.then: {W.shape[0]} waypoints for {T.size} waypoint_times (need >= 1, equal)")
        if np.any(np.diff(T) <= 0):
            raise ConfigError(f"task.then.waypoint_times: {T.tolist()} must increase")
        lo, hi = ctx.model.q_min, ctx.model.q_max
        bad = np.argwhere((W < lo) | (W > hi))
        if bad.size:
            k, i = bad[0]
            raise ConfigError(f"task.then.waypoints[{k}] of {ctx.joint_names[i]}: {W[k, i]:.4f} outside "
                              f"its limits [{lo[i]:.4f}, {hi[i]:.4f}]")
    return TaskConfig(v.enabled, v.frame, c, nrm, v.bar_radius, W, T, v.then.blend_time)


BUILDERS = {"gains": build_gains, "umvic": build_umvic, "trigger": build_trigger, "observer": build_observer,
            "esp": build_esp, "task": build_task}


# ----------------------------------------------------------------------- checks
def check_gains(cfg) -> list[str]:
    """The gain conditions of the configured controller and conversion, for the nominal, the
    bring-up (``initial_scale``) and the contact gain sets (``gains.validation``); their
    ``GainReport`` list goes to ``cfg.reports["gains"]``, their warnings are returned. Raises
    ``GainError`` (a ValueError) for an unsafe set."""
    ctrl = cfg.controller
    g = cfg.section("gains")
    if g is None or ctrl not in ("umvic", "umvic_full_model", "motor_pd"):
        return []
    um = cfg.section("umvic")
    conv = "full_model" if ctrl == "umvic_full_model" else (um.conversion if um is not None else "simplified")
    link = ctrl != "motor_pd"
    nominal = g.targets
    reports = [validate_gains(nominal, cfg.model, conversion=conv, label="nominal", link_terms=link)]
    if g.initial_scale < 1.0:  # bring-up starts here (and ramps up): it must hold the arm too
        initial = GainSet(nominal.array * g.initial_scale)
        reports.append(validate_gains(initial, cfg.model, conversion=conv, label=f"initial (initial_scale = "
                                      f"{g.initial_scale:g} x nominal)", link_terms=link, allow_zero_K_PJ=False))
    trig = cfg.section("trigger")
    if link and trig is not None and trig.enabled and trig.joints:
        idx = [cfg.joint_names.index(j) for j in trig.joints]
        contact = contact_gain_set(nominal, idx, trig.contact)
        reports.append(validate_gains(contact, cfg.model, conversion=conv, label="contact", link_terms=link))
    cfg.reports["gains"] = reports
    return [w for r in reports for w in r.warnings]


def check_contact_alias(cfg) -> list[str]:
    """A warning when ``trigger.K_PJ_contact`` and ``trigger.contact.K_PJ`` are both given with
    different values (the older name is the one used: an experiment's override of it wins over
    the parameter file's ``contact.K_PJ``)."""
    a, b = cfg.flat.get("trigger.K_PJ_contact"), cfg.flat.get("trigger.contact.K_PJ")
    if a is None or b is None or not len(a) or not len(b) or np.array_equal(np.asarray(a, float), np.asarray(b, float)):
        return []
    return [f"trigger.K_PJ_contact {list(a)} is the contact K_PJ; trigger.contact.K_PJ {list(b)} is not used"]


def check_observer(cfg) -> list[str]:
    """When the trigger acts on the observer: ``observer.frame`` is a frame of the URDF (another
    arm's parameters need not name a frame they do not use), and ``observer.K_O`` /
    ``loop.rate_hz`` <= 1 (the discrete observer's pole 1 - K_O dt stays in [0, 1): no
    alternating residual); raises ``ConfigError``."""
    trig, obs, lp = cfg.section("trigger"), cfg.section("observer"), cfg.section("loop")
    if trig is None or obs is None or trig.wrench_source != "observer":
        return []
    try:
        cfg.model.frame_id(obs.frame)
    except (KeyError, ValueError, IndexError) as e:
        raise ConfigError(f"observer.frame: {obs.frame!r} is not a frame of the URDF ({e})") from None
    if lp is None:
        return []
    if obs.K_O > lp.rate_hz:
        raise ConfigError(f"observer.K_O = {obs.K_O:g} rad/s exceeds loop.rate_hz = {lp.rate_hz:g}: the discrete "
                          "observer needs K_O dt <= 1")
    return []


def check_trajectory(cfg) -> list[str]:
    """The configured reference where it does not depend on the start pose: from the homing pose
    (pattern) or the first waypoint, inside the limits and the gravity budget. Raises
    ``ConfigError`` with the ``TrajectoryError`` message."""
    tc = cfg.section("trajectory")
    if tc is None:
        return []
    if tc.type == "pattern" and tc.home is not None:
        q0 = tc.home
    elif tc.type == "waypoints" and len(tc.waypoints):
        q0 = tc.waypoints[0]
    else:
        return []
    try:
        make_trajectory(tc, cfg.model, q0, 0.0, check="full")
    except TrajectoryError as e:
        raise ConfigError(str(e)) from None
    return []


def check_torque_limit(cfg) -> list[str]:
    """``safety.torque_limit`` (Nm) never above the actuator limits; raises ``ConfigError``."""
    sf = cfg.section("safety")
    if sf is None:
        return []
    lim = sf.torque_limit
    if lim is None:
        return []
    tau_max = cfg.model.sea.tau_max
    over = [f"{j} {lim[i]:g} > {tau_max[i]:g}" for i, j in enumerate(cfg.joint_names) if lim[i] > tau_max[i]]
    if over:
        raise ConfigError(f"safety.torque_limit: above the actuator limits: {', '.join(over)}")
    return []


CHECKS = (check_gains, check_contact_alias, check_observer, check_trajectory, check_torque_limit)


def torque_limit(cfg) -> np.ndarray:
    """The command limit per joint (model order, Nm): ``safety.torque_limit`` or the actuator limits."""
    lim = cfg.section("safety").torque_limit
    return np.array(cfg.model.sea.tau_max if lim is None else lim, dtype=float)


def with_p_d(options: law.UmvicOptions, p_d) -> law.UmvicOptions:
    """A copy of the ``umvic`` options with another PSS bound (tests: an unbounded PSS)."""
    return dataclasses.replace(options, p_d=np.asarray(p_d, dtype=float))
