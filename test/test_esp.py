"""ESP tracking control (umvic_ros/control/esp.py): designed error dynamics, energy balance,
bumpless bring-up, gain ramp, bad parameters, the filtered-derivative option and the real plant.

Closed loops run in lockstep on test/plant.py (RK4, 2 kHz ZOH). "Exact model" = the D = 0 design
model: plant D = 0 and the law's q'' without the D term (``accel_damping: false``). With a ZOH
the designed identity V' = -q~'^T D_q q~' - eta'^T K_D eta' holds up to O(dt) (half-sample delay
of the held torque): measured residuals 0.86 % of V(0) at dt = 5e-4 s and 0.41 % at 2.5e-4 s.
"""

import numpy as np
import pytest

from esp_tuning import Q0, Sensors, SinusoidRamp, make_reference, run
from plant import SpongPlant
from umvic_ros.control.interface import MeasuredState, Reference
from umvic_ros.params import build_controller
from umvic_ros.model import ArmModel

DELTA = np.array([0.02, -0.02, 0.02, -0.02, 0.03, 0.03, 0.03])
#: explicit gains for the exact-model checks (independent of the tuned config): the tuning rule of
#: config/controllers/esp.yaml with damping ratios 0.7
EXACT_GAINS = {"K_P": [843.0] * 4 + [250.0] * 3, "K_D": [19.0] * 4 + [4.4] * 3,
               "D_q": [44.0, 44.0, 22.0, 22.0, 2.0, 2.0, 0.4]}
from umvic_ros.params import load_config

#: the gains of config/umvic.yaml (model order): a whole ``gains`` section for the ESP bring-up rules
FULL_GAINS = {"K_PM": [200.0] * 4 + [40.0] * 3, "K_DM": [10.0] * 4 + [2.0] * 3, "K_PJ": [300.0] * 4 + [80.0] * 3,
              "K_DJ": [5.0] * 4 + [1.0] * 3}


@pytest.fixture(scope="module")
def arm():
    return ArmModel()


@pytest.fixture(scope="module")
def exact_run(arm):
    """D = 0 plant at rest 0.02-0.03 rad away from the start of a slow sinusoid; nominal gains
    from t = 0 (no ramp); no clamp (the law's own dynamics)."""
    plant = SpongPlant(arm, dt=5e-4, substeps=2, D=np.zeros(7))
    ctrl = build_controller("esp", arm, {"esp": {**EXACT_GAINS, "ramp_time": 0.0, "accel_damping": False}})
    x0 = plant.at_rest(Q0 + DELTA)
    return run(arm, ctrl, make_reference("slow"), 3.0, plant=plant, x0=x0, clamp=False,
               keep=("V", "P_diss", "P_ramp", "eta", "q_tilde"))


def test_tracking_error_converges_on_exact_model(exact_run):
    e = np.abs(exact_run["err"]).max(axis=1)
    dt = exact_run["dt"]
    assert e[0] == pytest.approx(0.03)
    assert e[int(1.0 / dt)] < 5e-5
    # after 2.5 s of the sinusoid: below 1e-6 rad (measured 5.9e-7, a ZOH floor ~ dt)
    assert e[int(2.5 / dt):].max() < 1e-6


def test_storage_function_balance_on_exact_model(exact_run):
    rec, dt = exact_run["rec"], exact_run["dt"]
    V, P = rec["V"], rec["P_diss"]
    assert np.all(rec["P_ramp"] == 0.0)
    V0 = V[0]
    assert V0 > 0.5  # a real initial error (J)
    # V non-increasing up to the ZOH discretisation (measured max step increase 1.3e-4 V0)
    assert np.diff(V).max() <= 3e-4 * V0
    assert V[-1] < 1e-8 * V0
    # V(t) + int_0^t (q~'^T D_q q~' + eta'^T K_D eta') = V(0): trapezoid; measured 0.86 % of V0
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (P[1:] + P[:-1]) * dt)])
    residual = np.abs(V + integral - V0).max()
    assert residual <= 0.015 * V0
    # the balance is not trivially met: dissipation accounts for (nearly) all of V0
    assert integral[-1] == pytest.approx(V0, rel=0.015)


def test_energy_balance_residual_is_discretisation_two_link():
    """The balance residual halves with dt (O(dt) ZOH error), i.e. the continuous-time identity
    holds; a 2-link arm keeps this cheap."""
    from test_model import TWO_LINK
    from umvic_ros.model import SeaParameters

    urdf = TWO_LINK.format(m1=2.0, m2=1.5, l1=0.5, lc1=0.25, lc2=0.2, I1=0.02, I2=0.01)
    sea = SeaParameters(joint_names=("j1", "j2"), K=[200, 200], D=[0.5, 0.5], J=[0.1, 0.1], tau_max=[50, 50])
    m2 = ArmModel(urdf_string=urdf, sea=sea, tip_frame="")
    params = {"esp": {"K_P": [300.0, 300.0], "K_D": [10.0, 10.0], "D_q": [5.0, 5.0], "ramp_time": 0.0,
                      "accel_damping": False}}

    class Ref:
        def sample(self, t):
            A, w = np.array([0.5, 0.6]), np.array([2.0, 3.0])
            return Reference(*(np.array([0.4, 0.3]) * (k == 0) + A * w**k * np.sin(w * t + k * np.pi / 2)
                               for k in range(5)))

    residuals = []
    for dt in (1e-3, 5e-4):
        plant = SpongPlant(m2, dt=dt, substeps=1, D=np.zeros(2))
        x0 = plant.at_rest(np.array([0.5, 0.2]))
        res = run(m2, build_controller("esp", m2, params), Ref(), 1.0, plant=plant, x0=x0, clamp=False,
                  keep=("V", "P_diss"))
        V, P = res["rec"]["V"], res["rec"]["P_diss"]
        integral = np.concatenate([[0.0], np.cumsum(0.5 * (P[1:] + P[:-1]) * dt)])
        residuals.append(np.abs(V + integral - V[0]).max() / V[0])
    assert residuals[0] < 0.05
    assert 0.3 < residuals[1] / residuals[0] < 0.7


def test_bumpless_start_at_equilibrium_and_gain_ramp(arm):
    ctrl = build_controller("esp", arm, {"esp": {"ramp_time": 2.0, "ramp_from": 0.1}})
    plant = SpongPlant(arm)
    x = plant.at_rest(Q0)
    ctrl.reset(1.0, x.measured())
    z = np.zeros(7)
    out = ctrl.step(1.0, x.measured(), Reference(Q0.copy(), z, z, z, z))
    np.testing.assert_allclose(out.tau, arm.gravity(Q0), atol=1e-9)
    np.testing.assert_allclose(out.record["eta"], 0.0, atol=1e-12)
    assert out.record["V"] == pytest.approx(0.0, abs=1e-20)
    cfg = ctrl.cfg
    np.testing.assert_allclose(out.record["K_P"], 0.1 * cfg.K_P)
    # half-way: smoothstep(0.5) = 0.5; the end: nominal; derivatives of the ramp are consistent
    s, KP, KD, Dq, dKP, dDq, ddDq = ctrl.gains_at(2.0)
    np.testing.assert_allclose(KP, 0.55 * cfg.K_P)
    h = 1e-5
    np.testing.assert_allclose(dKP, (ctrl.gains_at(2.0 + h)[1] - ctrl.gains_at(2.0 - h)[1]) / (2 * h), rtol=1e-8)
    ddDq = ctrl.gains_at(1.5)[6]
    assert np.all(ddDq > 0)
    np.testing.assert_allclose(ddDq, (ctrl.gains_at(1.5 + h)[5] - ctrl.gains_at(1.5 - h)[5]) / (2 * h), rtol=1e-6)
    np.testing.assert_allclose(ctrl.gains_at(3.0)[3], cfg.D_q)
    np.testing.assert_allclose(ctrl.gains_at(30.0)[2], cfg.K_D)


def test_ramped_gains_balance_includes_ramp_power(arm):
    """With the bring-up ramp, V' = -P_diss + P_ramp (1/2 eta^T K_P' eta): checked over the ramp."""
    plant = SpongPlant(arm, dt=5e-4, substeps=2, D=np.zeros(7))
    ctrl = build_controller("esp", arm, {"esp": {**EXACT_GAINS, "ramp_time": 0.5, "ramp_from": 0.2,
                                                "accel_damping": False}})
    res = run(arm, ctrl, make_reference("slow"), 0.6, plant=plant, x0=plant.at_rest(Q0 + DELTA), clamp=False,
              keep=("V", "P_diss", "P_ramp"))
    V, P, R = res["rec"]["V"], res["rec"]["P_diss"], res["rec"]["P_ramp"]
    dt = res["dt"]
    net = P - R
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (net[1:] + net[:-1]) * dt)])
    assert R.max() > 0.0 and np.trapezoid(R, dx=dt) > 0.01 * V[0]  # the ramp term matters here
    assert np.abs(V + integral - V[0]).max() <= 0.02 * V[0]


def test_real_plant_slow_sinusoid_with_torque_limits(arm):
    """Frozen gains, plant D > 0 (config/sea_arm.yaml), Baxter limits clamped like the node."""
    res = run(arm, build_controller("esp", arm, {}), make_reference("slow"), 2.0)
    assert res["sat"].sum() == 0
    rms = np.sqrt(np.mean(res["err"] ** 2, axis=0))
    assert rms.max() < 2e-5  # measured max |err| 7.9e-6 rad (ideal sensors)


def test_filtered_derivative_option_tracks(arm):
    ctrl = build_controller("esp", arm, {"esp": {"accel_source": "filtered"}})
    res = run(arm, ctrl, make_reference("slow"), 2.0, keep=("ddq_hat",))
    assert res["sat"].sum() == 0
    assert np.abs(res["err"]).max() < 2e-5  # measured 6.4e-6 (model-based: 7.9e-6)


def test_real_plant_with_world_sensor_noise_stays_bounded(arm):
    """Encoder quantisation and velocity noise of config/worlds/free.yaml (seeded): no
    saturation, errors at the quantisation level (3.8e-4 rad step), torque chatter bounded."""
    res = run(arm, build_controller("esp", arm, {}), make_reference("slow"), 2.0, sensors=Sensors.from_world("free"))
    assert res["sat"].sum() == 0
    assert np.abs(res["err"]).max() < 6e-4  # measured 2.1e-4
    assert np.sqrt(np.mean(np.diff(res["tau"], axis=0) ** 2, axis=0)).max() < 0.5  # Nm per step; measured 0.16


@pytest.mark.parametrize(
    "esp, message",
    [
        ({"K_p": [1.0] * 7}, "esp.K_p: unknown key"),
        ({"K_P": [1.0] * 6}, "esp.K_P: 6 values for 7 joints"),
        ({"K_D": [1.0, 1, 1, -2, 1, 1, 1]}, "esp.K_D of left_e1: -2 outside"),
        ({"D_q": [1.0, 1, 1, 1, 1, float("nan"), 1]}, "esp.D_q of left_w1: nan is not finite"),
        ({"ramp_time": -1.0}, "esp.ramp_time"),
        ({"ramp_from": 1.5}, "esp.ramp_from"),
        ({"accel_source": "magic"}, "esp.accel_source"),
        ({"jerk_damping": "yes"}, "esp.jerk_damping"),
        ({"filter_cutoff_hz": 0.0}, "esp.filter_cutoff_hz"),
    ],
)
def test_bad_parameters_are_refused_naming_the_key(arm, esp, message):
    with pytest.raises(ValueError, match=message):
        build_controller("esp", arm, {"esp": esp})


def test_joint_order_of_the_mapping_and_gains_ramp_time_fallback(arm):
    joints = list(reversed(arm.joint_names))
    K_P = [float(i + 1) for i in range(7)]  # in reversed order
    gains = {k: v[::-1] for k, v in FULL_GAINS.items()}
    cfg = load_config({"joints": joints, "controller": "esp", "esp": {"K_P": K_P},
                       "gains": {**gains, "ramp_time": 0.7, "initial_scale": 0.3}}, arm, partial=True).esp
    np.testing.assert_array_equal(cfg.K_P, K_P[::-1])
    assert cfg.ramp_time == 0.7 and cfg.ramp_from == 0.3
    cfg = load_config({"esp": {"ramp_time": 1.5}, "gains": {**FULL_GAINS, "ramp_time": 0.7}}, arm, partial=True).esp
    assert cfg.ramp_time == 1.5
    with pytest.raises(ValueError, match="joints"):
        load_config({"joints": joints[:-1]}, arm, partial=True)


def test_bad_state_and_reference_are_refused(arm):
    ctrl = build_controller("esp", arm, {})
    x = SpongPlant(arm).at_rest(Q0).measured()
    z = np.zeros(7)
    with pytest.raises(RuntimeError, match="reset"):
        ctrl.step(0.0, x, Reference(Q0, z, z, z, z))
    ctrl.reset(0.0, x)
    bad = MeasuredState(x.q, x.dq, x.theta.copy(), x.dtheta)
    bad.theta[3] = np.nan
    with pytest.raises(ValueError, match="state.theta: non-finite value for joints \\['left_e1'\\]"):
        ctrl.step(0.001, bad, Reference(Q0, z, z, z, z))
    with pytest.raises(ValueError, match="ref.d4q: shape"):
        ctrl.step(0.001, x, Reference(Q0, z, z, z, np.zeros(6)))
    with pytest.raises(KeyError, match="K_XX"):  # only the trigger's gain names are mapped (to K_P)
        ctrl.set_gain_targets({"K_XX": z})
    for name in ("K_PM", "K_PJ"):  # no gains section: no stiffness to take a factor of
        with pytest.raises(ValueError, match="needs the nominal gains"):
            ctrl.set_gain_targets({name: z})
    ctrl.set_gain_targets({"K_DM": z, "K_DJ": z})  # no ESP analogue: ignored


def _k(K, K_PM, K_PJ):
    """UMVIC's static link stiffness K (K_PM + K_PJ) / (K + K_PM), written out (Nm/rad)."""
    return K * (K_PM + K_PJ) / (K + K_PM)


def test_trigger_request_scales_K_P(arm):
    """The trigger's K_PJ request scales ESP's K_P by the ratio of UMVIC's static link stiffness
    k = K (K_PM + K_PJ) / (K + K_PM), request over nominal: decreases at once, restores ramp
    (quintic, gains.ramp_time) back to exactly the frozen K_P, with K_P' = the derivative of
    that ramp; reset forgets the request."""
    nom = [300.0, 300.0, 300.0, 300.0, 80.0, 80.0, 80.0]
    ctrl = build_controller("esp", arm, {"gains": {**FULL_GAINS, "K_PJ": nom, "ramp_time": 2.0}})
    x = SpongPlant(arm).at_rest(Q0).measured()
    ctrl.reset(0.0, x)
    K_P = np.array(ctrl.cfg.K_P)
    req = np.array(nom)
    req[3], req[5] = 50.0, 10.0
    ctrl.set_gain_targets({"K_PJ": req}, 3.0)
    g = ctrl.gains_at(3.0)
    c_e1 = _k(843.0, 200.0, 50.0) / _k(843.0, 200.0, 300.0)  # 0.5: K_PM's floor keeps half
    c_w1 = _k(250.0, 40.0, 10.0) / _k(250.0, 40.0, 80.0)
    assert c_e1 == pytest.approx(0.5) and c_w1 == pytest.approx(50 / 120)
    np.testing.assert_allclose(g[1], K_P * np.where(np.arange(7) == 3, c_e1, np.where(np.arange(7) == 5, c_w1, 1)))
    assert np.all(g[4] == 0.0)
    ctrl.set_gain_targets({"K_PJ": np.array(nom)}, 4.0)
    mid, h = ctrl.gains_at(5.0), 1e-6
    assert K_P[3] * c_e1 < mid[1][3] < K_P[3]
    num = (ctrl.gains_at(5.0 + h)[1] - ctrl.gains_at(5.0 - h)[1]) / (2 * h)
    np.testing.assert_allclose(mid[4], num, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(ctrl.gains_at(6.01)[1], K_P)
    ctrl.set_gain_targets({"K_PJ": req}, 7.0)
    ctrl.reset(7.5, x)
    np.testing.assert_array_equal(ctrl.gains_at(20.0)[1], K_P)


def test_reference_helper_is_consistent():
    """The test reference's derivatives are those of its position (guards the other tests)."""
    ref = SinusoidRamp(Q0, 0.25, 0.35, 0.4, 0.4, 2.0)
    h = 1e-5
    for t in (0.3, 1.7, 4.0):
        a, b, c = ref.sample(t + h), ref.sample(t - h), ref.sample(t)
        for lo, hi in (("q", "dq"), ("dq", "ddq"), ("ddq", "d3q"), ("d3q", "d4q")):
            fd = (getattr(a, lo) - getattr(b, lo)) / (2 * h)
            np.testing.assert_allclose(fd, getattr(c, hi), atol=1e-6 * max(1.0, np.abs(getattr(c, hi)).max()))


def test_trigger_contact_set_with_K_PM_scales_K_P_by_the_stiffness_ratio(arm):
    """A contact set that states K_PM too (e1 10 / 20, w1 2 / 4 Nm/rad) scales K_P by the same
    static-stiffness ratio: e1 0.073, w1 0.058 of nominal (K_PJ alone could not go below
    K K_PM / (K + K_PM), 0.40 / 0.29 of nominal)."""
    ctrl = build_controller("esp", arm, {"gains": {**FULL_GAINS, "ramp_time": 2.0}})
    ctrl.reset(0.0, SpongPlant(arm).at_rest(Q0).measured())
    K_P = np.array(ctrl.cfg.K_P)
    pm, pj = np.array(FULL_GAINS["K_PM"]), np.array(FULL_GAINS["K_PJ"])
    rpm, rpj = pm.copy(), pj.copy()
    rpm[[3, 5]], rpj[[3, 5]] = [10.0, 2.0], [20.0, 4.0]
    ctrl.set_gain_targets({"K_PM": rpm, "K_PJ": rpj, "K_DJ": np.zeros(7)}, 3.0)
    c = np.ones(7)
    c[3] = _k(843.0, 10.0, 20.0) / _k(843.0, 200.0, 300.0)
    c[5] = _k(250.0, 2.0, 4.0) / _k(250.0, 40.0, 80.0)
    assert c[3] == pytest.approx(0.0733, abs=1e-4) and c[5] == pytest.approx(0.0575, abs=1e-4)
    np.testing.assert_allclose(ctrl.gains_at(3.0)[1], K_P * c)
    with pytest.raises(ValueError, match="K_PM request"):
        ctrl.set_gain_targets({"K_PM": np.zeros(7)}, 3.5)
