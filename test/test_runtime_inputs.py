"""The loop's inputs: messages -> samples, joint-name matching, the wrench guard and the spring-torque
motor estimate (runtime/inputs.py, nodes/msgs.py)."""

import math

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState

from umvic_ros.nodes.msgs import fill_joint_state, joint_sample, wrench_sample
from umvic_ros.runtime.inputs import InputError, InputSync, JointMatcher, SpringTorqueMotorEstimate

JOINTS = ("left_s0", "left_s1", "left_e0", "left_e1", "left_w0", "left_w1", "left_w2")


def joint_state_arrays(msg, matcher, fields=("position", "velocity", "effort")):
    """The configured entries of a JointState's fields, through its sample."""
    s = joint_sample(msg)
    return matcher.take(s.name, [getattr(s, f) for f in fields], fields)


def js(names, pos, vel=None, eff=None):
    m = JointState()
    fill_joint_state(m, names, pos, vel, eff)
    return m


def test_permuted_and_extra_names_give_configured_order():
    m = JointMatcher(JOINTS)
    vals = {j: float(i) + 0.5 for i, j in enumerate(JOINTS)}
    names = ["head_pan", "right_s0"] + list(reversed(JOINTS)) + ["torso_t0"]
    pos = [99.0, 98.0] + [vals[j] for j in reversed(JOINTS)] + [97.0]
    q, dq, e = joint_state_arrays(js(names, pos, [2 * p for p in pos], [3 * p for p in pos]), m)
    np.testing.assert_array_equal(q, [vals[j] for j in JOINTS])
    np.testing.assert_array_equal(dq, 2 * q)
    np.testing.assert_array_equal(e, 3 * q)


def test_extra_names_may_be_duplicated_and_nonfinite():
    m = JointMatcher(JOINTS)
    names = list(JOINTS) + ["head_pan", "head_pan"]
    q, = joint_state_arrays(js(names, list(range(7)) + [math.nan, math.inf]), m, ("position",))
    np.testing.assert_array_equal(q, np.arange(7.0))


@pytest.mark.parametrize("names, pos, kind, word", [
    (JOINTS[:-1], [0.0] * 6, "missing_joint", "left_w2"),
    (JOINTS + ("left_e1",), [0.0] * 8, "duplicate_joint", "left_e1"),
    (JOINTS, [0.0] * 6, "length", "6 values for 7"),
    (JOINTS, [0.0, 0.0, 0.0, math.nan, 0.0, 0.0, 0.0], "nonfinite", "left_e1"),
])
def test_rejections_name_the_reason(names, pos, kind, word):
    m = JointMatcher(JOINTS)
    msg = JointState()
    msg.name = list(names)
    msg.position = pos
    with pytest.raises(InputError, match=word) as e:
        joint_state_arrays(msg, m, ("position",))
    assert e.value.kind == kind


def test_fill_never_leaves_empty_arrays_and_wrench():
    m = js(JOINTS, np.ones(7))
    assert len(m.velocity) == 7 and len(m.effort) == 7
    w = WrenchStamped()
    w.wrench.force.x, w.wrench.torque.z = 1.5, -2.0
    counts = {}
    sync = InputSync(JointMatcher(JOINTS), lambda k: counts.__setitem__(k, counts.get(k, 0) + 1))
    assert sync.wrench(wrench_sample(w), 500.0)
    np.testing.assert_array_equal(sync.wr["w"], [1.5, 0, 0, 0, 0, -2.0])
    w.wrench.force.y = math.nan
    w.header.stamp.nanosec = 1
    assert sync.wrench(wrench_sample(w), 500.0)
    assert sync.wr["w"] is None and counts == {"wrench.wrench_nonfinite": 1}
    w.wrench.force.y = 600.0
    w.header.stamp.nanosec = 2
    sync.wrench(wrench_sample(w), 500.0)
    assert sync.wr["w"] is None and counts["wrench.wrench_too_large"] == 1


def run_filter(est, K, sigma_tau, A=0.01, f=2.0, dt=5e-4, T=3.0, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, T, dt)
    q = 0.3 * np.sin(2 * np.pi * 0.5 * t)
    dq = 0.3 * 2 * np.pi * 0.5 * np.cos(2 * np.pi * 0.5 * t)
    err_th, err_dth = [], []
    for k, tk in enumerate(t):
        delta = A * np.sin(2 * np.pi * f * tk) * np.ones_like(K)
        ddelta = A * 2 * np.pi * f * np.cos(2 * np.pi * f * tk) * np.ones_like(K)
        tau = K * delta + rng.normal(0.0, sigma_tau, K.shape)
        th, dth = est.update(tk, q[k] * np.ones_like(K), dq[k] * np.ones_like(K), tau)
        err_th.append(th - (q[k] + delta))
        err_dth.append(dth - (dq[k] + ddelta))
    skip = int(0.1 / dt)  # filter settling (T_f = 3 ms)
    return np.array(err_th)[skip:], np.array(err_dth)[skip:]


def test_spring_torque_estimate_lag_without_noise():
    K = np.array([843.0, 250.0])
    est = SpringTorqueMotorEstimate(K, cutoff_hz=50.0)
    e_th, e_dth = run_filter(est, K, 0.0)
    assert np.abs(e_th).max() < 1e-15  # th = q + tau_s / K is exact
    # first-order lag: amplitude error of a 2 Hz rate through a 50 Hz pole ~ A w f / f_c
    A_w = 0.01 * 2 * np.pi * 2.0
    bound = A_w * math.sin(math.atan(2.0 / 50.0)) * 1.05
    assert np.abs(e_dth).max() < bound
    assert np.abs(e_dth).max() > 0.9 * A_w * math.sin(math.atan(2.0 / 50.0))


@pytest.mark.parametrize("cutoff", [25.0, 50.0, 100.0])
def test_spring_torque_estimate_noise_matches_the_documented_gain(cutoff):
    K = np.array([843.0, 250.0])
    est = SpringTorqueMotorEstimate(K, cutoff_hz=cutoff)
    sigma_tau = 0.1
    _, e_dth = run_filter(est, K, sigma_tau, A=0.0)
    rms = np.sqrt((e_dth ** 2).mean(axis=0))
    expect = est.noise_gain(5e-4) * sigma_tau / K
    np.testing.assert_allclose(rms, expect, rtol=0.08)
    # and the filter does attenuate: the raw difference quotient would give sqrt(2) sigma / dt
    assert np.all(rms < 0.5 * math.sqrt(2) * sigma_tau / K / 5e-4)


def test_spring_torque_estimate_rejects_bad_parameters():
    with pytest.raises(ValueError):
        SpringTorqueMotorEstimate(np.array([843.0, 0.0]), 50.0)
    with pytest.raises(ValueError):
        SpringTorqueMotorEstimate(np.array([843.0]), cutoff_hz=0.0)
