"""Contact trigger (section VI.C): windowed force norm, threshold, hold time, hysteresis."""

import numpy as np
import pytest

from umvic_ros.control.trigger import ContactTrigger
from umvic_ros.model import ArmModel
from umvic_ros.params import ConfigError, load_config

JOINTS = ("left_s0", "left_s1", "left_e0", "left_e1", "left_w0", "left_w1", "left_w2")
K_NOM = np.array([100.0, 400.0, 300.0, 300.0, 60.0, 60.0, 30.0])
DT = 1e-3
MODEL = ArmModel()


def make(**over):
    sec = {"joints": ["left_e1", "left_w1"], "force_threshold": 8.0, "window": 60, "hold_time": 0.5,
           "hysteresis": 0.8, "K_PJ_contact": [50.0, 10.0]}
    sec.update(over)
    return ContactTrigger(load_config({"trigger": sec}, MODEL, partial=True).trigger, JOINTS, {"K_PJ": K_NOM})


def feed(trig, t0, n, force, dt=DT):
    changes = []
    for k in range(n):
        t = t0 + k * dt
        if trig.update(t, np.r_[force, 0.0, 0.0, 0.0]):
            changes.append((round(t, 9), trig.active))
    return changes, t0 + n * dt


def test_fires_when_window_mean_exceeds_threshold_and_sets_contact_gains():
    trig = make()
    ch, t = feed(trig, 0.0, 200, [0.0, 0.0, 0.0])
    assert ch == [] and not trig.active
    # a step of 10 N: the 60-sample mean passes 8 N after 48 samples (48/60 * 10 = 8, strictly above at 49)
    ch, t = feed(trig, t, 100, [6.0, 8.0, 0.0])
    assert len(ch) == 1 and ch[0][1] is True
    assert ch[0][0] == pytest.approx(0.200 + 48 * DT, abs=1e-9)
    assert list(trig.targets()) == ["K_PJ"]  # only what the contact set states
    k = trig.targets()["K_PJ"]
    assert k[3] == 50.0 and k[5] == 10.0
    np.testing.assert_array_equal(np.delete(k, [3, 5]), np.delete(K_NOM, [3, 5]))
    assert trig.events == 1


def test_norm_of_the_mean_not_mean_of_the_norm():
    # alternating +-20 N on x: each sample has norm 20 > 8, the window mean is 0 -> no contact
    trig = make()
    t = 0.0
    for k in range(300):
        trig.update(t, [20.0 if k % 2 else -20.0, 0, 0, 0, 0, 0])
        t += DT
    assert not trig.active and trig.force_norm < 1e-12


def test_restore_after_hold_time_below_hysteresis_only():
    trig = make()
    _, t = feed(trig, 0.0, 100, [10.0, 0, 0])
    assert trig.active
    # 7 N: below threshold (8) but above restore level (6.4): never restores
    ch, t = feed(trig, t, 2000, [7.0, 0, 0])
    assert ch == [] and trig.active
    # 5 N: below 6.4 once the window mean drops under it; restore hold_time (0.5 s) later
    t_drop = t
    ch, t = feed(trig, t, 1000, [5.0, 0, 0])
    assert len(ch) == 1 and ch[0][1] is False
    # mean goes below 6.4 after ceil((7-6.4)/(7-5)*60) = 18 samples -> first below at sample 18 (index 18)
    assert ch[0][0] == pytest.approx(t_drop + 18 * DT + 0.5, abs=1.5 * DT)
    np.testing.assert_array_equal(trig.targets()["K_PJ"], K_NOM)


def test_excursion_above_restore_level_restarts_the_hold():
    trig = make(window=1, hold_time=0.1)
    feed(trig, 0.0, 1, [10.0, 0, 0])
    assert trig.active
    _, t = feed(trig, 1.0, 50, [0.0, 0, 0])       # 0.05 s below
    _, t = feed(trig, t, 1, [7.0, 0, 0])          # back above 6.4: hold restarts
    ch, _ = feed(trig, t, 150, [0.0, 0, 0])
    assert ch and ch[0][0] == pytest.approx(t + 0.1, abs=1e-9)


def test_no_fire_before_window_full_and_window_seconds_measured():
    trig = make()
    ch, _ = feed(trig, 0.0, 59, [100.0, 0, 0], dt=0.01)
    assert ch == [] and not trig.active
    assert trig.window_seconds() == pytest.approx(0.6, rel=1e-9)   # 60 samples at 100 Hz
    ch, _ = feed(trig, 0.59, 1, [100.0, 0, 0], dt=0.01)
    assert trig.active


def test_rejects_nonfinite_and_backwards_time_and_tare():
    trig = make()
    feed(trig, 0.0, 60, [3.0, 4.0, 0.0])
    assert trig.force_norm == pytest.approx(5.0)
    assert not trig.update(1.0, [np.nan, 0, 0, 0, 0, 0])
    assert not trig.update(0.001, [1e3, 0, 0, 0, 0, 0])  # earlier than the last sample
    assert trig.rejected == 2 and trig.force_norm == pytest.approx(5.0)
    np.testing.assert_allclose(trig.tare(), [3.0, 4.0, 0.0])
    feed(trig, 0.1, 60, [3.0, 4.0 + 9.0, 0.0])
    assert trig.force_norm == pytest.approx(9.0) and trig.active


def test_nominal_change_keeps_contact_values_on_trigger_joints():
    trig = make()
    feed(trig, 0.0, 100, [10.0, 0, 0])
    new = K_NOM * 1.5
    trig.set_nominal({"K_PJ": new})
    k = trig.targets()["K_PJ"]
    assert k[3] == 50.0 and k[0] == new[0]
    assert trig.clear() and np.array_equal(trig.targets()["K_PJ"], new)


@pytest.mark.parametrize("over, key", [
    ({"force_threshold": 0.0}, "force_threshold"),
    ({"force_threshold": float("nan")}, "force_threshold"),
    ({"window": 0}, "window"),
    ({"window": 2.5}, "window"),
    ({"hysteresis": 1.5}, "hysteresis"),
    ({"hold_time": -1.0}, "hold_time"),
    ({"joints": ["left_e9"]}, "joints"),
    ({"joints": ["left_e1", "left_e1"]}, "joints"),
    ({"K_PJ_contact": [1.0]}, "K_PJ_contact"),
    ({"K_PJ_contact": [1.0, -2.0]}, "K_PJ_contact"),
    ({"forse_threshold": 3.0}, "unknown"),
])
def test_invalid_config_names_the_key(over, key):
    with pytest.raises(ConfigError, match=key):
        make(**over)


# ------------------------------------------------- the contact set: any of the four gains
NOMINAL = {"K_PM": np.array([200.0] * 4 + [40.0] * 3), "K_DM": np.array([10.0] * 4 + [2.0] * 3),
           "K_PJ": np.array([300.0] * 4 + [80.0] * 3), "K_DJ": np.array([5.0] * 4 + [1.0] * 3)}


def make_set(contact, **over):
    sec = {"joints": ["left_e1", "left_w1"], "contact": contact, **over}
    return ContactTrigger(load_config({"trigger": sec}, MODEL, partial=True).trigger, JOINTS, NOMINAL)


def test_contact_set_targets_every_gain_it_states_and_only_those():
    trig = make_set({"K_PM": [10.0, 2.0], "K_PJ": [20.0, 4.0], "K_DJ": [30.0, 0.0]})
    assert trig.cfg.wrench_source == "topic"
    out = trig.targets()
    assert sorted(out) == ["K_DJ", "K_PJ", "K_PM"]  # K_DM not stated: not touched
    for g, v in out.items():
        np.testing.assert_array_equal(v, NOMINAL[g])  # not in contact: nominal
    feed(trig, 0.0, 100, [10.0, 0, 0])
    out = trig.targets()
    np.testing.assert_array_equal(out["K_PM"], [200, 200, 200, 10, 40, 2, 40])
    np.testing.assert_array_equal(out["K_PJ"], [300, 300, 300, 20, 80, 4, 80])
    np.testing.assert_array_equal(out["K_DJ"], [5, 5, 5, 30, 1, 0, 1])


def test_older_key_is_the_contact_K_PJ_and_wins_with_a_warning():
    cfg = load_config({"trigger": {"joints": ["left_e1", "left_w1"], "K_PJ_contact": [50.0, 10.0],
                                   "contact": {"K_PM": [10.0, 2.0], "K_PJ": [20.0, 4.0]}}}, MODEL, partial=True)
    np.testing.assert_array_equal(cfg.trigger.contact["K_PJ"], [50.0, 10.0])
    np.testing.assert_array_equal(cfg.trigger.contact["K_PM"], [10.0, 2.0])
    assert any("K_PJ_contact [50.0, 10.0] is the contact K_PJ" in w for w in cfg.warnings)
    same = load_config({"trigger": {"K_PJ_contact": [20.0, 4.0], "contact": {"K_PJ": [20.0, 4.0]}}}, MODEL,
                       partial=True)
    assert not [w for w in same.warnings if "K_PJ_contact" in w]


def test_nominal_must_cover_the_contact_set():
    cfg = load_config({"trigger": {"contact": {"K_PM": [10.0, 2.0]}}}, MODEL, partial=True).trigger
    with pytest.raises(ValueError, match="states K_PM but no nominal K_PM"):
        ContactTrigger(cfg, JOINTS, {"K_PJ": K_NOM})


@pytest.mark.parametrize("over, match", [
    ({"contact": {"K_PM": [10.0]}}, r"trigger\.contact\.K_PM: 1 values for 2 trigger joints"),
    ({"contact": {"K_PM": [0.0, 2.0]}}, r"trigger\.contact\.K_PM\[0\]: 0 outside \(0, 100000\]"),
    ({"contact": {"K_PJ": [-1.0, 2.0]}}, r"trigger\.contact\.K_PJ\[0\]"),
    ({"contact": {"K_DM": [1.0, float("nan")]}}, r"trigger\.contact\.K_DM\[1\]"),
    ({"contact": {"K_DJ": [1.0, 2.0, 3.0]}}, r"trigger\.contact\.K_DJ: 3 values"),
    ({"contact": {"K_XX": [1.0, 2.0]}}, r"trigger\.contact\.K_XX: unknown key"),
    ({"contact": {}, "enabled": True}, r"trigger\.contact: required"),
    ({"contact": {"K_PJ": [1.0, 2.0]}, "wrench_source": "sensor"}, r"trigger\.wrench_source: 'sensor' is not one of"),
])
def test_contact_set_refusals_name_the_key(over, match):
    with pytest.raises(ConfigError, match=match):
        load_config({"trigger": {"joints": ["left_e1", "left_w1"], **over}}, MODEL, partial=True)


def test_window_in_floats_equals_the_numpy_formulas_bit_for_bit():
    """The window kept as Python floats gives the bits of the numpy formulation: running (3,) sum
    with the oldest row subtracted, the row-wise resync every 16 windows, f_bar = sum / n - offset,
    |f_bar| = np.linalg.norm; over 4000 samples of mixed magnitude, with a tare on the way."""
    trig = make(window=60, enabled=False)
    rng = np.random.default_rng(7)
    W = 60
    forces, times, s, count, head, off = np.zeros((W, 3)), np.zeros(W), np.zeros(3), 0, 0, np.zeros(3)
    for k in range(4000):
        f = rng.normal(0.0, 10.0 ** rng.uniform(-3, 3), 3)
        t = k * 1e-3 + rng.uniform(0, 1e-4)
        trig.update(t, np.r_[f, 0.0, 0.0, 0.0])
        if count >= W:
            s -= forces[head]
        forces[head], times[head] = f, t
        s += f
        head, count = (head + 1) % W, count + 1
        if count % (16 * W) == 0:
            s = forces.sum(axis=0)
        n = min(count, W)
        want = float(np.linalg.norm(s / n - off))
        assert trig.force_norm.hex() == want.hex(), k
        if k == 2500:
            off = s / n
            assert trig.tare().tobytes() == off.tobytes()
    assert trig.mean_force.tobytes() == (s / W - off).tobytes()
    dt = (times[(head - 1) % W] - times[(head - W) % W]) / (W - 1)
    assert trig.window_seconds().hex() == float(dt * W).hex()
