"""The switching conversion (26)/(30), (34), (35) with tau_C0 and Appendix B switches: safety at
rest with sensor noise (the a_vs = 0 hazard of the design note), and refusals."""

from __future__ import annotations

import numpy as np
import pytest

from plant import SpongPlant
from test_umvic_law import Q0, params

import umvic_ros.control.umvic as U
from umvic_ros.control.interface import MeasuredState, Reference, make_controller
from umvic_ros.model import ArmModel

DT = 5e-4


@pytest.fixture(scope="module")
def model():
    return ArmModel()


def rest_with_noise(model, T=2.0, sq=1e-4, sv=1e-3, seed=0, **umvic):
    """Hold q_d = Q0 from the static equilibrium, measurements with white noise (sq rad, sv rad/s).
    Returns (max |q - Q0|, max |tau_law|, steps clamped at tau_max, last record)."""
    rng = np.random.default_rng(seed)
    plant = SpongPlant(model, dt=DT, substeps=1)
    law = make_controller("umvic", model, params(**umvic))
    x = plant.at_rest(Q0)
    ref = Reference(Q0.copy(), np.zeros(7), np.zeros(7), np.zeros(7), np.zeros(7))
    law.reset(0.0, x.measured())
    tau_max = model.sea.tau_max
    dev = tau_law = 0.0
    n_sat = 0
    t = 0.0
    for _ in range(int(round(T / DT))):
        m = MeasuredState(x.q + rng.normal(0, sq, 7), x.dq + rng.normal(0, sv, 7),
                          x.theta + rng.normal(0, sq, 7), x.dtheta + rng.normal(0, sv, 7))
        out = law.step(t, m, ref)
        tau = np.clip(out.tau, -tau_max, tau_max)
        n_sat += bool(np.any(tau != out.tau))
        tau_law = max(tau_law, float(np.abs(out.tau).max()))
        x = plant.step(x, tau)
        t += DT
        dev = max(dev, float(np.abs(x.q - Q0).max()))
    return dev, tau_law, n_sat, out.record


@pytest.mark.parametrize("conversion", ["switching", "linear_c0"])
@pytest.mark.parametrize("eps", [1e-9, 3e-3])
def test_switching_safe_at_rest_with_noise(model, conversion, eps):
    """The offered mode (a_vs = 1): at rest at a non-zero pose with noise it stays put (measured
    0.07-0.14 mrad, the noise-driven wander) and never saturates, including when the a_v0 branch
    (30, 34, 35, tau_C0 from filtered derivatives) is active (eps at the noise level: ~70 % of steps)."""
    dev, tau_law, n_sat, rec = rest_with_noise(model, conversion=conversion, eps_switch=eps)
    assert dev < 0.5e-3 and n_sat == 0 and tau_law < 40.0, (dev, tau_law, n_sat)
    assert rec["n_a_vs0"] == 0
    if eps > 1e-6:
        assert rec["n_a_v0"] > 100  # the a_v0 branch was exercised


def test_appendix_b_a_vs_is_refused_with_the_measured_reason(model, monkeypatch):
    with pytest.raises(ValueError, match="appendix_b' is refused"):
        make_controller("umvic", model, params(conversion="switching", a_vs="appendix_b"))
    # the measurement behind the refusal: a_vs drops on noise, the law asks for ~290 Nm
    monkeypatch.setattr(U, "ALLOW_A_VS_DROP", True)
    dev, tau_law, n_sat, rec = rest_with_noise(model, conversion="switching", a_vs="appendix_b", eps_switch=1e-3)
    assert rec["n_a_vs0"] > 0 and n_sat == rec["n_a_vs0"]
    assert tau_law > 200.0 and dev > 2e-3, (tau_law, dev)


def test_nonlinear_spring_with_switching_records_a_vc(model):
    """Cubic spring + switching: (39) with a_vc of (51) (test/test_switching_nonlinear.py)."""
    law = make_controller("umvic", model, params(conversion="switching", spring={"type": "cubic", "K3": [1.0] * 7}))
    assert law.record["a_vc"] == 1.0 and law.record["n_a_vc0"] == 0


def test_switching_noise_free_rest_uses_a_v0_and_holds(model):
    """Noise-free static equilibrium: th' = 0 exactly, so a_v0 = 1 (eq. 30 branch), a_a1 = 0, a_vs = 1."""
    dev, tau_law, n_sat, rec = rest_with_noise(model, T=0.5, sq=0.0, sv=0.0, conversion="switching")
    assert rec["n_a_v0"] == int(round(0.5 / DT)) and rec["n_a_vs0"] == 0
    assert dev < 1e-9
