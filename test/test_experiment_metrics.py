"""metrics.json from a bag: the issue-5 keys, per-joint numbers against a synthetic run whose
answers are known, and message loss reported (not hidden)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("rosbags")  # bags: pip only (no rosdep key); skipped on a robot PC without it

from run_bag import JOINTS, TAU_MAX, write_run_bag
from umvic_ros.bags.run import Run
from umvic_ros.bags.run import match_stamps
from umvic_ros.experiments.metrics import compute_metrics

REQUIRED = {"experiment", "world", "world_hash", "controller", "duration_s", "joints", "energy",
            "command_smoothness", "torque_chatter_max_Nm", "max_command_step_Nm", "trigger_events",
            "messages_published", "messages_recorded"}
PER_JOINT = {"rms_error_rad", "max_abs_torque_Nm", "max_abs_torque_cmd_Nm", "saturation_samples",
             "torque_chatter_Nm", "max_command_step_Nm"}


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    path = tmp_path_factory.mktemp("m") / "bag"
    return path, write_run_bag(path, rate_hz=200.0, duration_s=2.5, drop_every=10)


def test_keys_and_known_numbers(synthetic):
    path, syn = synthetic
    published = {"/torque_command": syn.steps, "/joint_states": syn.steps}
    m = compute_metrics(Run(path), messages_published=published, extra={"wall_time_s": 1.5})
    json.dumps(m, allow_nan=False)  # strict JSON
    assert REQUIRED <= set(m)
    assert m["experiment"] == "synthetic" and m["world"] == "free" and m["controller"] == "umvic"
    assert m["wall_time_s"] == 1.5
    assert m["duration_s"] == pytest.approx(syn.duration_s - 1 / syn.rate_hz)
    assert list(m["joints"]) == list(JOINTS)
    for i, j in enumerate(JOINTS):
        pj = m["joints"][j]
        assert PER_JOINT <= set(pj)
        # a sine error of amplitude a over whole periods has RMS a / sqrt(2)
        assert pj["rms_error_rad"] == pytest.approx(syn.err_amp[i] / np.sqrt(2), rel=1e-3)
        assert pj["max_abs_torque_Nm"] <= TAU_MAX[i] + 1e-12
    assert m["joints"]["left_w2"]["max_abs_torque_Nm"] == pytest.approx(15.0)
    # the law's output before the clamp, and the steps where the clamp acted (~/tau)
    assert m["torque_cmd_source"] == "/umvic_controller/tau" and m["signal_samples"] == syn.steps
    for i, j in enumerate(JOINTS):
        assert m["joints"][j]["max_abs_torque_cmd_Nm"] == pytest.approx(syn.max_tau_law[i])
        assert m["joints"][j]["saturation_samples"] == syn.saturated[i]
    assert m["joints"]["left_s0"]["saturation_samples"] == 0
    assert m["joints"]["left_w2"]["saturation_samples"] > 0
    en = m["energy"]
    assert en["store_empty_steps"] == 2 and en["floor_steps"] == 3 and en["floor_unmet_steps"] == 0
    assert en["pss_delivered_frac"] == pytest.approx(0.97)
    assert en["E_psi_min_J"] == pytest.approx(1.0 - 0.1 * (syn.steps - 1) / syn.rate_hz)
    assert en["V_max_J"] == pytest.approx(0.6, abs=1e-4)
    T_end = (syn.steps - 1) / syn.rate_hz
    assert en["tank_inflow_J"] == pytest.approx(0.25 * T_end + 0.01) and en["tank_outflow_J"] == pytest.approx(0.35 * T_end)
    assert en["gamma_min"] == 1.0
    assert m["trigger_events"] == 1


def test_command_chatter_and_steps(synthetic):
    """w2's command alternates +-0.25 Nm from sample to sample: its chatter (RMS about the centred
    moving mean) is the amplitude, its largest step twice that plus the sinusoid's; e1 steps by 4 Nm
    where K_PJ drops: that step is reported apart, not in max_command_step_Nm."""
    path, syn = synthetic
    m = compute_metrics(Run(path))
    sm, j = m["command_smoothness"], m["joints"]
    assert sm["window_s"] == pytest.approx(5 / syn.rate_hz)  # 2 h + 1 samples of 20 ms: 5 at 200 Hz
    # alternation about its own 5-sample mean: amplitude x (1 - 1/5)
    assert j["left_w2"]["torque_chatter_Nm"] == pytest.approx(syn.chatter * (1 - 1 / 5), rel=0.02)
    assert j["left_w2"]["max_command_step_Nm"] > 2 * syn.chatter
    slope = 2 * np.pi * 1.0 / syn.rate_hz * 1.2 * 50.0 * 0.75  # e1's sinusoid, per sample
    assert j["left_e1"]["max_command_step_Nm"] <= 1.01 * slope
    assert sm["gain_drop"]["samples"] == 1
    assert sm["gain_drop"]["max_command_step_Nm"]["left_e1"] == pytest.approx(syn.drop_step, abs=1.01 * slope)
    for name in ("left_s0", "left_e1"):  # smooth commands: no chatter beyond the sinusoid's curvature
        assert j[name]["torque_chatter_Nm"] < 0.05
    assert m["torque_chatter_max_Nm"] == j["left_w2"]["torque_chatter_Nm"]


def test_loss_is_reported(synthetic):
    path, syn = synthetic
    m = compute_metrics(Run(path), messages_published={"/torque_command": syn.steps})
    dropped = len(range(0, syn.steps, 10))
    assert m["messages_recorded"]["/torque_command"] == syn.steps - dropped
    assert m["messages_lost"]["/torque_command"] == dropped
    # a topic whose publisher did not report a count is not claimed loss-free
    assert m["messages_published"]["/wrench"] is None and m["messages_lost"]["/wrench"] is None


def test_match_stamps():
    a = np.array([0.0, 0.001, 0.002, 0.005])
    b = np.array([0.002, 0.0, 0.003, 0.001 + 1e-9])
    ia, ib = match_stamps(a, b)
    assert ia.tolist() == [0, 1, 2] and ib.tolist() == [1, 3, 0]
    ia, ib = match_stamps(a, np.zeros(0))
    assert len(ia) == len(ib) == 0


def test_sim_published_counts_leave_out_fault_dropped_states():
    """The runner's published count of the sim's per-step topics comes from the sim's counts
    line (states dropped by a fault injection were never published, so they are not lost)."""
    from umvic_ros.experiments.runner import sim_published

    log = ("sea_arm_sim: 3000 steps, sim time 1.5000 s, 250.0 steps per wall second (lockstep)\n"
           'sea_arm_sim: counts {"commands": 2950, "published": {"/clock": 3000, "joint_states": 2950, '
           '"motor_states": 2950, "wrench": 2990}, "steps": 3000}\n')
    assert sim_published(log, 3000) == {"/joint_states": 2950, "/motor_states": 2950, "/wrench": 2990,
                                        "/clock": 3000}
    # no counts line (an older sim): one message per step
    assert set(sim_published(log.splitlines()[0], 3000).values()) == {3000}
