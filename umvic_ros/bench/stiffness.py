"""``umvic_bench stiffness``: the static link stiffness of the hold, measured in the simulator
and beside the formula, for the nominal and the contact gain sets.

    umvic_bench stiffness --json FILE [--params config/umvic.yaml] [--sets nominal,contact]
                          [--joints left_s1,left_e1,left_w1] [--pose q0,...,q6]

Measurement (per gain set). The simulator (world ``free``, its sensor noise, seed 0) starts at
rest at the hold pose q_h; the controller is the node's ``runtime.loop.ControlLoop`` with the
parameter file's controller, gains and law options (``initial_scale`` 1, the trigger off, a
constant reference q_d = q_h). For ``contact`` the contact set (``trigger.contact`` on the
trigger joints, ``gains.validation.contact_gain_set``) is handed to the controller after the
first settle, as the trigger would (decreases at once). Then, one after the other, constant
external loads through MuJoCo's qfrc_applied (``SeaArmSim.set_external_load``):

* a torque tau_j = ``LOAD_FRACTION`` x tau_max on joint j (for each of ``joints``):
  k_j = tau_j / dq_j, dq_j the change of the TRUE link angle of j (mean of the last ``avg`` s
  of the loaded window minus that of the unloaded window before it), every other joint free:
  the diagonal of the compliance, 1 / (H^-1)_jj;
* a force F (``HAND_FORCE``, N) along u at the ``left_hand`` origin: k_hand = F / (u . dx), dx
  the change of the TRUE hand origin position (pinocchio FK of the true q).

Each window lasts at least ``on`` / ``off`` s and then until two consecutive ``avg`` s means of
the true q differ by less than ``settle_tol`` of the window's change (at most ``max_window``
s): a heavily damped soft set settles slowly.

Formula (design note section 8). At rest with the default reference th_d = q_d + K^-1 g(q_d)
the simplified law holds where (I + K_PM K^-1)(g(q) - g(q_d) - tau_e) + (K_PM + K_PJ)(q - q_d) =
0; linearised about q_d the stiffness matrix is H = diag(k) + G(q_d), k = K (K_PM + K_PJ) /
(K + K_PM) (``gains.validation.link_stiffness``), G = dg/dq the gravity gradient. Reported:
``formula_linear`` (1 / (H^-1)_jj and 1 / (u^T J H^-1 J^T u)) and ``formula_static`` (the same
loads through the nonlinear static equation, Newton; the hand force's J^T F at the deflected
pose), the measured values and measured / formula_static.

Hold pose and push direction: q_h = the ``phri`` world's path at its ``contact_fraction``
(where the person meets the forearm, s1 0.78, e1 0.68), u = the direction in which the hand
origin moves along the worlds' nominal path at q_h (J(q_h) (path_to - start_pose), normalised):
the bar, the button and the person push back along it.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

#: load per joint: this share of the actuator limit (2.5 Nm shoulder and elbow, 0.75 Nm wrist)
LOAD_FRACTION = 0.05
#: N, the hand force along the push direction
HAND_FORCE = 2.0
DEFAULT_JOINTS = ("left_s1", "left_e1", "left_w1")
HAND = "left_hand"
WINDOWS = {"settle": 2.0, "on": 3.0, "off": 2.0, "avg": 0.5, "settle_tol": 2e-3, "max_window": 20.0}


def hold_pose_and_push(model) -> tuple[np.ndarray, np.ndarray]:
    """(q_h (n,) rad, u (3,) unit vector, base axes) of the module docstring."""
    from umvic_ros.sim.worlds import load_world

    w = load_world("phri", model)
    q_h = w.path(float(w.data["person"]["contact_fraction"]))
    J = model.frame_jacobian(q_h, HAND)[:3]
    d = J @ (w.path_to - w.start_pose)
    return q_h, d / np.linalg.norm(d)


def gain_sets(cfg) -> dict:
    """{"nominal": GainSet, "contact": GainSet} (model order) of a loaded parameter set."""
    from umvic_ros.control.gains.validation import contact_gain_set

    nominal = cfg.gains.targets
    trig = cfg.trigger
    idx = [cfg.joint_names.index(j) for j in trig.joints]
    return {"nominal": nominal, "contact": contact_gain_set(nominal, idx, trig.contact)}


def static_solve(model, gains, q_d: np.ndarray, tau_e: np.ndarray, iters: int = 30) -> np.ndarray:
    """q (n,) solving (I + K_PM K^-1)(g(q) - g(q_d) - tau_e) + (K_PM + K_PJ)(q - q_d) = 0 (Newton)
    for a ``GainSet`` (model order) and an external joint torque tau_e (Nm)."""
    K = np.asarray(model.sea.K, float)
    B = 1.0 + gains.K_PM / K
    S = gains.K_PM + gains.K_PJ
    gd = model.gravity(q_d)
    q = np.array(q_d, float)
    for _ in range(iters):
        r = B * (model.gravity(q) - gd - tau_e) + S * (q - q_d)
        dq = np.linalg.solve(B[:, None] * model.gravity_jacobian(q) + np.diag(S), r)
        q -= dq
        if np.abs(dq).max() < 1e-13:
            break
    return q


def formula(model, gains, q_h: np.ndarray, u: np.ndarray, joints) -> dict:
    """The formula's stiffness per joint (Nm/rad) and at the hand along u (N/m), linearised and
    static (module docstring), with k and the diagonal of H."""
    from umvic_ros.control.gains.validation import link_stiffness

    k = link_stiffness(gains, model.sea.K)
    G = model.gravity_jacobian(q_h)
    H = np.diag(k) + 0.5 * (G + G.T)
    Hi = np.linalg.inv(H)
    names = list(model.joint_names)
    tau_max = np.asarray(model.sea.tau_max, float)
    hid = model.frame_id(HAND)
    out = {"k_Nm_per_rad": dict(zip(names, k.tolist())), "H_diag_Nm_per_rad": dict(zip(names, np.diag(H).tolist())),
           "joints": {}}
    for j in joints:
        i = names.index(j)
        tau = np.zeros(model.n)
        tau[i] = LOAD_FRACTION * tau_max[i]
        qs = static_solve(model, gains, q_h, tau)
        out["joints"][j] = {"linear": float(1.0 / Hi[i, i]), "static": float(tau[i] / (qs[i] - q_h[i]))}
    J = model.frame_jacobian(q_h, HAND)[:3]
    qs = q_h
    for _ in range(6):  # the force's joint torque at the deflected pose (fixed point on J(q))
        qs = static_solve(model, gains, q_h, model.frame_jacobian(qs, HAND)[:3].T @ (HAND_FORCE * u))
    dx = float(u @ (model.frame_pose(qs, hid)[0] - model.frame_pose(q_h, hid)[0]))
    out["hand"] = {"linear": float(1.0 / (u @ J @ Hi @ J.T @ u)), "static": float(HAND_FORCE / dx)}
    return out


def _hold_params(params: dict, cfg, gains, q_h: np.ndarray) -> dict:
    """The parameter mapping of a measurement: the file's, with ``gains`` (a GainSet, model
    order) as the nominal set at full scale, the trigger off and a constant reference at q_h."""
    from umvic_ros.experiments.config import merge

    n = len(q_h)
    to_param = lambda a: cfg.to_param_order(np.asarray(a, float)).tolist()  # noqa: E731
    return merge(params, {
        "gains": {**{g: to_param(v) for g, v in gains.as_dict().items()}, "initial_scale": 1.0},
        "trigger": {"enabled": False},
        "trajectory": {"type": "pattern", "home": to_param(q_h), "home_time": 0.5, "settle_time": 0.0,
                       "pattern": ["hold"] * n},
        "loop": {"mode": "state_triggered"},
    })


def measure(model, params: dict, q_h: np.ndarray, u: np.ndarray, joints, contact=None, dt: float = 5e-4,
            **windows) -> dict:
    """Run the load sequence (module docstring) with the controller of ``params`` (a hold
    mapping, ``_hold_params``); ``contact``: a GainSet handed to the controller after the first
    settle. Returns the measured stiffness per joint and at the hand, with the windows used."""
    from umvic_ros.control.gains.gainset import GAIN_NAMES
    from umvic_ros.runtime.inputs import JointSample, WrenchSample
    from umvic_ros.runtime.loop import ControlLoop
    from umvic_ros.sim import SeaArmSim
    from umvic_ros.sim.lockstep import SimCycle

    w = {**WINDOWS, **windows}
    sim = SeaArmSim(world="free", seed=0, control_dt=dt, model=model)
    sim.reset(q_h)
    loop = ControlLoop.from_params(model, params, use_sim_time=True)
    cycle = SimCycle(sim, truth_decimation=0)
    names = tuple(sim.joint_names)
    model_from_cmd = np.array([tuple(loop.joints).index(j) for j in names], dtype=np.intp)
    n = model.n
    tau_max = np.asarray(model.sea.tau_max, float)
    hid = model.frame_id(HAND)

    def step() -> np.ndarray:
        st = cycle.state()
        s, ns = st.sensors, st.stamp_ns
        loop.on_motor_state(JointSample(ns, names, s.theta, s.dtheta, st.tau_applied), 0)
        loop.on_wrench(WrenchSample(ns, s.wrench), 0)
        o = loop.on_joint_state(JointSample(ns, names, s.q, s.dq, s.tau_s), 0)
        cycle.apply(np.asarray(o.tau, float)[model_from_cmd] if (o is not None and o.publish) else None)
        return sim.d.qpos[sim.ix.q_adr]

    blk = int(round(w["avg"] / dt))

    def window(minimum: float, ref: np.ndarray | None) -> tuple[np.ndarray, float]:
        t_run, means = 0.0, []
        while True:
            acc = np.zeros(n)
            for _ in range(blk):
                acc += step()
            t_run += blk * dt
            means.append(acc / blk)
            if t_run + 1e-9 < minimum or len(means) < 2:
                continue
            if ref is None:
                break
            change = np.abs(means[-1] - ref).max()
            if np.abs(means[-1] - means[-2]).max() <= w["settle_tol"] * max(change, 1e-12) or t_run >= w["max_window"]:
                break
        return means[-1], t_run

    q_rest, _ = window(w["settle"], None)
    if contact is not None:
        loop.controller.set_gain_targets({g: contact.array[r] for r, g in enumerate(GAIN_NAMES)}, loop.t_prev)
        q_rest, _ = window(w["settle"], q_rest)
    out: dict = {"joints": {}}
    for j in list(joints) + [None]:
        if j is None:
            sim.set_external_load(hand_force=HAND_FORCE * u)
        else:
            jt = np.zeros(n)
            i = names.index(j)
            jt[i] = LOAD_FRACTION * tau_max[i]
            sim.set_external_load(joint_torque=jt)
        q_on, t_on = window(w["on"], q_rest)
        sim.set_external_load()
        if j is None:
            dx = float(u @ (model.frame_pose(q_on, hid)[0] - model.frame_pose(q_rest, hid)[0]))
            out["hand"] = {"force_N": HAND_FORCE, "dx_m": dx, "measured": HAND_FORCE / dx, "window_s": t_on}
        else:
            dq = float(q_on[i] - q_rest[i])
            out["joints"][j] = {"load_Nm": float(jt[i]), "dq_rad": dq, "measured": float(jt[i] / dq),
                                "window_s": t_on}
        if j is not None:  # unloaded again: the reference of the next load
            q_rest, _ = window(w["off"], q_on)
    out["clamped_steps"] = int(sim.clamp_count.sum())
    out["counts"] = dict(loop.counts)
    return out


def run(json_path: str | Path | None = None, params_file: str | Path | None = None, sets=("nominal", "contact"),
        joints=DEFAULT_JOINTS, pose=None, overrides: dict | None = None, **windows) -> dict:
    """Measure and compare (module docstring) for the parameter file (default config/umvic.yaml)
    with ``overrides`` merged over it; writes the figures to ``json_path`` when given and returns
    them: per set the measured, formula and measured / formula values, and
    ``contact_over_nominal`` (measured and formula) when both sets ran."""
    from umvic_ros.experiments.config import merge
    from umvic_ros.model import ArmModel
    from umvic_ros.params import load_config
    from umvic_ros.params.loader import load_params_file
    from umvic_ros.paths import config_path

    model = ArmModel()
    params = merge(load_params_file(params_file or config_path("umvic.yaml")), overrides or {})
    cfg = load_config(params, model)
    q_h, u = hold_pose_and_push(model)
    if pose is not None:
        q_h = np.asarray(pose, float)
    gs = gain_sets(cfg)
    res: dict = {"pose": q_h.tolist(), "push_direction": u.tolist(), "hand_force_N": HAND_FORCE,
                 "load_fraction": LOAD_FRACTION, "overrides": overrides or {}, "windows": {**WINDOWS, **windows},
                 "sets": {}}
    t0 = time.process_time()
    for name in sets:
        hold = _hold_params(params, cfg, gs["nominal"], q_h)
        meas = measure(model, hold, q_h, u, joints, contact=gs["contact"] if name == "contact" else None, **windows)
        form = formula(model, gs[name], q_h, u, joints)
        cmp = {}
        for key, m, f in [(j, meas["joints"][j], form["joints"][j]) for j in joints] + [("hand", meas["hand"],
                                                                                         form["hand"])]:
            cmp[key] = {"measured": m["measured"], "formula_static": f["static"], "formula_linear": f["linear"],
                        "measured_over_formula": m["measured"] / f["static"]}
        res["sets"][name] = {"gains": {g: v.tolist() for g, v in gs[name].as_dict().items()}, "measured": meas,
                             "formula": form, "compare": cmp}
    if "nominal" in res["sets"] and "contact" in res["sets"]:
        a, b = res["sets"]["contact"]["compare"], res["sets"]["nominal"]["compare"]
        res["contact_over_nominal"] = {k: {"measured": a[k]["measured"] / b[k]["measured"],
                                           "formula": a[k]["formula_static"] / b[k]["formula_static"]} for k in a}
    res["cpu_s"] = time.process_time() - t0
    if json_path:
        Path(json_path).write_text(json.dumps(res, indent=1))
    return res


def table(res: dict) -> list[str]:
    """The figures as text lines (what the command prints)."""
    lines = []
    for name, s in res["sets"].items():
        for k, v in s["compare"].items():
            unit = "N/m" if k == "hand" else "Nm/rad"
            lines.append(f"{name:8s} {k:8s} measured {v['measured']:9.2f} {unit:6s} formula {v['formula_static']:9.2f}"
                         f"  measured/formula {v['measured_over_formula']:.4f}")
    for k, v in (res.get("contact_over_nominal") or {}).items():
        lines.append(f"contact/nominal {k:8s} measured {v['measured']:.4f}  formula {v['formula']:.4f}")
    return lines


def add_parser(sub) -> None:
    """The ``stiffness`` subcommand of ``umvic_bench``."""
    p = sub.add_parser("stiffness", help="static link stiffness per joint and at the hand, measured in the simulator "
                                         "beside the formula, nominal and contact gain sets")
    p.add_argument("--json", help="write the figures to this file")
    p.add_argument("--params", help="controller parameter file (default: config/umvic.yaml)")
    p.add_argument("--sets", default="nominal,contact", help="comma-separated: nominal, contact")
    p.add_argument("--joints", default=",".join(DEFAULT_JOINTS), help="comma-separated joints to load")
    p.add_argument("--pose", help="hold pose, comma-separated rad in model order (default: the phri contact pose)")

    def _run(a) -> int:
        pose = tuple(float(x) for x in a.pose.split(",")) if a.pose else None
        res = run(a.json, a.params, tuple(a.sets.split(",")), tuple(a.joints.split(",")), pose)
        print("\n".join(table(res)))
        return 0

    p.set_defaults(func=_run)
