"""ROS-free closed loop: the UMVIC law on the 7-joint plant (test/plant.py, RK4, 2 kHz ZOH).

Reference (paper Figs. 3-6 idea): sinusoids on s1 and e1, a ramp on w1, the other joints hold,
around a pose with |g_s1| <= 40 Nm; the command is clamped to Baxter's limits exactly as the node
does (np.clip to model.sea.tau_max). Lockstep, deterministic.
"""

from __future__ import annotations

import numpy as np
import pytest

from plant import SpongPlant
from test_umvic_law import K_DJ, K_DM, K_PJ, K_PM, Q0

from umvic_ros.params import build_controller
from umvic_ros.control.trajectory import PatternTrajectory
from umvic_ros.model import ArmModel

DT = 5e-4


@pytest.fixture(scope="module")
def model():
    return ArmModel()


def reference(model, period: float):
    """s1: 0.15 rad, e1: 0.3 rad sinusoids of the given period; w1 ramps by +0.4 rad in 3 s."""
    A = np.zeros(7)
    A[1], A[3] = 0.15, 0.3
    T = np.full(7, 10.0)
    T[1] = T[3] = period
    R = Q0.copy()
    R[5] += 0.4
    return PatternTrajectory(Q0, 0.0, pattern=["hold", "sinusoid", "hold", "sinusoid", "hold", "ramp", "hold"],
                             settle_time=0.5, amplitude=A, period=T, fade_in=1.0, ramp_to=R,
                             ramp_duration=np.full(7, 3.0), joint_names=model.joint_names)


#: the options these tests were made with: the sign_l1 PSS and the pre-tank store (from 0 J, its
#: bound inf then, never reached at 1e9 J). The energy tank: test/test_umvic_tank.py
LEGACY = {"pss_distribution": "sign_l1", "tank_ledger": "legacy", "E_psi0": 0.0, "E_psi_max": 1e9}


def params(initial_scale=1.0, **umvic):
    return {"gains": {"K_PM": K_PM.tolist(), "K_DM": K_DM.tolist(), "K_PJ": K_PJ.tolist(), "K_DJ": K_DJ.tolist(),
                      "ramp_time": 1.0, "initial_scale": initial_scale, "rest_error": 1e-3},
            "umvic": {**LEGACY, **umvic}}


def run(model, name, period, T_end, **kw):
    """Closed loop; returns per-step arrays: error q_d - q, record scalars, clamp count."""
    plant = SpongPlant(model, dt=DT, substeps=1)
    traj = reference(model, period)
    law = build_controller(name, model, params(**kw))
    x = plant.at_rest(Q0)
    law.reset(0.0, x.measured())
    tau_max = model.sea.tau_max
    keys = ("V", "E_psi", "E_deficit", "E_released", "p_sse", "p_sl")
    err, rec, n_sat = [], [], 0
    t = 0.0
    for _ in range(int(round(T_end / DT))):
        ref = traj.sample(t)
        out = law.step(t, x.measured(), ref)
        tau = np.clip(out.tau, -tau_max, tau_max)
        n_sat += bool(np.any(tau != out.tau))
        err.append(ref.q - x.q)
        rec.append([out.record[k] for k in keys])
        x = plant.step(x, tau)
        law.prepare(t + DT, traj.sample(t + DT))  # as the node does after publishing
        t += DT
    return np.array(err), dict(zip(keys, np.array(rec).T)), n_sat, out.record


def test_umvic_tracks_slow_sinusoid_bounded(model):
    err, rec, n_sat, last = run(model, "umvic", period=8.0, T_end=8.0)
    assert np.all(np.isfinite(err))
    e = err[int(1.0 / DT):]
    rms = np.sqrt((e**2).mean(axis=0))
    # Measured (2 kHz, sign_l1, p_d = 0.2 tau_max), over 1-8 s: rms s1 1.2-2.7, e1 0.8-1.9 mrad,
    # max over joints 8-14 mrad. The spread is real: the bounded PSS is bang-bang where th_e'
    # crosses zero, so the loop amplifies rounding: a 1e-12 rad change of the start pose (or a
    # reordering of floating-point sums) moves these figures within that range. Bounds allow it.
    assert rms[1] < 4e-3 and rms[3] < 4e-3, rms
    assert np.abs(e).max() < 25e-3, np.abs(e).max(axis=0)
    assert n_sat == 0
    assert 0.5 < last["pss_delivered_frac"] <= 1.0
    assert last["n_pss_clamp_steps"] > 0  # the bound is active: the ledger below is not vacuous


@pytest.mark.parametrize("E_psi0, distribution", [(0.0, "sign_l1"), (5.0, "sign_l1"), (0.0, "min_norm_reg")])
def test_store_ledger_non_increasing(model, E_psi0, distribution):
    """tau_e = 0: V + E_psi - E_deficit never rises by more than 1e-9 J per step (measured 2e-20 J:
    the trapezoid store rule of umvic.py), through a bring-up gain ramp (eq. 38) and the motion.
    With a 5 J initial store it never empties: V + E_psi itself is non-increasing."""
    err, rec, n_sat, last = run(model, "umvic", period=8.0, T_end=5.0, initial_scale=0.5, E_psi0=E_psi0,
                                pss_distribution=distribution)
    ledger = rec["V"] + rec["E_psi"] - rec["E_deficit"]
    rise = np.diff(ledger)
    assert rise.max() < 1e-9, (rise.max(), int(rise.argmax()))
    assert ledger[-1] < ledger[0]
    if E_psi0 > 0.0:
        assert rec["E_deficit"][-1] == 0.0 and rec["E_psi"].min() > 0.0
        assert np.diff(rec["V"] + rec["E_psi"]).max() < 1e-9
    else:
        assert rec["E_deficit"][-1] > 0.0  # the empty store is reported, not hidden
    assert last["store_empty_steps"] == (0 if E_psi0 else last["store_empty_steps"])


@pytest.mark.parametrize("name", ["motor_pd", "umvic_full_model"])
def test_comparators_track_slow_sinusoid(model, name):
    """Bounded and tracking (measured over 1-6 s: motor_pd rms s1 5.1, e1 1.8 mrad, max 20 mrad; umvic_full_model
    max error 12 mrad); the comparison itself is in the closing note, not asserted here."""
    err, rec, n_sat, last = run(model, name, period=8.0, T_end=6.0)
    e = err[int(1.0 / DT):]
    rms = np.sqrt((e**2).mean(axis=0))
    assert rms[1] < 8e-3 and rms[3] < 8e-3, rms
    assert np.abs(e).max() < 30e-3
    assert n_sat == 0


def test_contact_gain_drop_and_restore_keep_the_ledger(model):
    """VI.C-style: K_PJ of e1, w1 dropped abruptly at 2.5 s (released energy accounted, V falls),
    restored by a ramp (eq. 38) from 3.0 s while the arm moves: V + E_psi - E_deficit still never
    rises by more than 1e-9 J per step."""
    plant = SpongPlant(model, dt=DT, substeps=1)
    traj = reference(model, 8.0)
    law = build_controller("umvic", model, params())
    x = plant.at_rest(Q0)
    law.reset(0.0, x.measured())
    tau_max = model.sea.tau_max
    nominal = K_PJ.copy()
    contact = K_PJ.copy()
    contact[[3, 5]] = [50.0, 20.0]
    ledger, K_e1 = [], []
    t = 0.0
    for k in range(int(round(4.5 / DT))):
        if k == int(2.5 / DT):
            law.set_gain_targets({"K_PJ": contact}, t)
        if k == int(3.0 / DT):
            law.set_gain_targets({"K_PJ": nominal}, t)
        out = law.step(t, x.measured(), traj.sample(t))
        r = out.record
        ledger.append(r["V"] + r["E_psi"] - r["E_deficit"])
        K_e1.append(float(r["K_PJ"][3]))
        x = plant.step(x, np.clip(out.tau, -tau_max, tau_max))
        t += DT
    ledger, K_e1 = np.array(ledger), np.array(K_e1)
    assert K_e1[int(2.6 / DT)] == 50.0 and K_e1[-1] == pytest.approx(150.0)
    assert 50.0 < K_e1[int(3.5 / DT)] < 150.0  # ramping back
    assert r["E_released"] > 0.0
    assert np.diff(ledger).max() < 1e-9
