"""The switching conversion with a nonlinear (cubic) spring: (30), (52), (53) with the secant K(t),
tau_C0 (39) and the switch a_vc of (51) (umvic_ros/control/switching.py).

* Appendix C: along a smooth trajectory with exact measured derivatives, the a_v0-branch th_d',
  th_d'' are the time derivatives of th_d, th_d' (the K', K'' terms; fails without them).
* The V' identity of the design note (helpers of test_umvic_law.py) at 100 random states per
  branch: a_v1 (reference-only th_d, exact); a_v0 with a_vc = 1 and with a_vc = 0 (linear_c0), where
  th_d is state-dependent and V uses the law's own th_d, th_d', th_d'' (consistent by the first test).
* Closed loop on a cubic-spring version of test/plant.py's SpongPlant (the plant there is linear):
  a constant q_d under gravity reached to 1e-4 rad; at rest at a non-zero pose with sensor noise.

``python test/test_switching_nonlinear.py`` prints the measurement behind the decision in
switching.py (switch counts, max |tau|, tracking error vs simplified with the same spring).
"""

from __future__ import annotations

import math
import sys

import numpy as np
import pinocchio as pin
import pytest

from plant import PlantState, SpongPlant
from test_umvic_law import AnalyticGains, K_DM, Q0, SineRef, closed_loop_field, lyapunov, make_law, params
from test_umvic_switching import DT, WORLD_QUANT, WORLD_SV, rest_with_noise, run_loop

import umvic_ros.control.umvic.switching as S
from umvic_ros.control.interface import MeasuredState, Reference
from umvic_ros.params import build_controller
from umvic_ros.control.umvic.law import UmvicController
from umvic_ros.control.umvic.reference import SimplifiedConversion
from umvic_ros.model.springs import CubicSpring
from umvic_ros.model import ArmModel

#: hardening (Nm/rad^3, model order): at Q0 (g_s1 = 34 Nm) the cubic term is ~8 Nm of s1's spring torque
K3 = np.array([2e5, 2e5, 2e5, 2e5, 5e4, 5e4, 5e4])
SPRING = {"type": "cubic", "K3": K3.tolist()}


@pytest.fixture(scope="module")
def model():
    return ArmModel()


class CubicSpongPlant(SpongPlant):
    """test/plant.py's integrator with the spring f(delta) = K delta + K3 delta^3 (the sim's
    ``plant.spring_cubic`` law)."""

    def __init__(self, model, K3, **kw):
        super().__init__(model, **kw)
        self.spring = CubicSpring(self.K, np.asarray(K3, float))

    def spring_torque(self, x):
        return self.spring.torque(x.theta - x.q) + self.D * (x.dtheta - x.dq)

    def accelerations(self, q, dq, th, dth, tau_m, tau_e):
        tau_s = self.spring.torque(th - q) + self.D * (dth - dq)
        return pin.aba(self.pm, self.pd, q, dq, tau_s + tau_e), (tau_m - tau_s) / self.J

    def at_rest(self, q):
        pin.computeGeneralizedGravity(self.pm, self.pd, q)
        return PlantState(q.copy(), np.zeros_like(q), q + self.spring.inverse(self.pd.g), np.zeros_like(q))


class Given:
    """Stands in for a TustinDifferentiator: ``update`` returns the value the test sets (exact derivatives)."""

    initialised = True

    def __init__(self, n=7):
        self.v = np.zeros(n)

    def update(self, x, dt):
        return self.v


def give_derivatives(conv):
    conv.ddtheta, conv.d3theta, conv.ddq = Given(), Given(), Given()
    return conv.ddtheta, conv.d3theta, conv.ddq


# ---------------------------------------------------------------- Appendix C (52), (53)
def _conversion_consistency(model, seed=0, n_traj=20):
    """Worst relative mismatch of (th_d' vs d/dt th_d, th_d'' vs d/dt th_d') in the a_v0 branch along
    smooth trajectories q(t), th(t) = q(t) + delta(t) with exact th'', th''', q'' given to the law."""
    rng = np.random.default_rng(seed)
    spring = CubicSpring(model.sea.K, K3)
    worst = [0.0, 0.0]
    for _ in range(n_traj):
        conv = S.SwitchingConversion(model, spring, "switching", "one", 1e6, 100.0)  # eps 1e6: a_v0 always
        ddth_g, d3th_g, ddq_g = give_derivatives(conv)
        ref = SineRef(A=rng.uniform(0.05, 0.3, 7), w=rng.uniform(0.5, 2.5, 7), ph=rng.uniform(0, 6.3, 7))
        A, w, ph = rng.uniform(0.05, 0.3, 7), rng.uniform(0.5, 3.0, 7), rng.uniform(0, 6.3, 7)
        d0, B, v, ps = rng.uniform(-0.05, 0.05, 7), rng.uniform(0.005, 0.03, 7), rng.uniform(1, 5, 7), \
            rng.uniform(0, 6.3, 7)
        t0, h = float(rng.uniform(0, 5)), 1e-3

        def at(t):
            x, y = w * t + ph, v * t + ps
            q = [Q0 + A * np.sin(x), A * w * np.cos(x), -A * w**2 * np.sin(x)]
            d = [d0 + B * np.sin(y), B * v * np.cos(y), -B * v**2 * np.sin(y), -B * v**3 * np.cos(y)]
            d3q = -A * w**3 * np.cos(x)
            ddq_g.v[:] = q[2]
            ddth_g.v[:] = q[2] + d[2]
            d3th_g.v[:] = d3q + d[3]
            conv.evaluate_state(t, ref.sample(t), MeasuredState(q[0], q[1], q[0] + d[0], q[1] + d[1]))
            assert conv.a_v0 == 1.0
            return conv.theta_d.copy(), conv.dtheta_d.copy(), conv.ddtheta_d.copy()

        S_ = [at(t0 + s * h) for s in (-2, -1, 1, 2)]
        th_d, dth_d, ddth_d = at(t0)
        for j, (f, df) in enumerate(((0, dth_d), (1, ddth_d))):
            fd = (S_[0][f] - 8 * S_[1][f] + 8 * S_[2][f] - S_[3][f]) / (12 * h)
            worst[j] = max(worst[j], float(np.abs(fd - df).max() / (1.0 + np.abs(df).max())))
    return worst


def test_appendix_c_derivatives_consistent(model):
    """th_d' of (52) = d/dt th_d of (30), th_d'' of (53) = d/dt th_d' (4th-order differences, h = 1 ms:
    measured worst 4e-10 / 2e-9 relative), with K(t) the secant at the measured deflection."""
    e1, e2 = _conversion_consistency(model)
    assert e1 < 1e-7 and e2 < 1e-7, (e1, e2)


@pytest.mark.parametrize("drop", ["dK", "ddK"])
def test_appendix_c_check_fails_without_the_K_rates(model, monkeypatch, drop):
    """Negative control: without K' (52) or K'' (53) the same check fails by orders of magnitude."""
    real = S.secant_rates

    def without(spring, d, dd, ddd):
        K, dK, ddK = real(spring, d, dd, ddd)
        return (K, 0 * dK, ddK) if drop == "dK" else (K, dK, 0 * ddK)

    monkeypatch.setattr(S, "secant_rates", without)
    e1, e2 = _conversion_consistency(model, n_traj=5)
    assert max(e1, e2) > 1e-4, (e1, e2)


# ------------------------------------------------------------------ the V' identity
def _identity(model, branch, variant="switching", spring=True, seed=0, n_states=100, power_c0=True):
    """Worst |V' - rhs| / scale over random states (design note sec. 4, unbounded PSS, K_PM(t), K_PJ(t)
    varying with exact K'). branch "a_v1": random th'; "a_v0": th' = the a_v1-branch th_d' (so
    th_E' == 0 selects (30)), with random exact-by-declaration th'', th''', q''."""
    rng = np.random.default_rng(seed)
    sp = CubicSpring(model.sea.K, K3) if spring else None
    gains = AnalyticGains(True)
    # the options the identity was made with: the exact (unbounded) PSS and the law itself (no floor)
    umvic = {"p_d": [math.inf] * 7, "log_energy": False, "conversion": variant, "pss_distribution": "sign_l1",
             "tank_floor": "none"}
    if spring:
        umvic["spring"] = SPRING
    law = make_law(model, umvic, gains=gains)
    conv = law.conversion
    if not power_c0:
        conv.power_c0 = lambda *a: 0.0
    ddth_g, d3th_g, ddq_g = give_derivatives(conv)
    base = SimplifiedConversion(model, law.spring)
    n = model.n
    ref = SineRef(A=rng.uniform(0.1, 0.3, n), w=rng.uniform(0.8, 2.2, n), ph=rng.uniform(0, 6.28, n))
    worst = 0.0
    for k in range(n_states):  # states as in test_umvic_law.check_identity
        t = float(rng.uniform(0.0, 5.0))
        r = ref.sample(t)
        q, dq = r.q + rng.normal(0, 0.05, n), rng.normal(0, 0.5, n)
        th = q + rng.normal(0, 0.03, n)
        if branch == "a_v0":
            base.evaluate(t, r)
            dth = base.dtheta_d.copy()
        else:
            dth = dq + rng.normal(0, 0.5, n)
        for g_ in (ddth_g, d3th_g, ddq_g):
            g_.v[:] = rng.normal(0, 2.0, n)
        x = np.concatenate([q, dq, th, dth])
        tau_e = rng.normal(0, 2.0, n)
        f, out = closed_loop_field(model, law, t, x, ref, tau_e, sp)
        rec = {key: (v.copy() if isinstance(v, np.ndarray) else v) for key, v in out.record.items()}
        assert rec["a_v0"] == (1.0 if branch == "a_v0" else 0.0)
        if branch == "a_v0":
            assert rec["a_vc"] == (0.0 if variant == "linear_c0" else 1.0) and np.abs(rec["tau_c0"]).max() > 0
            # th_d is state-dependent: V along the flow with the law's own th_d, th_d', th_d''
            th_d, dth_d, ddth_d = rec["theta_d"], rec["dtheta_d"], rec["ddtheta_d"]

            def thd(tt, t=t, th_d=th_d, dth_d=dth_d, ddth_d=ddth_d):
                s = tt - t
                return th_d + s * dth_d + 0.5 * s * s * ddth_d, dth_d + s * ddth_d
        else:
            def thd(tt):
                base.evaluate(tt, ref.sample(tt))
                return base.theta_d.copy(), base.dtheta_d.copy()

        assert rec["p_sl"] == pytest.approx(rec["p_sse"], rel=1e-12, abs=1e-12)
        h = 1e-4
        Vs = [lyapunov(model, law, gains, t + s * h, x + s * h * f, ref, thd) for s in (-2, -1, 1, 2)]
        dV = (Vs[0] - 8 * Vs[1] + 8 * Vs[2] - Vs[3]) / (12 * h)
        dth_e = dth - rec["dtheta_d"]
        diss_q = dq @ (model.sea.D * dq)
        diss_m = dth_e @ ((model.sea.D + rec["K_DM"]) * dth_e)
        power_e = dq @ tau_e
        scale = abs(rec["p_sse"]) + diss_q + diss_m + abs(power_e) + abs(rec["p_ss"])
        worst = max(worst, abs(dV - (-diss_q - diss_m + power_e)) / scale)
    return worst


def test_identity_cubic_switching_a_v1_branch(model):
    assert _identity(model, "a_v1", seed=1) < 1e-8


@pytest.mark.parametrize("variant, spring", [("switching", True), ("linear_c0", True), ("switching", False),
                                             ("linear_c0", False)])
def test_identity_a_v0_branch(model, variant, spring):
    """a_v0 with tau_C0 (39) (a_vc = 1 for switching, a_vc = 0 for linear_c0), cubic and linear spring
    (measured worst 2e-11 relative)."""
    n = 100 if spring else 25
    assert _identity(model, "a_v0", variant, spring, seed=2, n_states=n) < 1e-8


def test_identity_a_v0_fails_without_the_c0_power(model):
    """Negative control: p_ss of (17) alone (no th_E'^T tau_C0, K_DJ q_E' kept) breaks it in the a_v0 branch."""
    assert _identity(model, "a_v0", seed=3, n_states=5, power_c0=False) > 1e-3


# ------------------------------------------------------------------------ a_vc (51)
def test_a_vc_drops_only_at_rest_in_the_a_v0_branch(model):
    law = build_controller("umvic", model, params(conversion="switching", spring=SPRING))
    conv = law.conversion
    ddth_g, d3th_g, ddq_g = give_derivatives(conv)
    plant = CubicSpongPlant(model, K3)
    x = plant.at_rest(Q0)
    ref = Reference(Q0.copy(), np.zeros(7), np.zeros(7), np.zeros(7), np.zeros(7))
    law.reset(0.0, x.measured())
    assert law.step(0.0, x.measured(), ref).record["a_vc"] == 0.0  # exact rest: a_v0 = 1, a_vst = 0
    ea = conv.eps_accel
    assert ea == pytest.approx(1e-9 * 2 * math.pi * 100.0)
    for name, value, a_v0, a_vc in (("ddq", 2 * ea, 1.0, 1.0), ("ddq", 0.5 * ea, 1.0, 0.0),
                                    ("ddtheta", 2 * ea, 1.0, 1.0), ("dq", 2e-9, 1.0, 1.0),
                                    ("dtheta", 2e-9, 0.0, 1.0), ("none", 0.0, 1.0, 0.0)):
        for g_ in (ddth_g, d3th_g, ddq_g):
            g_.v[:] = 0.0
        m = x.measured()
        if name in ("ddq", "ddtheta"):
            (ddq_g if name == "ddq" else ddth_g).v[3] = value
        elif name != "none":
            getattr(m, name)[3] = value
        rec = law.step(0.0, m, ref).record
        assert (rec["a_v0"], rec["a_vc"]) == (a_v0, a_vc), name


def test_appendix_b_a_vs_refused_with_a_nonlinear_spring_even_for_tests(model, monkeypatch):
    import umvic_ros.control.umvic.law as U

    monkeypatch.setattr(U, "ALLOW_A_VS_DROP", True)
    with pytest.raises(ValueError, match="umvic.a_vs: 'appendix_b' with a nonlinear spring"):
        build_controller("umvic", model, params(conversion="switching", spring=SPRING, a_vs="appendix_b"))


# ------------------------------------------------------------------------ closed loop
def test_constant_reference_under_gravity_reached_cubic_switching(model):
    """Cubic spring, switching: q_d under gravity reached to 1e-4 rad (measured 6e-6) and the motor at
    th_d = q_d + f^-1(g(q_d)) (tests th_d of (30) with K(t): eps_switch = 1e-4 rad/s puts the final
    approach in the a_v0 branch)."""
    plant = CubicSpongPlant(model, K3, dt=DT, substeps=1)
    q_d = Q0 + np.array([0.1, 0.05, -0.1, 0.1, 0.2, -0.1, 0.1])
    ref = Reference(q_d, np.zeros(7), np.zeros(7), np.zeros(7), np.zeros(7))
    law = build_controller("umvic", model, params(conversion="switching", spring=SPRING, eps_switch=1e-4))
    r = run_loop(model, law, plant, plant.at_rest(Q0), lambda t: ref, 3.0)
    x = r["x"]
    assert np.abs(x.q - q_d).max() < 1e-4, x.q - q_d
    assert np.abs(x.theta - (q_d + plant.spring.inverse(model.gravity(q_d)))).max() < 1e-4
    # the final approach runs in the a_v0 branch; which of its steps is sensitive to rounding (the sign_l1
    # PSS is bang-bang; 858 to 935 of 6000 steps on two machines), so count them rather than require each
    assert r["a_v0"][-200:].sum() >= 50, r["a_v0"][-200:].sum()
    assert r["last"]["n_a_vc0"] > 0  # and settled: a_vc = 0 (measured 220 steps), (39) without K th_e
    # (the 0.1-0.2 rad step clamps the command on ~20 steps at the start, as with simplified: not asserted)


@pytest.mark.parametrize("eps", [1e-9, 3e-3])
def test_cubic_switching_safe_at_rest_with_noise(model, eps):
    """a_v0 and a_vc can drop: at rest at Q0 (|g_s1| = 34 Nm) with the simulator's sensor noise the
    arm stays put and never saturates (eps at the noise level: a_v0 on most steps, a_vc dropping)."""
    plant = CubicSpongPlant(model, K3, dt=DT, substeps=1)
    dev, tau_law, n_sat, rec = rest_with_noise(model, plant=plant, conversion="switching", spring=SPRING,
                                               eps_switch=eps)
    assert dev < 0.5e-3 and n_sat == 0 and tau_law < 40.0, (dev, tau_law, n_sat)
    if eps > 1e-6:
        assert rec["n_a_v0"] > 100 and rec["n_a_vc0"] > 10, (rec["n_a_v0"], rec["n_a_vc0"])


@pytest.mark.parametrize("eps", [1e-9, 6e-3])
def test_cubic_switching_safe_at_rest_with_world_sensors(model, eps):
    """The same with the simulator worlds' sensors (14-bit positions, 0.002 rad/s velocity noise):
    measured max deviation 0.50 mrad for simplified and eps 1e-9, 0.62 mrad with eps 6e-3 (a_v0 on
    1772 of 4000 steps, a_vc = 0 on 265); max |tau| 36.0 Nm, no clamp."""
    plant = CubicSpongPlant(model, K3, dt=DT, substeps=1)
    dev, tau_law, n_sat, rec = rest_with_noise(model, sq=0.0, sv=WORLD_SV, quant=WORLD_QUANT, plant=plant,
                                               conversion="switching", spring=SPRING, eps_switch=eps)
    assert dev < 1.5e-3 and n_sat == 0 and tau_law < 40.0, (dev, tau_law, n_sat)
    if eps > 1e-6:
        assert rec["n_a_v0"] > 1000 and rec["n_a_vc0"] > 50, (rec["n_a_v0"], rec["n_a_vc0"])


# ------------------------------------------------------------------------ measurement
def measure(model, T_rest=2.0, T_sine=8.0):
    """Rows: (mode, scenario, figures) for simplified vs switching/linear_c0 with the cubic spring."""
    from test_umvic_closed_loop import reference

    modes = [("simplified", {}), ("switching eps 1e-9", {"conversion": "switching"}),
             ("switching eps 3e-3", {"conversion": "switching", "eps_switch": 3e-3}),
             ("linear_c0 eps 3e-3", {"conversion": "linear_c0", "eps_switch": 3e-3})]
    rest_ref = Reference(Q0.copy(), np.zeros(7), np.zeros(7), np.zeros(7), np.zeros(7))
    rows = []
    for label, o in modes:
        for scen, T, noise, seed in (("rest+noise", T_rest, (1e-4, 1e-3), 0), ("sine 8 s", T_sine, (0.0, 0.0), 0),
                                     *((f"sine 8 s+noise {k}", T_sine, (1e-4, 1e-3), k) for k in range(4))):
            plant = CubicSpongPlant(model, K3, dt=DT, substeps=1)
            law = build_controller("umvic", model, params(spring=SPRING, **o))
            traj = reference(model, 8.0)
            ref_at = (lambda t: rest_ref) if scen.startswith("rest") else traj.sample
            r = run_loop(model, law, plant, plant.at_rest(Q0), ref_at, T, *noise, seed=seed)
            e = r["err"][int(1.0 / DT):]
            rms = np.sqrt((e**2).mean(axis=0))
            sw = {k: int(np.abs(np.diff(r[k])).sum()) if r[k].size else 0 for k in ("a_v0", "a_vc")}
            rows.append((label, scen, {
                "a_v0_steps": int(r["a_v0"].sum()) if r["a_v0"].size else 0, "a_v0_switches": sw["a_v0"],
                "a_vc0_steps": int(r["last"].get("n_a_vc0", 0)), "a_vc_switches": sw["a_vc"],
                "max_tau_Nm": float(np.abs(r["tau"]).max()), "sat_steps": int(r["sat"].sum()),
                "rms_s1_mrad": 1e3 * rms[1], "rms_e1_mrad": 1e3 * rms[3], "max_err_mrad": 1e3 * np.abs(e).max()}))
    return rows


if __name__ == "__main__":
    rows = measure(ArmModel())
    for label, scen, f in rows:
        print(f"{label:20s} {scen:15s} " + " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                                   for k, v in f.items()))
    sys.exit(0)
