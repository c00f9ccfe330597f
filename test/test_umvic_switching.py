"""The switching conversion (26)/(30), (34), (35) with tau_C0 and Appendix B switches: safety at
rest with sensor noise (the a_vs = 0 hazard of the design note), and refusals."""

from __future__ import annotations

import numpy as np
import pytest

from plant import SpongPlant
from test_umvic_law import Q0, params

import umvic_ros.control.umvic.law as U
from umvic_ros.control.interface import MeasuredState, Reference
from umvic_ros.params import build_controller
from umvic_ros.model import ArmModel

DT = 5e-4


@pytest.fixture(scope="module")
def model():
    return ArmModel()


#: the simulator worlds' sensors (config/worlds/free.yaml): 14-bit position quantisation, 0.002 rad/s velocity noise
WORLD_QUANT, WORLD_SV = 2.0 * np.pi / 16384, 0.002


def run_loop(model, law, plant, x, ref_at, T, sq=0.0, sv=0.0, seed=0, quant=0.0):
    """Lockstep closed loop at DT: measurements with white noise (sq rad on q, th; sv rad/s on q', th')
    and positions rounded to multiples of ``quant`` rad, the command clamped to Baxter's limits as
    the node does. Returns per-step arrays: ``err``
    (q_d - q after the step), ``tau`` (the law's torque, before the clamp), ``a_v0``, ``a_vc`` (switching
    conversions, else empty), ``sat`` (clamped steps), and ``last`` (the final record)."""
    rng = np.random.default_rng(seed)
    tau_max = model.sea.tau_max
    law.reset(0.0, x.measured())
    sd = getattr(law.conversion, "state_dependent", False)
    err, taus, a_v0, a_vc, sat = [], [], [], [], []
    t = 0.0
    for _ in range(int(round(T / DT))):
        ref = ref_at(t)
        m = MeasuredState(x.q + rng.normal(0, sq, 7), x.dq + rng.normal(0, sv, 7),
                          x.theta + rng.normal(0, sq, 7), x.dtheta + rng.normal(0, sv, 7)) if sq or sv \
            else x.measured()
        if quant:
            m.q[:] = np.round(m.q / quant) * quant
            m.theta[:] = np.round(m.theta / quant) * quant
        out = law.step(t, m, ref)
        tau = np.clip(out.tau, -tau_max, tau_max)
        sat.append(bool(np.any(tau != out.tau)))
        taus.append(out.tau.copy())
        if sd:
            a_v0.append(out.record["a_v0"])
            a_vc.append(out.record["a_vc"])
        x = plant.step(x, tau)
        t += DT
        err.append(ref_at(t).q - x.q)
    return {"err": np.array(err), "tau": np.array(taus), "a_v0": np.array(a_v0), "a_vc": np.array(a_vc),
            "sat": np.array(sat), "last": out.record, "x": x}


def rest_with_noise(model, T=2.0, sq=1e-4, sv=1e-3, seed=0, plant=None, quant=0.0, **umvic):
    """Hold q_d = Q0 from the static equilibrium, measurements with white noise (sq rad, sv rad/s),
    positions quantised to ``quant`` rad. Returns (max |q - Q0|, max |tau_law|, steps clamped at
    tau_max, last record)."""
    plant = plant or SpongPlant(model, dt=DT, substeps=1)
    law = build_controller("umvic", model, params(**umvic))
    ref = Reference(Q0.copy(), np.zeros(7), np.zeros(7), np.zeros(7), np.zeros(7))
    r = run_loop(model, law, plant, plant.at_rest(Q0), lambda t: ref, T, sq, sv, seed, quant)
    return float(np.abs(r["err"]).max()), float(np.abs(r["tau"]).max()), int(r["sat"].sum()), r["last"]


@pytest.mark.parametrize("conversion", ["switching", "linear_c0"])
@pytest.mark.parametrize("eps", [1e-9, 3e-3])
def test_switching_safe_at_rest_with_noise(model, conversion, eps):
    """The offered mode (a_vs = 1): at rest at a non-zero pose with noise it stays put (measured
    0.07-0.09 mrad, the noise-driven wander; max |tau| 35.3-35.7 Nm) and never saturates, including
    when the a_v0 branch (30, 34, 35, tau_C0 from filtered derivatives, its power in p_ss) is active
    (eps at the noise level: on 55-61 % of steps)."""
    dev, tau_law, n_sat, rec = rest_with_noise(model, conversion=conversion, eps_switch=eps)
    assert dev < 0.5e-3 and n_sat == 0 and tau_law < 40.0, (dev, tau_law, n_sat)
    assert rec["n_a_vs0"] == 0
    if eps > 1e-6:
        assert rec["n_a_v0"] > 100  # the a_v0 branch was exercised


def test_appendix_b_a_vs_is_refused_with_the_measured_reason(model, monkeypatch):
    with pytest.raises(ValueError, match="appendix_b' is refused"):
        build_controller("umvic", model, params(conversion="switching", a_vs="appendix_b"))
    # the measurement behind the refusal: a_vs drops on noise, the law asks for ~290 Nm
    monkeypatch.setattr(U, "ALLOW_A_VS_DROP", True)
    dev, tau_law, n_sat, rec = rest_with_noise(model, conversion="switching", a_vs="appendix_b", eps_switch=1e-3)
    assert rec["n_a_vs0"] > 0 and n_sat == rec["n_a_vs0"]
    assert tau_law > 200.0 and dev > 2e-3, (tau_law, dev)


def test_nonlinear_spring_with_switching_records_a_vc(model):
    """Cubic spring + switching: (39) with a_vc of (51) (test/test_switching_nonlinear.py)."""
    law = build_controller("umvic", model, params(conversion="switching", spring={"type": "cubic", "K3": [1.0] * 7}))
    assert law.record["a_vc"] == 1.0 and law.record["n_a_vc0"] == 0


def test_switching_noise_free_rest_uses_a_v0_and_holds(model):
    """Noise-free static equilibrium: th' = 0 exactly, so a_v0 = 1 (eq. 30 branch), a_a1 = 0, a_vs = 1."""
    dev, tau_law, n_sat, rec = rest_with_noise(model, T=0.5, sq=0.0, sv=0.0, conversion="switching")
    assert rec["n_a_v0"] == int(round(0.5 / DT)) and rec["n_a_vs0"] == 0
    assert dev < 1e-9
