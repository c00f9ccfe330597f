"""The momentum observer (control/observer.py) on the exact reference plant (test/plant.py).

The plant is driven by a motor PD about a moving motor reference (free motion, s1/e1/w1
sinusoids of 0.05 rad at 0.5 Hz) and, from t = T_ON, a constant hand force F (tau_e = J(q)^T F,
re-evaluated every step). What Baxter's effort reports, K (th - q), is the observer's tau_s.

* free motion: r stays below 0.02 Nm per joint (the discretisation; no noise here);
* without the damping term the left-out D (th' - q') shows as a bias (> 0.002 Nm);
* r' = K_O (tau_e - r): after the step r reaches 63 % of J^T F within 1 / K_O + 2 samples,
  steady r = J^T F and the hand force = F within 1 % (the DLS damping biases it by < 0.2 %);
* a gap longer than 1 / K_O restarts it (r = 0 there, counted), then it converges again.
"""

import numpy as np
import pytest

from plant import SpongPlant
from umvic_ros.control.observer import MomentumObserver, ObserverConfig
from umvic_ros.model import ArmModel
from umvic_ros.params import ConfigError, load_config

DT = 5e-4
Q0 = np.array([0.0, 0.78, 0.0, 0.68, 0.0, 0.3, 0.0])
#: a 15 N push along the hand's direction of motion on the worlds' path (bench/stiffness.py)
F_PUSH = 15.0 * np.array([0.6913, 0.6913, 0.2102])


@pytest.fixture(scope="module")
def arm():
    return ArmModel()


def _run(arm, K_O, T, F=None, t_on=0.3, damping=True, gap_at=None):
    plant = SpongPlant(arm, dt=DT, substeps=2)
    x = plant.at_rest(Q0)
    obs = MomentumObserver(arm, ObserverConfig(K_O=K_O, spring_damping=damping))
    obs.reset()
    K = plant.K
    th_ref0 = x.theta.copy()
    rows, t_last = [], None
    for k in range(int(round(T / DT))):
        t = k * DT
        tau_e = np.zeros(7)
        if F is not None and t >= t_on:
            tau_e = arm.frame_jacobian(x.q, "left_hand")[:3].T @ F
        if gap_at is None or not gap_at[0] <= t < gap_at[1]:  # states inside the gap are lost
            r, w = obs.update(0.0 if t_last is None else t - t_last, x.q, x.dq, K * (x.theta - x.q), x.dtheta)
            t_last = t
            rows.append((t, r.copy(), w.copy(), tau_e.copy()))
        ref = th_ref0 + 0.05 * np.sin(2 * np.pi * 0.5 * t) * np.array([0, 1, 0, 1, 0, 1, 0])
        tau_m = K * (x.theta - x.q) + 200.0 * (ref - x.theta) - 10.0 * x.dtheta
        x = plant.step(x, tau_m, tau_e)
    t, r, w, te = (np.array(c) for c in zip(*rows))
    return t, r, w, te, obs


def test_free_motion_residual_is_small(arm):
    _, r, w, _, _ = _run(arm, 100.0, 1.0)
    assert np.abs(r).max() < 0.02
    assert np.abs(w[:, :3]).max() < 0.1


def test_free_motion_without_damping_term_shows_the_D_bias(arm):
    _, r, _, _, _ = _run(arm, 100.0, 1.0, damping=False)
    assert np.abs(r).max() > 0.002


def test_push_first_order_response_and_steady_wrench(arm):
    K_O = 100.0
    t, r, w, te, _ = _run(arm, K_O, 0.8, F=F_PUSH, t_on=0.3)
    i_on = int(np.searchsorted(t, 0.3))
    j = 3  # e1
    reach = np.flatnonzero(r[i_on:, j] / te[i_on:, j] >= 1 - np.exp(-1.0))
    assert reach.size and reach[0] * DT <= 1.0 / K_O + 2 * DT
    tail = t >= 0.7
    np.testing.assert_allclose(r[tail].mean(0), te[tail].mean(0), atol=0.01 * np.abs(te[tail]).max())
    err = np.linalg.norm(w[tail, :3].mean(0) - F_PUSH) / np.linalg.norm(F_PUSH)
    assert err < 0.01


def test_gap_restarts_the_observer_and_it_converges_again(arm):
    t, r, w, te, obs = _run(arm, 100.0, 1.0, F=F_PUSH, t_on=0.3, gap_at=(0.5, 0.52))
    assert obs.restarts == 1
    k = int(np.searchsorted(t, 0.52))
    assert np.all(r[k] == 0.0)  # restarted at the first state after the gap
    tail = t >= 0.9
    err = np.linalg.norm(w[tail, :3].mean(0) - F_PUSH) / np.linalg.norm(F_PUSH)
    assert err < 0.01


def test_observer_section_refusals(arm):
    ok = load_config({"observer": {"K_O": 50.0, "frame": "left_wrist"}}, arm, partial=True).observer
    assert ok == ObserverConfig(50.0, True, "left_wrist", 1e-4)
    for bad, match in (({"K_O": 0.0}, r"observer\.K_O: 0 outside"), ({"K_O": 5000.0}, r"observer\.K_O"),
                       ({"spring_damping": 1}, r"observer\.spring_damping: 1 is not a bool"),
                       ({"dls_damping": -1.0}, r"observer\.dls_damping"), ({"oops": 1}, r"observer\.oops: unknown")):
        with pytest.raises(ConfigError, match=match):
            load_config({"observer": bad}, arm, partial=True)
    on = {"wrench_source": "observer", "K_PJ_contact": [50.0, 10.0]}
    with pytest.raises(ConfigError, match=r"observer\.frame: 'nope' is not a frame"):
        load_config({"trigger": on, "observer": {"frame": "nope"}}, arm, partial=True)
    # a frame the trigger does not use (wrench_source: topic) is not looked up: another arm's file
    assert load_config({"observer": {"frame": "nope"}}, arm, partial=True).observer.frame == "nope"
    with pytest.raises(ConfigError, match=r"observer\.K_O = 3000 rad/s exceeds loop\.rate_hz = 2000"):
        load_config({"trigger": {"wrench_source": "observer", "K_PJ_contact": [50.0, 10.0]},
                     "observer": {"K_O": 3000.0}}, arm, partial=True)
