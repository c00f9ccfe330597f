"""Worlds of umvic_ros.sim: the button, the wrench estimate, contact events, placement rules."""

import numpy as np
import pytest

pytest.importorskip("mujoco")  # the simulator: pip only (no rosdep key); skipped on a robot PC without it

import mujoco
import yaml

from umvic_ros.model import ArmModel
from umvic_ros.paths import config_path
from umvic_ros.sim import WORLD_NAMES, SeaArmSim
from umvic_ros.sim.probe import Probe, button_probe, quintic

NOISE_FREE = {"sensors": {"noise": {"dq": 0.0, "dtheta": 0.0, "tau_s": 0.0},
                          "quantisation": {"q": 0.0, "theta": 0.0}}}


@pytest.fixture(scope="module")
def arm():
    return ArmModel()


def hold(sim, seconds, extra=None):
    """Command the static holding torque g(q0) (the arm stays put when nothing touches it)."""
    tau = sim.model.gravity(sim.world.start_pose)
    for _ in range(int(round(seconds / sim.control_dt))):
        if extra:
            extra(sim)
        sim.step(tau)


@pytest.mark.parametrize("factor, pressed", [(1.1, True), (0.9, False)])
def test_scripted_press_latches_only_above_the_press_force(arm, factor, pressed):
    sim = SeaArmSim("bar_button", model=arm)
    bt = sim.world.resolved["button"]
    cap = mujoco.mj_name2id(sim.m, mujoco.mjtObj.mjOBJ_BODY, "button_cap")

    def press(s):
        s.d.xfrc_applied[cap, :3] = factor * bt["press_force"] * bt["direction"]

    hold(sim, 1.0, press)
    assert sim.events()["button_pressed"] is pressed
    depth = sim.truth()["button_position"]
    if pressed:
        assert depth >= bt["travel"] - 0.0005
        sim.d.xfrc_applied[cap] = 0.0
        hold(sim, 0.5)
        assert sim.truth()["button_position"] < 0.2 * bt["travel"]  # the spring returns the cap ...
        assert sim.events()["button_pressed"]  # ... but the event stays latched
    else:  # stopped on the spring short of the bottom, where preload + k x balances the push
        k, pre = bt["stiffness"], bt["preload"]
        assert depth == pytest.approx((factor * bt["press_force"] - pre) / k, abs=2e-4)
    assert not sim.events()["contact"]  # the arm never touched it


def test_joint_torque_wrench_estimate_matches_true_contact_force_at_rest(arm):
    """The probe holds the hand pressed against the (rigid) button cap; once at rest the
    joint-torque estimate's force equals the true total contact force within 2 % + 0.1 N
    (noise off). The hand F/T option sees the same contact (it is on the hand)."""
    sim = SeaArmSim("bar_button", model=arm, overrides={**NOISE_FREE, "button": {"press_force": 7000.0}})
    w = sim.world
    sim.reset(w.path(0.85))
    sim.tare_wrench()
    Probe(sim).run(lambda t: w.path(0.85 + quintic(t / 2.0) * 0.3), 4.0, record_every=1000)
    assert np.abs(sim.truth()["dq"]).max() < 1e-3  # at rest
    f_true = sim.truth()["contact_force"]
    f_est = sim.sensors().wrench[:3]
    assert np.linalg.norm(f_true) > 5.0
    assert np.linalg.norm(f_est - f_true) < 0.02 * np.linalg.norm(f_true) + 0.1
    np.testing.assert_allclose(sim.hand_wrench_true()[:3], f_true, atol=1e-9)
    assert sim.events()["contact_button"]
    # in contact: truth_into is truth_vector(truth()) bit for bit (sim/truth.py)
    from umvic_ros.sim.truth import TRUTH_SIZE, truth_offsets, truth_vector

    row = sim.truth_into(np.full(TRUTH_SIZE, np.nan))
    assert row.tobytes() == truth_vector(sim.truth()).tobytes()
    assert np.linalg.norm(row[truth_offsets()["contact_force"]]) > 5.0


def test_hand_ft_option_does_not_see_forearm_contact(arm):
    """The person pushes the forearm: the joint-torque estimate sees it, a hand F/T does not."""
    q = None
    out = {}
    for src in ("joint_torque_estimate", "hand_ft"):
        sim = SeaArmSim("phri", model=arm, overrides={**NOISE_FREE, "sensors": {**NOISE_FREE["sensors"],
                                                                                 "wrench_source": src}})
        q = sim.world.path(sim.world.data["person"]["contact_fraction"])
        sim.reset(q)
        sim.tare_wrench()
        probe = Probe(sim)
        rec = probe.run(lambda t: q, 6.5, record_every=100)
        out[src] = (rec, sim)
    rec, sim = out["joint_torque_estimate"]
    assert rec["events"][-1]["contact_person"]
    assert rec["true_force"][-1] > 3.0
    assert rec["sensed_force_avg"][-1] > 0.5 * rec["true_force"][-1]
    rec_ft, sim_ft = out["hand_ft"]
    assert np.linalg.norm(sim_ft.sensors().wrench) < 1e-9


def test_person_pushes_only_in_the_scripted_windows(arm):
    sim = SeaArmSim("phri", model=arm)
    q = sim.world.path(sim.world.data["person"]["contact_fraction"])
    sim.reset(q)
    rec = Probe(sim).run(lambda t: q, 16.0, record_every=200)
    t = rec["t"]
    contact = np.array([e["contact_person"] for e in rec["events"]])
    pushes = sim.world.data["person"]["pushes"]
    inside = np.zeros_like(t, bool)
    for p in pushes:
        inside |= (t > p["start"] + 0.2) & (t < p["start"] + p["duration"])
    assert contact[inside].all()
    ramp = sim.world.data["person"]["ramp_time"]
    far = np.ones_like(t, bool)
    for p in pushes:
        far &= (t < p["start"] - ramp) | (t > p["start"] + p["duration"] + ramp + 0.2)
    assert not contact[far].any()
    assert sim.events()["first_contact_time"] == pytest.approx(pushes[0]["start"], abs=ramp)


def test_bar_lies_in_the_hand_path_and_bar_passed_latches(arm):
    """Rule check: along the nominal path without the bar the wrist passes it; with the bar,
    the probe's hand meets it near the rule's contact fraction."""
    free = SeaArmSim("bar", model=arm)
    w = free.world
    fr = w.data["bar"]["contact_fraction"]
    passed = [w.bar_passed(arm.frame_pose(w.path(f), "left_wrist")[0]) for f in np.linspace(0, 1, 21)]
    assert not passed[0] and passed[-1]
    T = 6.0
    sim = SeaArmSim("bar", model=arm)
    rec = Probe(sim).run(lambda t: w.path(quintic(t / T)), 1.2 * fr * T, record_every=20)
    i = next(k for k, e in enumerate(rec["events"]) if e["contact_bar"])
    # path fraction reached by the reference when contact began
    f_contact = quintic(rec["t"][i] / T)
    assert abs(f_contact - fr) < 0.08


def test_button_press_force_follows_the_probe_rule():
    """Re-run the rule's fixed-gain probe: the frozen press force lies between the true forces
    at which the sensed averaged wrench crosses the two trigger thresholds, and equals the
    rule's midpoint within 0.5 N; the frozen `measured` figures are reproduced."""
    data = yaml.safe_load(config_path("worlds", "bar_button.yaml").read_text())
    r = button_probe("bar_button", seed=0, rigid=True)
    lo, hi = r["true_force_at_threshold_N"]
    F = data["button"]["press_force"]
    assert lo < F < hi
    assert abs(F - 0.5 * (lo + hi)) <= 0.5
    np.testing.assert_allclose([lo, hi], data["button"]["probe"]["measured"]["true_force_at_threshold_N"], atol=0.02)


@pytest.mark.parametrize("name", WORLD_NAMES)
def test_every_world_loads_starts_at_rest_and_free_of_contact(arm, name):
    sim = SeaArmSim(name, model=arm)
    assert sim.world_hash and len(sim.world_hash) == 64
    hold(sim, 0.2)
    assert not sim.events()["contact"]
    assert np.abs(sim.truth()["q"] - sim.world.start_pose).max() < 1e-9
    assert sim.world.data["sensors"]["wrench_source"] == "joint_torque_estimate"


def test_worlds_share_start_pose_sensors_and_the_bar():
    """The rule says: one start pose, one sensor model for all worlds; bar_button's bar is bar's."""
    docs = {n: yaml.safe_load(config_path("worlds", f"{n}.yaml").read_text()) for n in WORLD_NAMES}
    for n in WORLD_NAMES:
        assert docs[n]["start_pose"] == docs["free"]["start_pose"], n
        assert docs[n]["sensors"] == docs["free"]["sensors"], n
    for key in ("bar", "placement_path", "contact", "physics"):
        assert docs["bar_button"][key] == docs["bar"][key], key
    assert docs["phri"]["placement_path"] == docs["bar"]["placement_path"]
