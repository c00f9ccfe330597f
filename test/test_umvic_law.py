"""Unit tests of the UMVIC law (umvic_ros/control/umvic.py, pss.py) on the 7-joint arm.

The sharpest check is the V' identity of the design note (sec. 4): along the TRUE closed-loop
vector field of plant (1)-(2) with the law's torque and the unbounded PSS,

    V' = -q'^T D q' - th_e'^T (D + K_DM) th_e' + q'^T tau_e,

with V of eq. (13) (M from pinocchio, in this test only). V' is a 4th-order central difference
along the straight line (t + s, x + s f(t, x)), i.e. exactly dV/dt along the flow at s = 0.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from umvic_ros.control.gains.gainset import GainSet
from umvic_ros.control.interface import MeasuredState, Reference
from umvic_ros.params import build_controller, load_config
from umvic_ros.params.sections import with_p_d
from umvic_ros.control.umvic.pss import PssDistribution
from umvic_ros.control.umvic.law import UmvicController
from umvic_ros.model.springs import CubicSpring
from umvic_ros.model import ArmModel

N_STATES = 100


@pytest.fixture(scope="module")
def model():
    return ArmModel()


# nominal test gains (model order): shoulder/elbow, wrist
K_PM = np.array([200.0, 200.0, 200.0, 200.0, 40.0, 40.0, 40.0])
K_DM = np.array([12.0, 12.0, 12.0, 12.0, 2.4, 2.4, 2.4])
K_PJ = np.array([150.0, 150.0, 150.0, 150.0, 30.0, 30.0, 30.0])
K_DJ = np.array([15.0, 15.0, 15.0, 15.0, 0.75, 0.75, 0.75])
#: a pose with |g_s1| = 34 Nm (the limit is 50 Nm)
Q0 = np.array([0.0, -0.9, 0.0, 1.8, 0.0, 0.6, 0.0])


def params(**umvic):
    return {
        "gains": {"K_PM": K_PM.tolist(), "K_DM": K_DM.tolist(), "K_PJ": K_PJ.tolist(), "K_DJ": K_DJ.tolist(),
                  "ramp_time": 1.0, "initial_scale": 1.0},
        "umvic": umvic,
    }


def make_law(model, umvic=None, gains=None, **kw):
    """UmvicController with params(**umvic) (a ``p_d`` of inf allowed: the unbounded PSS) and the
    gains section's schedule unless ``gains`` is given."""
    umvic = dict(umvic or {})
    p_d = umvic.pop("p_d", None)
    cfg = load_config(params(**umvic), model, partial=True)
    opt = cfg.umvic if p_d is None else with_p_d(cfg.umvic, p_d)
    return UmvicController(model, opt, cfg.gains.make_schedule(model.joint_names) if gains is None else gains, **kw)


class SineRef:
    """q_d = Q0 + A sin(w t + ph) per joint, exact derivatives up to order 4."""

    def __init__(self, A, w, ph=None):
        self.A, self.w = np.asarray(A, float), np.asarray(w, float)
        self.ph = np.zeros(7) if ph is None else np.asarray(ph, float)

    def sample(self, t):
        a, w, x = self.A, self.w, self.w * t + self.ph
        s, c = np.sin(x), np.cos(x)
        return Reference(Q0 + a * s, a * w * c, -a * w**2 * s, -a * w**3 * c, a * w**4 * s)


class AnalyticGains:
    """K_PM(t), K_PJ(t) varying smoothly (exact K'), with the GainSchedule.update signature."""

    def __init__(self, vary: bool):
        self.vary = vary
        self.gains = GainSet(np.array([K_PM, K_DM, K_PJ, K_DJ]))
        self.rates = GainSet(7)
        self.targets = self.gains

    def at(self, t):
        K = np.array([K_PM, K_DM, K_PJ, K_DJ])
        dK = np.zeros_like(K)
        if self.vary:
            for r, w in ((0, 1.3), (2, 2.1)):
                K[r] = K[r] * (1.0 + 0.4 * np.sin(w * t))
                dK[r] = np.array([K_PM, K_DM, K_PJ, K_DJ])[r] * 0.4 * w * np.cos(w * t)
        return K, dK

    def reset(self, t, initial=None):
        pass

    def update(self, t, theta_E, dtheta_E, q_ES):
        K, dK = self.at(t)
        self.gains.array[:] = K
        self.rates.array[:] = dK
        return self.gains, self.rates, 0.0


def closed_loop_field(model, law, t, x, ref, tau_e, spring=None):
    """(q', q'', th', th'') of plant (1)-(2) under the law's torque at (t, x)."""
    n = model.n
    q, dq, th, dth = x[:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n:]
    out = law.step(t, MeasuredState(q.copy(), dq.copy(), th.copy(), dth.copy()), ref.sample(t))
    tau_m = out.tau.copy()
    delta = th - q
    spring_torque = spring.torque(delta) if spring is not None else model.sea.K * delta
    tau_s = spring_torque + model.sea.D * (dth - dq)
    ddq = pin.aba(model.model, model.data, q, dq, tau_s + tau_e)
    ddth = (tau_m - tau_s) / model.sea.J
    return np.concatenate([dq, ddq, dth, ddth]), out


def lyapunov(model, law, gains, t, x, ref, theta_d_at=None):
    """V (13) computed here, with th_d from the law's own conversion at t (or ``theta_d_at(t)``)."""
    n = model.n
    q, dq, th, dth = x[:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n:]
    r = ref.sample(t)
    if theta_d_at is None:
        law.conversion.evaluate(t, r)
        theta_d, dtheta_d = law.conversion.theta_d, law.conversion.dtheta_d
    else:
        theta_d, dtheta_d = theta_d_at(t)
    K, _ = gains.at(t)
    th_E = theta_d - th
    dth_e = dth - dtheta_d
    q_E = r.q - q
    M = model.mass_matrix(q)
    return 0.5 * (dq @ M @ dq + dth_e @ (model.sea.J * dth_e) + th_E @ (K[0] * th_E) + q_E @ (K[2] * q_E))


class RampingSchedule:
    """A fresh control.gains.GainSchedule per state, caught mid-ramp (bring-up from 0.3 x the
    targets over 2 s), and its linearisation K(t') = K(t) + (t' - t) K'(t) for V at t' = t +- 2h
    (the 4th-order stencil is exact for that; K'' contributes O(h^2))."""

    def __init__(self, rng):
        self.rng = rng

    def new(self, law, t):
        from umvic_ros.control.gains.schedule import GainSchedule

        sched = GainSchedule({"K_PM": K_PM, "K_DM": K_DM, "K_PJ": K_PJ, "K_DJ": K_DJ}, ramp_time=2.0,
                             initial_scale=0.3, rest_velocity=0.01, rest_error=2e-3, n=7)
        sched.reset(0.0)
        sched.update(0.0, self.rng.normal(0, 0.1, 7), self.rng.normal(0, 0.5, 7), self.rng.normal(0, 0.1, 7))
        law.gains = sched
        law._rates_always = False
        self.sched, self.t = sched, None

    def at(self, t):
        K = self.sched.gains.array.copy()
        dK = self.sched.rates.array.copy()
        return K + (t - self.t) * dK, dK


def full_model_theta_d(model, law, ref, t0):
    """th_d, th_d' of the full-model conversion along the flow from t0: the filter state moves
    as phi(t) = phi(t0) + (t - t0) phi'(t0), and phi'(t) = D^-1 (ID(q_d(t)) - K phi(t))."""
    c = law.conversion
    phi0, dphi0 = c.phi.copy(), c.dphi.copy()
    K, D = model.sea.K, model.sea.D

    def at(t):
        r = ref.sample(t)
        phi = phi0 + (t - t0) * dphi0
        ID = model.inverse_dynamics(r.q, r.dq, r.ddq)
        return r.q + phi, r.dq + (ID - K * phi) / D

    return at


def check_identity(model, vary_gains, spring=None, distribution="sign_l1", seed=0, n_states=N_STATES,
                   conversion=None):
    rng = np.random.default_rng(seed)
    gains = RampingSchedule(rng) if vary_gains == "schedule" else AnalyticGains(vary_gains)
    # tank_floor none: the identity is the law's own (the floor changes the law for a step when the
    # tank would go below 0, which random states far apart in time can make it do)
    umvic = {"p_d": [math.inf] * 7, "pss_distribution": distribution, "log_energy": False, "tank_floor": "none"}
    if spring is not None:
        umvic["spring"] = {"type": "cubic", "K3": spring.K3.tolist()}
    law = make_law(model, umvic, gains=None if vary_gains == "schedule" else gains, conversion=conversion)
    ref = SineRef(A=[0.2, 0.15, 0.2, 0.25, 0.3, 0.3, 0.3], w=[1.1, 0.9, 1.7, 1.3, 2.0, 1.5, 2.2],
                  ph=rng.uniform(0, 6.28, 7))
    n = model.n
    worst = 0.0
    for k in range(n_states):
        t = float(rng.uniform(0.0, 5.0))
        r = ref.sample(t)
        q = r.q + rng.normal(0, 0.05, n)
        dq = rng.normal(0, 0.5, n)
        th = q + rng.normal(0, 0.03, n)
        dth = dq + rng.normal(0, 0.5, n)
        x = np.concatenate([q, dq, th, dth])
        tau_e = rng.normal(0, 2.0, n)
        if vary_gains == "schedule":
            t = float(rng.uniform(0.2, 1.8))  # mid-ramp
            gains.new(law, t)
            gains.t = t
        f, out = closed_loop_field(model, law, t, x, ref, tau_e, spring)
        if vary_gains == "schedule":
            assert law.gains.ramping and np.abs(law.gains.rates.array).max() > 10.0
        rec = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in out.record.items()}
        assert rec["p_sl"] == pytest.approx(rec["p_sse"], rel=1e-12, abs=1e-12)  # unbounded PSS
        h = 1e-4
        thd = full_model_theta_d(model, law, ref, t) if conversion == "full_model" else None
        Vs = [lyapunov(model, law, gains, t + s * h, x + s * h * f, ref, thd) for s in (-2, -1, 1, 2)]
        dV = (Vs[0] - 8 * Vs[1] + 8 * Vs[2] - Vs[3]) / (12 * h)
        dth_e = dth - rec["dtheta_d"]
        diss_q = dq @ (model.sea.D * dq)
        diss_m = dth_e @ ((model.sea.D + rec["K_DM"]) * dth_e)  # K_DM(t): it ramps with the schedule
        power_e = dq @ tau_e
        rhs = -diss_q - diss_m + power_e
        # size of the terms that had to cancel: the shaping power and the dissipations
        scale = abs(rec["p_sse"]) + diss_q + diss_m + abs(power_e) + abs(rec["p_ss"])
        err = abs(dV - rhs) / scale
        worst = max(worst, err)
        assert err < 1e-8, (k, dV, rhs, scale, rec["p_sse"])
    return worst


def test_identity_constant_gains(model):
    check_identity(model, vary_gains=False)


def test_identity_time_varying_gains_eq38(model):
    check_identity(model, vary_gains=True, seed=1)


def test_identity_gain_schedule_ramp_eq38(model):
    """The same with the real bring-up ramp of control/gains.py (K_PM' and K_PJ' up to ~130 Nm/rad/s)."""
    check_identity(model, vary_gains="schedule", seed=4)


def test_identity_full_model_conversion(model):
    """umvic_full_model: th_d = q_d + phi with the filter state phi; the identity checks that
    th_d'' = q_d'' + D^-1 (ID' - K phi') is consistent with th_d' (ID' from model/derivatives.py)."""
    check_identity(model, vary_gains=True, seed=6, conversion="full_model")


def test_identity_nonlinear_spring_secant(model):
    spring = CubicSpring(model.sea.K, np.array([2e5, 2e5, 2e5, 2e5, 5e4, 5e4, 5e4]))
    check_identity(model, vary_gains=True, spring=spring, seed=2)


@pytest.mark.parametrize("distribution", ["paper", "min_norm"])
def test_identity_other_distributions(model, distribution):
    check_identity(model, vary_gains=False, distribution=distribution, seed=3, n_states=20)


def test_identity_fails_without_eq38(model):
    """Negative control: varying gains with the law told K' = 0 breaks the identity."""

    class Blind(AnalyticGains):
        def update(self, t, theta_E, dtheta_E, q_ES):
            g, r, x = super().update(t, theta_E, dtheta_E, q_ES)
            r.array[:] = 0.0
            return g, r, x

    with pytest.raises(AssertionError):
        rng_law = Blind(True)
        law = make_law(model, {"p_d": [math.inf] * 7, "log_energy": False}, gains=rng_law)
        ref = SineRef(A=[0.2] * 7, w=[1.0] * 7)
        rng = np.random.default_rng(5)
        for _ in range(5):
            t = float(rng.uniform(0, 5))
            r = ref.sample(t)
            x = np.concatenate([r.q + rng.normal(0, 0.05, 7), rng.normal(0, .5, 7),
                                r.q + rng.normal(0, 0.05, 7), rng.normal(0, .5, 7)])
            f, out = closed_loop_field(model, law, t, x, ref, np.zeros(7))
            dth_e = x[21:] - out.record["dtheta_d"]
            p_sse = out.record["p_sse"]
            h = 1e-4
            Vs = [lyapunov(model, law, rng_law, t + s * h, x + s * h * f, ref) for s in (-2, -1, 1, 2)]
            dV = (Vs[0] - 8 * Vs[1] + 8 * Vs[2] - Vs[3]) / (12 * h)
            rhs = -x[7:14] @ (model.sea.D * x[7:14]) - dth_e @ ((model.sea.D + K_DM) * dth_e)
            assert abs(dV - rhs) < 1e-6 * (abs(p_sse) + abs(rhs))


# ------------------------------------------------------------------ PSS distributions
@pytest.mark.parametrize("kind", ["paper", "min_norm", "sign_l1"])
def test_pss_power_unclamped(kind):
    rng = np.random.default_rng(7)
    d = PssDistribution(kind, [math.inf] * 7)
    for _ in range(200):
        x = rng.normal(0, 1, 7) * 10.0 ** rng.uniform(-6, 1, 7)
        p = float(rng.normal(0, 10))
        p_sl = d(x, p)
        assert p_sl == pytest.approx(p, rel=1e-12)
        assert float(x @ d.tau) == pytest.approx(p, rel=1e-12)
    assert d.n_clamp.sum() == 0
    # numerical zero: all joints below eps -> no torque, nothing delivered
    assert d(np.full(7, 1e-10), 3.0) == 0.0 and not d.tau.any()


def test_pss_bounded_and_ordering():
    """|tau_i| <= p_d always; sign_l1 delivers at least as much as the others (design note)."""
    rng = np.random.default_rng(8)
    p_d = np.array([10.0] * 4 + [3.0] * 3)
    ds = {k: PssDistribution(k, p_d) for k in ("paper", "min_norm", "sign_l1")}
    for _ in range(300):
        x = rng.normal(0, 0.05, 7)
        p = float(rng.normal(0, 5))
        got = {}
        for k, d in ds.items():
            got[k] = d(x, p)
            assert np.all(np.abs(d.tau) <= p_d + 1e-12)
            assert got[k] * p >= 0 and abs(got[k]) <= abs(p) + 1e-12
            assert float(x @ d.tau) == pytest.approx(got[k], abs=1e-12)
        assert abs(got["sign_l1"]) >= max(abs(got["paper"]), abs(got["min_norm"])) - 1e-12
        cap = float(p_d @ np.abs(x))
        assert abs(got["sign_l1"]) == pytest.approx(min(abs(p), cap), rel=1e-12)
    assert all(d.n_clamp_calls > 0 for d in ds.values())


# --------------------------------------------------------------- th_d: static hold
def test_constant_reference_under_gravity_reached(model):
    """q_d constant: the loop settles at q = q_d to 1e-4 rad (tests th_d = q_d + K^-1 g(q_d))."""
    from plant import SpongPlant  # test/plant.py

    plant = SpongPlant(model, dt=5e-4, substeps=1)
    q_d = Q0 + np.array([0.1, 0.05, -0.1, 0.1, 0.2, -0.1, 0.1])
    ref = Reference(q_d, np.zeros(7), np.zeros(7), np.zeros(7), np.zeros(7))
    law = build_controller("umvic", model, params())
    x = plant.at_rest(Q0)
    law.reset(0.0, x.measured())
    tau_max = model.sea.tau_max
    t = 0.0
    for k in range(int(3.0 / plant.dt)):
        out = law.step(t, x.measured(), ref)
        x = plant.step(x, np.clip(out.tau, -tau_max, tau_max))
        t += plant.dt
    err = np.abs(x.q - q_d)
    assert err.max() < 1e-4, err
    # and the motor at th_d = q_d + K^-1 g(q_d)
    assert np.abs(x.theta - (q_d + model.gravity(q_d) / model.sea.K)).max() < 1e-4


# --------------------------------------------------------------------- prepare path
@pytest.mark.parametrize("name", ["umvic", "umvic_full_model", "motor_pd"])
def test_prepare_matches_unprepared(model, name):
    ref = SineRef(A=[0.1, 0.2, 0.1, 0.3, 0.2, 0.3, 0.1], w=[2.0] * 7)
    a = build_controller(name, model, params())
    b = build_controller(name, model, params())
    rng = np.random.default_rng(3)
    x0 = ref.sample(0.0)
    s0 = MeasuredState(x0.q.copy(), np.zeros(7), x0.q + model.gravity(x0.q) / model.sea.K, np.zeros(7))
    a.reset(0.0, s0)
    b.reset(0.0, s0)
    dt = 5e-4
    for k in range(200):
        t = k * dt
        s = MeasuredState(s0.q + rng.normal(0, 1e-3, 7), rng.normal(0, 1e-2, 7),
                          s0.theta + rng.normal(0, 1e-3, 7), rng.normal(0, 1e-2, 7))
        ra = ref.sample(t)
        if k % 3 != 2:  # mostly prepared; sometimes prepared with a different (re-sampled) object
            a.prepare(t, ra)
        ta = a.step(t, s, ra if k % 5 else ref.sample(t))
        tb = b.step(t, s, ref.sample(t))
        np.testing.assert_allclose(ta.tau, tb.tau, rtol=0, atol=1e-12)
        for key in ("theta_d", "dtheta_d", "ddtheta_d", "E_psi"):
            np.testing.assert_allclose(ta.record[key], tb.record[key], rtol=0, atol=1e-12)
    assert a.conversion.n_prepared_hits > 100


def test_bad_input_is_refused_with_names(model):
    law = build_controller("umvic", model, params())
    r = SineRef(A=[0.0] * 7, w=[1.0] * 7).sample(0.0)
    s = MeasuredState(r.q.copy(), np.zeros(7), r.q.copy(), np.zeros(7))
    law.reset(0.0, s)
    s.theta[3] = np.nan
    with pytest.raises(ValueError, match=r"state.theta of \['left_e1'\]"):
        law.step(0.0, s, r)
    with pytest.raises(ValueError, match="shape"):
        law.step(0.0, MeasuredState(np.zeros(6), np.zeros(7), np.zeros(7), np.zeros(7)), r)
    with pytest.raises(ValueError, match="umvic.pss_distribution"):
        build_controller("umvic", model, params(pss_distribution="fancy"))
    with pytest.raises(ValueError, match="umvic.p_d of left_w0"):
        build_controller("umvic", model, params(p_d=[1, 1, 1, 1, -1, 1, 1]))


def test_pss_min_norm_reg_partial_and_lipschitz():
    """min_norm_reg delivers p |x|^2 / (|x|^2 + reg^2) and is continuous through th_e' = 0."""
    reg = 0.1
    d = PssDistribution("min_norm_reg", [math.inf] * 7, reg=reg)
    rng = np.random.default_rng(9)
    for _ in range(100):
        x = rng.normal(0, 0.1, 7)
        p = float(rng.normal(0, 5))
        s2 = float(x @ x)
        assert d(x, p) == pytest.approx(p * s2 / (s2 + reg * reg), rel=1e-12)
    # |tau| <= |p| |x| / reg^2 -> 0 as x -> 0 (the exact forms blow up instead)
    x = np.full(7, 1e-6)
    d(x, 5.0)
    assert np.abs(d.tau).max() <= 5.0 * np.linalg.norm(x) / reg**2 * (1 + 1e-12)
    exact = PssDistribution("min_norm", [math.inf] * 7)
    exact(x, 5.0)
    assert np.abs(exact.tau).max() > 1e5


def test_full_config_goes_through_the_loader(model):
    """With ``joints`` the parameters are the node's file: validated by control.config.load_config,
    per-joint arrays reordered from ``joints`` order, gains from the ``gains`` section."""
    joints = list(model.joint_names)[::-1]
    p = {"joints": joints, "controller": "umvic",
         "gains": {"K_PM": K_PM[::-1].tolist(), "K_DM": K_DM[::-1].tolist(), "K_PJ": K_PJ[::-1].tolist(),
                   "K_DJ": K_DJ[::-1].tolist()},
         "umvic": {"p_d": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0], "pss_distribution": "min_norm"},
         "trigger": {"enabled": False, "K_PJ_contact": [1.0, 1.0]}}
    c = build_controller("umvic", model, p)
    np.testing.assert_array_equal(c.pss.p_d, [7.0, 6.0, 5.0, 4.0, 3.0, 2.0, 1.0])
    np.testing.assert_array_equal(c.gains.targets.K_PM, K_PM)
    assert c.pss.kind == "min_norm"
    p["umvic"]["conversion"] = "nonsense"
    with pytest.raises(ValueError, match="umvic.conversion"):
        build_controller("umvic", model, p)


def _track_from_reference_state(model, conversion, dt, T=1.0):
    """Exact plant (SpongPlant, unclamped), started ON the reference (q = q_d, th = th_d, velocities
    too), motor PD + tau_MD with the given conversion (no link terms, no PSS): max |q_d - q|."""
    from plant import PlantState, SpongPlant

    ref = SineRef(A=[0.1, 0.15, 0.1, 0.3, 0.2, 0.3, 0.2], w=[1.5, 2.0, 1.3, 2.5, 3.0, 2.0, 2.5])
    law = make_law(model, conversion=conversion, link_terms=False)
    r0 = ref.sample(0.0)
    law.conversion.evaluate(0.0, r0)
    c = law.conversion
    x = PlantState(r0.q.copy(), r0.dq.copy(), c.theta_d.copy(), c.dtheta_d.copy())
    plant = SpongPlant(model, dt=dt, substeps=1)
    law.reset(0.0, x.measured())
    t, e = 0.0, 0.0
    for _ in range(int(round(T / dt))):
        out = law.step(t, x.measured(), ref.sample(t))
        x = plant.step(x, out.tau)
        t += dt
        e = max(e, float(np.abs(ref.sample(t).q - x.q).max()))
    return e


def test_full_model_conversion_reproduces_designed_dynamics(model):
    """th_d of K phi + D phi' = ID(q_d) makes q = q_d an exact solution: started on it, the arm stays
    on it up to the zero-order hold (measured 1.6e-5 rad at 2 kHz, 3.1e-6 at 10 kHz over 2 s),
    while the simplified conversion (9) leaves 18 mrad (it omits M q_d'' + C q_d' and D)."""
    e_2k = _track_from_reference_state(model, "full_model", 5e-4)
    e_10k = _track_from_reference_state(model, "full_model", 1e-4)
    e_simpl = _track_from_reference_state(model, "simplified", 5e-4)
    assert e_2k < 5e-5 and e_10k < 0.35 * e_2k, (e_2k, e_10k)
    assert e_simpl > 100 * e_2k
