"""A synthetic run bag with every topic of umvic_ros.nodes.topics and known numbers, written
with umvic_ros.bags (for the metrics and plot tests; no ROS graph, no simulator)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from umvic_ros.bags import BagWriter
from umvic_ros.bags import messages as bm
from umvic_ros.runtime import topics as T

JOINTS = ("left_s0", "left_s1", "left_e0", "left_e1", "left_w0", "left_w1", "left_w2")
TAU_MAX = np.array([50.0, 50, 50, 50, 15, 15, 15])
P_D = np.array([5.0, 5, 5, 5, 2, 2, 2])


@dataclass(frozen=True)
class Synthetic:
    """What the synthetic bag holds, for assertions."""

    rate_hz: float
    duration_s: float
    steps: int
    err_amp: np.ndarray            # per joint amplitude of the sinusoidal tracking error (rad)
    saturated: np.ndarray          # per joint samples with |tau_law| > tau_max
    max_tau_law: np.ndarray        # per joint max |law output|
    contact: tuple[float, float]   # contact interval (s)
    force: float                   # contact force (N)
    threshold: float               # trigger threshold (N)
    chatter: float                 # +- amplitude of the sample-to-sample alternation on w2's command (Nm)
    drop_step: float               # step of e1's command at the K_PJ drop (Nm)


def write_run_bag(path, *, rate_hz=400.0, duration_s=3.0, drop_every=0) -> Synthetic:
    """Write the bag; ``drop_every`` > 0 leaves out every k-th torque_command (a lossy run)."""
    n = len(JOINTS)
    steps = int(round(rate_hz * duration_s))
    t = np.arange(steps) / rate_hz
    err_amp = np.linspace(0.001, 0.007, n)
    q_d = 0.3 * np.sin(2 * np.pi * 0.5 * t)[:, None] * np.ones(n)
    q = q_d + err_amp * np.sin(2 * np.pi * 5.0 * t)[:, None]       # whole periods over the run
    tau_law = 1.2 * TAU_MAX * np.sin(2 * np.pi * 1.0 * t)[:, None] * np.linspace(0.5, 1.0, n)
    tau = np.clip(tau_law, -TAU_MAX, TAU_MAX)
    contact = (1.0, 1.8)
    in_contact = (t >= contact[0]) & (t < contact[1])
    force = 15.0
    threshold = 8.0
    k_pj = np.tile(np.full(n, 400.0), (steps, 1))
    k_pj[in_contact, 3] = 50.0
    k_pj[in_contact, 5] = 20.0
    # the command sent: the clamped law torque, w2 alternating +-chatter from sample to sample, e1
    # stepping by drop_step where K_PJ drops (the abrupt decrease of contact, reported apart) and keeping it
    chatter, drop_step = 0.25, 4.0
    cmd = tau.copy()
    cmd[:, 6] += chatter * np.where(np.arange(steps) % 2 == 0, 1.0, -1.0)
    cmd[t >= contact[0], 3] += drop_step
    meta = {
        "experiment": "synthetic", "world": "free", "world_hash": "0" * 64, "controller": "umvic",
        "mode": "lockstep", "joints": list(JOINTS), "tau_max": TAU_MAX.tolist(),
        "controller_node": "umvic_controller", "duration_s": duration_s,
        "trigger_joints": ["left_e1", "left_w1"],
    }
    gain_names = [f"{j}/{g}" for j in JOINTS for g in T.GAIN_NAMES]
    mode = T.LOCKSTEP
    with BagWriter(path, custom_data=meta) as bag:
        for spec in T.ALL_TOPICS:
            bag.add_topic(spec.resolved(), spec.type_name, T.qos_fields(spec, mode))
        for k in range(steps):
            tk = float(t[k])
            ns = int(round(tk * 1e9)) + 1
            bag.write("/clock", ns, bm.clock(tk))
            bag.write("/joint_states", ns, bm.joint_state(tk, JOINTS, q[k], np.zeros(n), np.zeros(n)))
            bag.write("/motor_states", ns, bm.joint_state(tk, JOINTS, q[k], np.zeros(n), tau[k]))
            f = [0.0, force if in_contact[k] else 0.0, 0.0]
            bag.write("/wrench", ns, bm.wrench(tk, f))
            if not (drop_every and k % drop_every == 0):
                bag.write("/torque_command", ns, bm.float_array(tau[k]))
            bag.write("/torque_command_stamped", ns, bm.joint_state(tk, JOINTS, q[k], np.zeros(n), cmd[k]))
            flags = (np.abs(tau_law[k]) > TAU_MAX).astype(float)
            bag.write("/umvic_controller/tau", ns, bm.joint_state(tk, JOINTS, tau[k], flags, tau_law[k]))
            bag.write("/umvic_controller/q_d", ns, bm.joint_state(tk, JOINTS, q_d[k]))
            bag.write("/umvic_controller/theta_d", ns, bm.joint_state(tk, JOINTS, q_d[k] + 0.01))
            tau_pss = P_D * np.sin(2 * np.pi * 2.0 * t[k]) * 0.8
            bag.write("/umvic_controller/tau_pss", ns, bm.joint_state(tk, JOINTS, P_D, np.zeros(n), tau_pss))
            gains = np.array([[1000.0, 10.0, k_pj[k, i], 5.0] for i in range(n)]).reshape(-1)
            bag.write("/umvic_controller/gains", ns, bm.joint_state(tk, gain_names, gains))
            ev = {"tank_on": 1.0, "V": 0.5 + 0.1 * np.sin(tk), "E_psi": 1.0 - 0.1 * tk, "p_sse": 0.1, "gamma": 1.0,
                  "pss_delivered_frac": 0.97, "store_empty_steps": 2.0 if tk > 2 else 0.0,
                  "floor_steps": 3.0 if tk > 2 else 0.0, "E_psi_min": 1.0 - 0.1 * tk, "E_in_diss": 0.2 * tk,
                  "E_in_shaping": 0.05 * tk, "E_out_shaping": 0.35 * tk, "E_released": 0.01 if tk >= 1.0 else 0.0}
            energy = [ev.get(name, 0.0) for name in T.ENERGY_NAMES]
            bag.write("/umvic_controller/energy", ns, bm.joint_state(tk, T.ENERGY_NAMES, energy))
            fn = force if in_contact[k] else 0.0
            contact_v = [float(in_contact[k]), fn, threshold, 0.8 * threshold, 60, 60 / rate_hz,
                         1.0 if tk >= contact[0] else 0.0]
            bag.write("/umvic_controller/contact", ns, bm.joint_state(tk, T.CONTACT_NAMES, contact_v))
            timing = [1 / rate_hz, 1e-4, 1e-4, 0.0, 0, k + 1, 0]
            bag.write("/umvic_controller/timing", ns, bm.joint_state(tk, T.TIMING_NAMES, timing))
        bag.write("/sim/events", 1, bm.string('{"contact": false}'))
    return Synthetic(
        rate_hz=rate_hz, duration_s=duration_s, steps=steps, err_amp=err_amp,
        saturated=(np.abs(tau_law) > TAU_MAX).sum(axis=0), max_tau_law=np.abs(tau_law).max(axis=0),
        contact=contact, force=force, threshold=threshold, chatter=chatter, drop_step=drop_step,
    )
