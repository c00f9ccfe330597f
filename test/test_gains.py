"""control/gains.py: the gain schedule (V.A-V.C, eq. 38) and the gain validation."""

import numpy as np
import pytest

from umvic_ros.control.gains.gainset import DJ, DM, PJ, PM, GainError, GainSet
from umvic_ros.control.gains.schedule import GainSchedule
from umvic_ros.control.gains.validation import gravity_gradient_samples, validate_gains
from umvic_ros.model import ArmModel

N = 7
NOMINAL = {
    "K_PM": [200.0] * 4 + [40.0] * 3,
    "K_DM": [10.0] * 4 + [2.0] * 3,
    "K_PJ": [300.0] * 4 + [80.0] * 3,
    "K_DJ": [5.0] * 4 + [1.0] * 3,
}
DT = 5e-4
#: the rules a schedule takes besides its targets (rest thresholds of config/umvic.yaml, no bring-up scaling)
RULES = {"initial_scale": 1.0, "rest_velocity": 0.01, "rest_error": 2e-3}


def schedule(targets, ramp_time, **kw):
    """A GainSchedule with RULES unless given."""
    return GainSchedule(targets, ramp_time, **{**RULES, **kw})


@pytest.fixture(scope="module")
def model():
    return ArmModel()


@pytest.fixture(params=["floats", "arrays"], autouse=False)
def ramp_path(request, monkeypatch):
    """Both implementations of the ramp hot path (plain floats for few ramps, numpy for many)."""
    import umvic_ros.control.gains.schedule as G

    monkeypatch.setattr(G, "FEW_RAMPS", 32 if request.param == "floats" else 0)
    return request.param


def _moving():
    return np.zeros(N), np.full(N, 0.05), np.zeros(N)  # th_E, th_E', q_ES


def _run(s, t0, t1, th_E, dth_E, q_ES):
    Ks, Rs, ts = [], [], []
    for t in np.arange(t0, t1 + 0.5 * DT, DT):
        K, R, _ = s.update(t, th_E, dth_E, q_ES)
        Ks.append(K.array.copy())
        Rs.append(R.array.copy())
        ts.append(t)
    return np.array(ts), np.array(Ks), np.array(Rs)


# ------------------------------------------------------------------ schedule
def test_bring_up_ramp_reaches_targets_with_consistent_rate(ramp_path):
    s = schedule(NOMINAL, 2.0, n=N, initial_scale=0.1)
    s.reset(0.0)
    ts, K, R = _run(s, 0.0, 2.5, *_moving())
    target = GainSet.from_mapping(NOMINAL, N).array
    assert np.allclose(K[0], 0.1 * target)
    i2 = int(round(2.0 / DT))
    assert np.allclose(K[i2], target) and not s.ramping
    assert np.all(R[i2 + 1:] == 0.0)
    # K(t_{k+1}) - K(t_k) = integral of K' over the interval: the trapezoid of the reported
    # rates agrees to O(dt^3) (2e-8 here, against steps of up to 0.13 Nm/rad); the forward
    # (zero-order-hold) estimate K' dt that the law's eq. (38) uses agrees to O(dt^2)
    dK = np.diff(K, axis=0)
    assert np.abs(dK).max() > 0.1
    assert np.abs(dK - 0.5 * (R[1:] + R[:-1]) * DT).max() < 1e-7
    assert np.abs(dK - R[:-1] * DT).max() < 1e-4
    # quintic smoothstep: midway the rate peaks at 1.875 dK / ramp_time
    mid = int(round(1.0 / DT))
    assert R[mid, PJ, 0] == pytest.approx(1.875 * (300.0 - 30.0) / 2.0, rel=1e-6)
    assert np.all(np.diff(K[:, PM, 0]) >= 0.0)  # monotone


def test_idle_path_returns_the_same_buffers_with_zero_rates():
    s = schedule(NOMINAL, 2.0, n=N)
    K1, R1, e1 = s.update(0.0, *_moving())
    K2, R2, e2 = s.update(DT, *_moving())
    assert K1 is K2 and R1 is R2 and e1 == e2 == 0.0
    assert np.all(R2.array == 0.0)
    assert np.allclose(K2.K_PJ, NOMINAL["K_PJ"])


def test_increase_suspended_while_motor_error_rate_is_zero(ramp_path):
    """Theorem 2: K' = 0 while th_E' ~ 0, unless also th_E ~ q_ES ~ 0 on that joint (V.C)."""
    s = schedule(NOMINAL, 2.0, n=N, rest_velocity=1e-3, rest_error=1e-3)
    s.update(0.0, *_moving())
    low = np.array(NOMINAL["K_PJ"]) * 0.5
    s.set_targets({"K_PJ": low})
    s.update(DT, *_moving())
    s.set_targets({"K_PJ": NOMINAL["K_PJ"]})  # restore: ramps up
    th_E = np.full(N, 0.01)
    q_ES = np.zeros(N)
    q_ES[3] = 0.02  # joint e1 is off its reference; all others at rest on it
    th_E[:] = 0.0
    th_E[3] = 0.005
    dth_E = np.zeros(N)
    ts, K, R = _run(s, 2 * DT, 1.0, th_E, dth_E, q_ES)
    assert np.all(K[:, PJ, 3] == low[3]) and np.all(R[:, PJ, 3] == 0.0)  # e1 held
    assert s.suspended[PJ, 3] and s.suspended_updates > 0
    assert K[-1, PJ, 0] > low[0] + 1.0  # s0 at rest on its reference: ramps (V.C)
    # motion resumes -> e1 ramps too
    ts, K2, R2 = _run(s, 1.0 + DT, 1.5, th_E, np.full(N, 0.05), q_ES)
    assert K2[-1, PJ, 3] > low[3] + 1.0 and R2[-1, PJ, 3] > 0.0
    # damping gains never suspend: the K_DM channel is unaffected by the rule
    assert not s.suspended[DM].any() and not s.suspended[DJ].any()


def test_decrease_is_abrupt_and_releases_the_stored_energy(ramp_path):
    s = schedule(NOMINAL, 2.0, n=N)
    s.update(0.0, *_moving())
    th_E = np.linspace(0.01, 0.07, N)
    q_ES = np.linspace(-0.03, 0.03, N)
    new_PJ = np.array(NOMINAL["K_PJ"])
    new_PJ[[3, 5]] = [50.0, 10.0]
    new_PM = np.array(NOMINAL["K_PM"])
    new_PM[0] = 150.0
    s.set_targets({"K_PJ": new_PJ, "K_PM": new_PM}, 0.1)
    K, R, released = s.update(DT, th_E, np.full(N, 0.05), q_ES)
    assert np.array_equal(K.K_PJ, new_PJ) and np.array_equal(K.K_PM, new_PM)
    expect = 0.5 * (250.0 * q_ES[3] ** 2 + 70.0 * q_ES[5] ** 2) + 0.5 * 50.0 * th_E[0] ** 2
    assert released == pytest.approx(expect, rel=1e-12)
    assert s.released_total == pytest.approx(expect, rel=1e-12)
    assert not s.ramping and np.all(R.array == 0.0)
    # the energy really is the drop of the two V terms (eq. 13)
    V = lambda kpm, kpj: 0.5 * th_E @ (kpm * th_E) + 0.5 * q_ES @ (kpj * q_ES)  # noqa: E731
    assert V(np.array(NOMINAL["K_PM"]), np.array(NOMINAL["K_PJ"])) - V(new_PM, new_PJ) == pytest.approx(released)


def test_retarget_mid_ramp_and_decrease_during_ramp(ramp_path):
    s = schedule(NOMINAL, 1.0, n=N, initial_scale=0.5)
    s.reset(0.0)
    _run(s, 0.0, 0.5, *_moving())
    k_mid = s.gains.K_PJ[3]
    assert 150.0 < k_mid < 300.0
    s.set_targets({"K_PJ": np.full(N, 100.0)})  # below the current value: drop at once
    K, R, rel = s.update(0.5 + DT, *_moving())
    assert K.K_PJ[3] == 100.0 and R.K_PJ[3] == 0.0
    s.set_targets({"K_PJ": np.full(N, 400.0)})
    ts, K, R = _run(s, 0.5 + 2 * DT, 2.0, *_moving())
    assert np.allclose(K[-1, PJ], 400.0)
    assert np.all(np.diff(K[:, PJ, 3]) >= -1e-9)  # monotone up to round-off


def test_schedule_rejects_bad_targets():
    s = schedule(NOMINAL, 2.0, n=N)
    with pytest.raises(KeyError, match="K_XX"):
        s.set_targets({"K_XX": np.ones(N)})
    with pytest.raises(GainError, match="not finite"):
        s.set_targets({"K_PJ": [1.0, np.nan, 1, 1, 1, 1, 1]})
    with pytest.raises(GainError, match="3 values for 7"):
        s.set_targets({"K_PJ": [1.0, 2.0, 3.0]})
    with pytest.raises(GainError, match="ramp_time"):
        schedule(NOMINAL, 0.0, n=N)


# ---------------------------------------------------------------- validation
def test_default_gains_accepted_without_warning(model):
    rep = validate_gains(NOMINAL, model)
    assert rep.warnings == []
    assert rep.lambda_min > 50.0  # Nm/rad of margin over the sampled workspace
    # the numbers of the design note's example: K = 843, K_PM = 100 -> 262 < K_PJ < 1424
    rep100 = validate_gains({**NOMINAL, "K_PM": [100.0] * 7, "K_PJ": [300.0] * 7}, model)
    assert rep100.band[0] == pytest.approx([262.31, 1423.69], abs=0.01)


def test_band_violation_is_a_warning_not_a_refusal(model):
    g = {**NOMINAL, "K_PJ": [300.0, 300.0, 300.0, 1700.0, 80.0, 80.0, 80.0]}
    rep = validate_gains(g, model, conversion="switching")
    assert len(rep.warnings) == 1 and "left_e1" in rep.warnings[0] and "1700" in rep.warnings[0]
    rep_l = validate_gains(g, model, conversion="linear_c0")  # T_ML's band is wider: inside
    assert rep_l.warnings == []


@pytest.mark.parametrize("key,value,match", [
    ("K_PM", 0.0, "K_PM of left_e0 = 0; must be > 0"),
    ("K_PJ", -1.0, "K_PJ of left_e0 = -1; must be > 0"),
    ("K_DM", -0.5, "K_DM of left_e0 = -0.5; must be >= 0"),
    ("K_DJ", np.inf, "K_DJ of left_e0: inf is not finite"),
])
def test_refuses_bad_values_naming_the_joint(model, key, value, match):
    g = {k: list(v) for k, v in NOMINAL.items()}
    g[key][2] = value
    with pytest.raises(GainError, match=match):
        validate_gains(g, model)


def test_contact_set_may_zero_K_PJ_but_nominal_may_not(model):
    g = {**NOMINAL, "K_PJ": [300.0, 300.0, 300.0, 0.0, 80.0, 0.0, 80.0]}
    rep = validate_gains(g, model, label="contact")
    assert rep.lambda_min > 0.0
    with pytest.raises(GainError, match="K_PJ of left_e1 = 0"):
        validate_gains(g, model, label="nominal")


def _net_link_stiffness(model, gains, q_d, h=1e-6):
    """Independent check from the law's equations (simplified conversion, at rest): the motor
    settles where K (th - q) = K_PM (th_d - th) + K_PJ (q_d - q) + K (th_d - q_d), th_d = q_d +
    K^-1 g(q_d); the net link torque is f(q) = K (th(q) - q) - g(q). Returns -df/dq."""
    K = model.sea.K
    kpm, kpj = np.asarray(gains["K_PM"]), np.asarray(gains["K_PJ"])
    th_d = q_d + model.gravity(q_d) / K

    def f(q):
        th = (K * q + kpm * th_d + kpj * (q_d - q) + K * (th_d - q_d)) / (K + kpm)
        return K * (th - q) - model.gravity(q)

    Jf = np.array([(f(q_d + h * e) - f(q_d - h * e)) / (2 * h) for e in np.eye(model.n)]).T
    return -0.5 * (Jf + Jf.T)


def test_hold_equilibrium_check_refuses_what_is_unstable(model):
    """Too-low gains for the gravity gradient: refused, naming the joint and the numbers; the
    refusal is right: at the reported pose the closed loop's static stiffness is indefinite."""
    weak = {**NOMINAL, "K_PM": [2.0] * 7, "K_PJ": [5.0] * 7}
    with pytest.raises(GainError) as ei:
        validate_gains(weak, model)
    msg = str(ei.value)
    assert "left_s1" in msg and "lambda_min" in msg and "(2 + 5)/(1 + 2/843)" in msg
    samples = gravity_gradient_samples(model)
    H = samples.G.copy()
    c = (2.0 + 5.0) / (1 + 2.0 / model.sea.K)
    H[:, np.arange(7), np.arange(7)] += c
    k = int(np.argmin(np.linalg.eigvalsh(H)[:, 0]))
    assert np.linalg.eigvalsh(_net_link_stiffness(model, weak, samples.q[k]))[0] < 0.0
    # and the accepted default set is stable at that same pose
    assert np.linalg.eigvalsh(_net_link_stiffness(model, NOMINAL, samples.q[k]))[0] > 0.0


def test_hold_check_boundary_is_the_gravity_gradient(model):
    """Scale the gains: the smallest accepted scale sits where min lambda(diag(c) + G) = 0."""
    samples = gravity_gradient_samples(model)
    assert 40.0 < samples.G_norm_max < 80.0  # Nm/rad, Baxter's left arm
    base = {k: np.asarray(v) for k, v in NOMINAL.items()}

    def ok(s):
        try:
            validate_gains({**base, "K_PM": base["K_PM"] * s, "K_PJ": base["K_PJ"] * s}, model)
            return True
        except GainError:
            return False

    lo, hi = 1e-3, 1.0
    assert not ok(lo) and ok(hi)
    for _ in range(20):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    kpm, kpj = base["K_PM"] * hi, base["K_PJ"] * hi
    c = (kpm + kpj) / (1 + kpm / model.sea.K)
    H = samples.G.copy()
    H[:, np.arange(7), np.arange(7)] += c
    assert abs(np.linalg.eigvalsh(H)[:, 0].min()) < 0.01 * c.max()


def test_motor_pd_uses_K_PM_only(model):
    g = {**NOMINAL, "K_PJ": [0.0] * 7, "K_DJ": [0.0] * 7}
    rep = validate_gains(g, model, link_terms=False)
    assert rep.band is None and rep.lambda_min > 0.0
    assert np.allclose(rep.c, np.array(NOMINAL["K_PM"]) / (1 + np.array(NOMINAL["K_PM"]) / model.sea.K))
    with pytest.raises(GainError, match="left_s1"):
        validate_gains({**g, "K_PM": [10.0] * 7}, model, link_terms=False)


# ------------------------------------------------- the contact set (trigger.contact)
def test_link_stiffness_is_the_hold_stiffness_of_the_law(model):
    """k = K (K_PM + K_PJ) / (K + K_PM) per joint is the diagonal of the static stiffness of the
    law's hold minus the gravity gradient (the independent check above), for the nominal set and
    for a contact set that lowers K_PM as well as K_PJ; K_PJ alone cannot go below the floor
    K K_PM / (K + K_PM) (e1 162, w1 35 Nm/rad with the nominal K_PM)."""
    from umvic_ros.control.gains.validation import contact_gain_set, link_stiffness

    nom = GainSet(np.array([NOMINAL[k] for k in ("K_PM", "K_DM", "K_PJ", "K_DJ")]))
    c = contact_gain_set(nom, [3, 5], {"K_PM": [10.0, 2.0], "K_PJ": [20.0, 4.0]})
    np.testing.assert_array_equal(c.K_DM, nom.K_DM)  # a gain left out keeps its nominal values
    np.testing.assert_array_equal(np.delete(c.K_PM, [3, 5]), np.delete(nom.K_PM, [3, 5]))
    K = np.asarray(model.sea.K)
    q = np.array([0.0, 0.78, 0.0, 0.68, 0.0, 0.0, 0.0])
    G = model.gravity_jacobian(q)
    for gs in (nom, c):
        H = _net_link_stiffness(model, gs.as_dict(), q)
        np.testing.assert_allclose(np.diag(H - 0.5 * (G + G.T)), link_stiffness(gs, K), rtol=1e-6)
    k = link_stiffness(c, K)
    np.testing.assert_allclose(k[[3, 5]], [843 * 30 / 853, 250 * 6 / 252], rtol=1e-12)  # 29.6, 5.95
    np.testing.assert_allclose(link_stiffness(nom, K)[[3, 5]], [843 * 500 / 1043, 250 * 120 / 290])
    floor = link_stiffness(contact_gain_set(nom, [3, 5], {"K_PJ": [0.0, 0.0]}), K)
    np.testing.assert_allclose(floor[[3, 5]], [843 * 200 / 1043, 250 * 40 / 290])  # 161.7, 34.5
    with pytest.raises(GainError, match="unknown gain 'K_XX'"):
        contact_gain_set(nom, [3, 5], {"K_XX": [1.0, 1.0]})


def test_contact_set_with_K_PM_is_validated_like_the_nominal_set(model):
    """Through the loader (params/sections.check_gains): a contact set stating K_PM and K_PJ
    (e1 10 / 20, w1 2 / 4 Nm/rad: k = 29.6 / 6.0 Nm/rad) passes the hold check over the joint
    box with lambda_min > 3 Nm/rad and is reported as the "contact" GainReport; at half those
    values (e1 k = 14.9 Nm/rad, below the gravity gradient it must hold against) the set is
    refused at load and at runtime, naming the contact set and e1; K_PM = 0 is refused by the
    schema."""
    from umvic_ros.params import ConfigError, load_config_file
    from umvic_ros.params.update import updated
    from umvic_ros.paths import config_path

    cfg = load_config_file(config_path("umvic.yaml"), model)
    good = cfg.updated({"trigger.K_PJ_contact": [], "trigger.contact.K_PM": [10.0, 2.0],
                        "trigger.contact.K_PJ": [20.0, 4.0]})
    rep = {r.label: r for r in good.reports["gains"]}["contact"]
    assert rep.lambda_min > 3.0
    np.testing.assert_allclose(rep.c[[3, 5]], [843 * 30 / 853, 250 * 6 / 252])
    half = {"trigger.K_PJ_contact": [], "trigger.contact.K_PM": [5.0, 1.0], "trigger.contact.K_PJ": [10.0, 2.0]}
    with pytest.raises(ConfigError, match=r"contact gains: the hold equilibrium .* unstable .*left_e1"):
        cfg.updated(half)
    with pytest.raises(ConfigError, match=r"contact gains"):
        updated(cfg, half)
    with pytest.raises(ConfigError, match=r"trigger\.contact\.K_PM\[1\]: 0 outside"):
        cfg.updated({"trigger.contact.K_PM": [10.0, 0.0]})
