"""The MuJoCo series-elastic arm (umvic_ros.sim): Spong's reduced model, limits, determinism,
export. Each test states the behaviour it pins down and fails if that behaviour breaks."""

import hashlib
import json
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("mujoco")  # the simulator: pip only (no rosdep key); skipped on a robot PC without it

import mujoco

from umvic_ros.model import ArmModel
from umvic_ros.paths import config_path
from umvic_ros.sim import SeaArmSim, WorldError
from umvic_ros.sim.export import main as export_main


@pytest.fixture(scope="module")
def arm():
    return ArmModel()


@pytest.fixture(scope="module")
def sim(arm):
    return SeaArmSim("free", model=arm)


def random_states(arm, n, seed):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = rng.uniform(arm.q_min, arm.q_max)
        yield q, q + rng.normal(0, 0.05, arm.n), rng.normal(0, 1.0, arm.n), rng.normal(0, 1.0, arm.n)


def set_state(sim, q, th, dq, dth):
    d, ix = sim.d, sim.ix
    d.qpos[ix.q_adr], d.qpos[ix.th_adr], d.qvel[ix.v_adr], d.qvel[ix.vth_adr] = q, th, dq, dth
    mujoco.mj_forward(sim.m, d)


def test_spring_torque_is_K_deflection_plus_D_deflection_rate(arm, sim):
    """Link side gets tau_s = K (th - q) + D (th' - q'), the rotor -tau_s (1e-9 Nm)."""
    K, D = arm.sea.K, arm.sea.D
    for q, th, dq, dth in random_states(arm, 50, seed=0):
        set_state(sim, q, th, dq, dth)
        tau_s = K * (th - q) + D * (dth - dq)
        np.testing.assert_allclose(sim.d.qfrc_passive[sim.ix.v_adr], tau_s, rtol=0, atol=1e-9)
        np.testing.assert_allclose(sim.d.qfrc_passive[sim.ix.vth_adr], -tau_s, rtol=0, atol=1e-9)
        np.testing.assert_allclose(sim.truth()["tau_s"], tau_s, rtol=0, atol=1e-9)
    # the sensor reads the deflection torque K (th - q) only (noise-free world section)
    s = SeaArmSim("free", model=arm, overrides={"sensors": {"quantisation": {"q": 0.0, "theta": 0.0},
                                                            "noise": {"dq": 0.0, "dtheta": 0.0, "tau_s": 0.0}}})
    set_state(s, q, th, dq, dth)
    np.testing.assert_allclose(s.sensors().tau_s, K * (th - q), rtol=0, atol=1e-12)


def test_cubic_spring_option(arm):
    k3 = np.array([1e4, 2e4, 0, 0, 500.0, 0, 0])
    s = SeaArmSim("free", model=arm, overrides={"plant": {"spring_cubic": k3.tolist()}})
    for q, th, dq, dth in random_states(arm, 10, seed=1):
        set_state(s, q, th, dq, dth)
        dl = th - q
        tau_s = arm.sea.K * dl + k3 * dl**3 + arm.sea.D * (dth - dq)
        np.testing.assert_allclose(s.d.qfrc_passive[s.ix.v_adr], tau_s, rtol=0, atol=1e-9)


def test_mass_matrix_link_block_is_pinocchio_rotor_block_is_diag_J(arm, sim):
    M = np.zeros((sim.m.nv, sim.m.nv))
    ix = sim.ix
    for q, th, _, _ in random_states(arm, 50, seed=2):
        set_state(sim, q, th, np.zeros(7), np.zeros(7))
        mujoco.mj_fullM(sim.m, sim.d, M)
        Mp = arm.mass_matrix(q)
        assert np.abs(M[np.ix_(ix.v_adr, ix.v_adr)] - Mp).max() <= 1e-9 * np.abs(Mp).max()
        np.testing.assert_allclose(M[np.ix_(ix.vth_adr, ix.vth_adr)], np.diag(arm.sea.J), rtol=0, atol=1e-12)
        assert np.abs(M[np.ix_(ix.v_adr, ix.vth_adr)]).max() == 0.0  # no motor-link inertial coupling


def test_gravity_at_rest_equals_model_and_equilibrium_holds(arm):
    """MuJoCo's gravity at rest is the model's g(q); reset() is a true static equilibrium
    (commanding tau_m = g(q0) keeps the arm still to 1e-9 rad for 0.5 s)."""
    s = SeaArmSim("free", model=arm)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q0 = rng.uniform(0.8 * arm.q_min, 0.8 * arm.q_max)
        s.reset(q0)
        g = arm.gravity(q0)
        np.testing.assert_allclose(s.d.qfrc_bias[s.ix.v_adr], g, rtol=0, atol=1e-9 * max(1, np.abs(g).max()))
        tau = g
        if np.any(np.abs(tau) > s.tau_max):
            continue
        for _ in range(1000):
            s.step(tau)
        t = s.truth()
        assert np.abs(t["q"] - q0).max() < 1e-9
        assert np.abs(t["dq"]).max() < 1e-8


def test_energy_is_conserved_without_damping_gravity_and_actuation(arm):
    """D = 0, no gravity, no motor torque: total energy (link + rotor kinetic + spring) over
    10 s: secular drift < 1 % (mean of the last vs the first second) and every sample
    within 2 % (semi-implicit Euler's bounded first-order oscillation, ~omega dt / 2).
    Joint limits off: their constraint would dissipate (it is not what is tested)."""
    s = SeaArmSim("free", model=arm, perturbation={"D": 0.0},
                  overrides={"physics": {"gravity": [0.0, 0.0, 0.0], "joint_limits": False}})
    q0 = s.world.start_pose
    rng = np.random.default_rng(4)
    set_state(s, q0, q0 + rng.normal(0, 0.01, 7), rng.normal(0, 0.2, 7), rng.normal(0, 0.2, 7))
    E = []
    for k in range(20000):
        if k % 50 == 0:
            E.append(s.truth()["energy"])
        s.step(np.zeros(7))
    E = np.array(E)
    E0 = E[0]
    assert E0 > 0.1
    assert np.abs(s.truth()["q"] - q0).max() > 0.1  # it really moved
    per_s = len(E) // 10
    drift = abs(E[-per_s:].mean() - E[:per_s].mean()) / E0
    assert drift < 0.01, drift
    assert np.abs(E - E0).max() / E0 < 0.02


def test_energy_test_would_see_damping(arm):
    """The same run with the nominal D loses energy: the conservation test is not vacuous."""
    s = SeaArmSim("free", model=arm, overrides={"physics": {"gravity": [0.0, 0.0, 0.0]}})
    q0 = s.world.start_pose
    rng = np.random.default_rng(4)
    set_state(s, q0, q0 + rng.normal(0, 0.01, 7), rng.normal(0, 0.2, 7), rng.normal(0, 0.2, 7))
    E0 = s.truth()["energy"]
    for _ in range(4000):
        s.step(np.zeros(7))
    assert s.truth()["energy"] < 0.9 * E0


def test_commands_beyond_limits_are_clamped_and_counted(arm):
    s = SeaArmSim("free", model=arm)
    cmd = np.array([60.0, -50.0, 10.0, -75.0, 15.5, -20.0, 1.0])
    s.step(cmd)
    s.step(cmd)
    np.testing.assert_array_equal(s.truth()["tau_m_applied"], [50, -50, 10, -50, 15, -15, 1])
    np.testing.assert_array_equal(s.d.ctrl[s.ix.act_id], [50, -50, 10, -50, 15, -15, 1])
    np.testing.assert_array_equal(s.clamp_count, [2, 0, 0, 2, 2, 2, 0])  # |tau| == limit is not clamped
    np.testing.assert_array_equal(s.truth()["tau_m_requested"], cmd)
    with pytest.raises(ValueError, match="left_e1"):
        s.step([0, 0, 0, np.nan, 0, 0, 0])
    with pytest.raises(ValueError, match="7 values"):
        s.step(np.zeros(6))
    np.testing.assert_array_equal(s.clamp_count, [2, 0, 0, 2, 2, 2, 0])  # rejected commands change nothing


def run_pattern(sim, n=400):
    out = []
    for k in range(n):
        s = sim.sensors()
        out.append(np.concatenate([s.q, s.dq, s.theta, s.dtheta, s.tau_s, s.wrench]))
        tau = sim.model.gravity(s.q) + 3.0 * np.sin(0.01 * k * np.arange(1, 8)) - 2.0 * s.dtheta
        sim.step(tau)
    return np.array(out), sim.d.qpos.copy(), sim.d.qvel.copy()


def test_same_seed_same_commands_bit_identical(arm):
    a = run_pattern(SeaArmSim("phri", seed=7, model=arm))
    b = run_pattern(SeaArmSim("phri", seed=7, model=arm))
    for x, y in zip(a, b):
        assert np.array_equal(x, y)
    c = run_pattern(SeaArmSim("phri", seed=8, model=arm))
    assert not np.array_equal(a[0], c[0])  # the noise really depends on the seed
    # reset() restarts the same random stream
    s = SeaArmSim("phri", seed=7, model=arm)
    run_pattern(s, 50)
    s.reset()
    assert np.array_equal(run_pattern(s)[0], a[0])


def test_world_hash_is_sha256_of_the_file(arm):
    s = SeaArmSim("bar", model=arm)
    assert s.world_hash == hashlib.sha256(config_path("worlds", "bar.yaml").read_bytes()).hexdigest()
    assert s.effective_world_hash == s.world_hash
    o = SeaArmSim("bar", model=arm, overrides={"bar": {"radius": 0.03}})
    p = SeaArmSim("bar", model=arm, perturbation={"K": 0.9})
    assert o.world_hash == s.world_hash  # the file is the same ...
    assert len({s.effective_world_hash, o.effective_world_hash, p.effective_world_hash}) == 3  # ... the run is not


def test_bad_world_input_is_named(arm):
    with pytest.raises(WorldError, match="physics.substep"):
        SeaArmSim("free", model=arm, overrides={"physics": {"substep": 3}})
    with pytest.raises(WorldError, match="no world file"):
        SeaArmSim("nowhere", model=arm)
    with pytest.raises(WorldError, match="left_e1"):
        SeaArmSim("free", model=arm, overrides={"start_pose": {"left_e1": 3.0}})
    with pytest.raises(ValueError, match="perturbation.K"):
        SeaArmSim("free", model=arm, perturbation={"K": -1.0})


def test_perturbation_changes_the_plant_only(arm):
    s = SeaArmSim("free", model=arm, perturbation={"K": 0.8, "J": {"left_w1": 2.0},
                                                   "payload": {"mass": 1.0, "com": [0, 0, 0.05]},
                                                   "friction": {"viscous": 0.7}})
    np.testing.assert_allclose(s.m.tendon_stiffness[s.ix.tendon_id], 0.8 * arm.sea.K)
    M = np.zeros((s.m.nv, s.m.nv))
    mujoco.mj_fullM(s.m, s.d, M)
    assert M[s.ix.vth_adr[5], s.ix.vth_adr[5]] == pytest.approx(2 * arm.sea.J[5], abs=1e-12)
    np.testing.assert_allclose(s.m.dof_damping[s.ix.v_adr], 0.7)
    q0 = s.world.start_pose
    g_plant = s.d.qfrc_bias[s.ix.v_adr]
    assert np.abs(g_plant - arm.gravity(q0)).max() > 0.5  # the payload weighs on the plant ...
    np.testing.assert_allclose(0.8 * arm.sea.K * (s.truth()["theta"] - q0), g_plant, atol=1e-9)
    np.testing.assert_allclose(s.model.sea.K, arm.sea.K)  # ... not on the controller's model


def test_export_mjcf_loads_in_plain_mujoco_with_same_dynamics(arm, tmp_path):
    path = tmp_path / "bb.xml"
    assert export_main(["--export-mjcf", str(path), "--world", "bar_button"]) == 0
    m = mujoco.MjModel.from_xml_path(str(path))
    s = SeaArmSim("bar_button", model=arm)
    m0 = s.m
    for field in ("dof_armature", "tendon_stiffness", "tendon_damping", "tendon_lengthspring", "wrap_prm",
                  "actuator_ctrlrange", "actuator_gainprm", "actuator_trnid", "jnt_range", "dof_damping",
                  "dof_frictionloss", "body_mass", "body_inertia", "jnt_stiffness", "qpos_spring"):
        np.testing.assert_array_equal(getattr(m, field), getattr(m0, field), err_msg=field)
    assert m.opt.timestep == m0.opt.timestep and m.opt.integrator == m0.opt.integrator
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = s.d.qpos, s.d.qvel
    rng = np.random.default_rng(5)
    for _ in range(200):
        tau = rng.uniform(-60, 60, 7)  # beyond the limits too: the file's ctrlrange clamps
        d.ctrl[:] = tau
        mujoco.mj_step(m, d, s.substeps)
        s.step(tau)
    np.testing.assert_allclose(d.qpos, s.d.qpos, rtol=0, atol=1e-12)
    np.testing.assert_allclose(d.qvel, s.d.qvel, rtol=0, atol=1e-9)


def test_export_cli_module(tmp_path):
    out = tmp_path / "free.xml"
    r = subprocess.run([sys.executable, "-m", "umvic_ros.sim.export", "--export-mjcf", str(out)],
                       capture_output=True, text=True, check=True)
    assert "wrote" in r.stdout
    assert mujoco.MjModel.from_xml_path(str(out)).nu == 7


def test_sim_does_not_import_rclpy():
    code = "import sys, umvic_ros.sim, umvic_ros.sim.export, umvic_ros.sim.probe; assert 'rclpy' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_link_mass_scale_and_s1_assist_spring(arm):
    q = np.array([0.2, 0.5, -0.3, 1.0, 0.4, 0.6, -0.2])
    s = SeaArmSim("free", model=arm, perturbation={"link_mass": 1.1})
    s.reset(q)
    np.testing.assert_allclose(s.d.qfrc_bias[s.ix.v_adr], 1.1 * arm.gravity(q), rtol=1e-12, atol=1e-12)
    a = SeaArmSim("free", model=arm, overrides={"plant": {"s1_assist": {"stiffness": 40.0, "q_ref": 1.2}}})
    a.reset(q)
    assist = np.zeros(7)
    assist[1] = -40.0 * (q[1] - 1.2)  # the spring pushes s1 towards q_ref
    d = a.d
    np.testing.assert_allclose(d.qfrc_passive[a.ix.v_adr] - a.truth()["tau_s"], assist, atol=1e-9)
    # reset() balances gravity with spring + assist: the arm is at rest
    np.testing.assert_allclose(d.qfrc_passive[a.ix.v_adr], arm.gravity(q), atol=1e-9)


def test_bench_runs_and_reports(capsys):
    from umvic_ros.sim.bench import main as bench_main

    assert bench_main(["--seconds", "0.05", "--case", "free", "--case", "bar_contact"]) == 0
    out = capsys.readouterr().out
    assert "bar_contact" in out and "x realtime" in out


def test_mujoco_plant_matches_the_independent_reference_plant(arm):
    """Same closed loop (fixed-gain motor PD, clamped) on SeaArmSim and on test/plant.py's
    RK4 integration of paper eqs. 1-2 (pinocchio ABA): link angles agree to 5e-4 rad over 2 s
    of motion with |q'| up to ~3 rad/s (measured 1.8e-4; MuJoCo's step is first order). Joint
    limits off: the reference plant has none."""
    from plant import SpongPlant

    from umvic_ros.sim.probe import PROBE_KD, PROBE_KP

    s = SeaArmSim("free", model=arm, overrides={"physics": {"joint_limits": False}})
    q0 = s.world.start_pose
    ref = SpongPlant(arm, dt=s.control_dt, substeps=4)
    x = ref.at_rest(q0)
    amp = np.array([0.15, 0.1, 0.15, 0.2, 0.3, 0.3, 0.4])
    w = 2 * np.pi * np.array([0.5, 0.7, 0.6, 0.8, 1.1, 1.3, 1.7])

    def law(t, th, dth):
        qd = q0 + amp * np.sin(w * t)
        g = arm.gravity(qd)
        return np.clip(g + PROBE_KP * (qd + g / arm.sea.K - th) - PROBE_KD * dth, -arm.sea.tau_max, arm.sea.tau_max)

    err = 0.0
    for k in range(4000):
        t = k * s.control_dt
        s.step(law(t, s.d.qpos[s.ix.th_adr], s.d.qvel[s.ix.vth_adr]))
        x = ref.step(x, law(t, x.theta, x.dtheta))
        err = max(err, float(np.abs(s.d.qpos[s.ix.q_adr] - x.q).max()))
    assert np.abs(x.dq).max() > 1.0
    assert err < 5e-4, err


def test_truth_energies_are_those_of_the_current_state(arm):
    """truth(): link kinetic and gravity energy equal pinocchio's at the current (q, q'), rotor
    and spring energies 0.5 J th'^2 and 0.5 K (th - q)^2, right after a step."""
    s = SeaArmSim("free", model=arm)
    rng = np.random.default_rng(6)
    for _ in range(20):
        s.step(arm.gravity(s.world.start_pose) + rng.normal(0, 5, 7))
    t = s.truth()
    assert t["T_link"] == pytest.approx(arm.kinetic_energy(t["q"], t["dq"]), rel=1e-10)
    assert t["V_gravity"] == pytest.approx(arm.potential_energy(t["q"]), rel=1e-10)
    assert t["T_motor"] == pytest.approx(0.5 * float(arm.sea.J @ t["dtheta"] ** 2), rel=1e-12)
    assert t["V_spring"] == pytest.approx(0.5 * float(arm.sea.K @ (t["theta"] - t["q"]) ** 2), rel=1e-12)
    assert t["T_link"] > 1e-4


def test_preallocated_sensors_give_the_same_samples_and_fresh_ones_stay_put(arm):
    """sensors(fresh=False) returns one reused Sensors whose arrays hold the same sample as
    sensors() (same seed, same commands; noise + quantisation on); a fresh sample kept by
    the caller is not changed by later steps."""
    a, b = SeaArmSim("phri", seed=11, model=arm), SeaArmSim("phri", seed=11, model=arm)
    kept = a.sensors()
    kept_copy = [kept.q.copy(), kept.tau_s.copy(), kept.wrench.copy()]
    pre = b.sensors(fresh=False)
    for k in range(300):
        s, p = a.sensors(), b.sensors(fresh=False)
        assert p is pre
        assert s.time == p.time
        for f in ("q", "dq", "theta", "dtheta", "tau_s", "wrench"):
            assert np.array_equal(getattr(s, f), getattr(p, f)), (k, f)
        tau = arm.gravity(s.q) + 2.0 * np.sin(0.02 * k * np.arange(1, 8)) - 2.0 * s.dtheta
        a.step(tau)
        b.step(tau)
    assert np.array_equal(a.d.qpos, b.d.qpos)
    for x, y in zip((kept.q, kept.tau_s, kept.wrench), kept_copy):
        assert np.array_equal(x, y)
    assert not np.array_equal(kept.q, a.sensors().q)  # the arm moved


def test_wrench_estimate_with_repeated_measured_q_is_the_direct_one(arm):
    """The joint-torque wrench estimate reuses g, J and the factor while the (quantised)
    measured q repeats; with the hand held against the bar (q repeats most samples, tau_s is
    noisy every sample) and a tare in between, each sensed wrench equals the damped least
    squares solution computed directly from that sample's q and tau_s (numpy, 1e-9)."""
    sim = SeaArmSim("bar", model=arm)
    w = sim.world
    lam2 = float(w.data["sensors"]["wrench_dls_damping"])
    sim.reset(w.path(0.45))
    from umvic_ros.sim.probe import Probe

    probe = Probe(sim)
    q_d = w.path(0.6)
    repeated, prev = 0, None
    for k in range(1500):
        if k == 700:
            sim.tare_wrench()
        s = sim.sensors()
        if k > 600 and k % 5 == 0:
            J = arm.frame_jacobian(s.q, sim._wrench_frame)
            w_direct = np.linalg.solve(J @ J.T + lam2 * np.eye(6), J @ (arm.gravity(s.q) - s.tau_s)) - sim._tare
            np.testing.assert_allclose(s.wrench, w_direct, rtol=0, atol=1e-9 * max(1.0, np.abs(w_direct).max()))
        repeated += prev is not None and np.array_equal(prev, s.q)
        prev = s.q
        sim.step(probe.torque(q_d, s.theta, s.dtheta))
    assert sim.events()["contact_bar"]
    assert repeated > 750  # the reuse path really ran


def test_huge_finite_commands_are_clamped_and_infinite_ones_rejected(arm):
    s = SeaArmSim("free", model=arm)
    s.step([1e200, -1e300, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(s.truth()["tau_m_applied"], [50, -50, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(s.clamp_count, [1, 1, 0, 0, 0, 0, 0])
    for bad in (np.inf, -np.inf):
        with pytest.raises(ValueError, match="left_w1"):
            s.step([0, 0, 0, 0, 0, bad, 0])
    np.testing.assert_array_equal(s.clamp_count, [1, 1, 0, 0, 0, 0, 0])
    assert s.steps == 1


def test_umvic_bench_sim_subcommand_writes_json(tmp_path):
    from umvic_ros.bench.cli import main as bench_cli

    out = tmp_path / "sim.json"
    assert bench_cli(["sim", "--seconds", "0.02", "--case", "free_track", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    assert [r["case"] for r in rows] == ["free_track"]
    assert rows[0]["steps"] == 40 and rows[0]["realtime_factor_cpu"] > 0 and "loadavg_1min" in rows[0]


def test_truth_into_is_truth_vector_bit_for_bit(arm):
    """SeaArmSim.truth_into (the harness's and the sim node's truth row) equals
    truth_vector(truth()) byte for byte while the arm moves, clamps and the row is reused
    (contact: test_sim_worlds.py)."""
    from umvic_ros.sim.truth import TRUTH_SIZE, truth_vector

    s = SeaArmSim("free", model=arm, seed=3)
    s.reset()
    rng = np.random.default_rng(4)
    row = np.full(TRUTH_SIZE, np.nan)
    for k in range(300):
        s.step(s.sensors().tau_s + rng.normal(0, 30.0, s.n))  # large enough to clamp at times
        if k % 7 == 0:
            assert s.truth_into(row).tobytes() == truth_vector(s.truth()).tobytes(), k
    assert s.clamp_count.sum() > 0


def test_external_load_is_a_link_torque_J_T_F_at_every_step(arm):
    """``set_external_load``: a hand force F at the left_hand origin enters the link equation as
    J(q)^T F at the pose of each control step (plus a joint torque as given), nothing on the
    motors; ``reset`` and None remove it; bad sizes, values and bodies are refused."""
    s = SeaArmSim("free", model=arm)
    q0 = np.array([0.0, 0.78, 0.0, 0.68, 0.0, 0.0, 0.0])
    s.reset(q0)
    F, jt = np.array([1.0, -2.0, 0.5]), np.r_[0.0, 0.0, 0.0, 0.0, 0.0, 0.3, 0.0]
    s.set_external_load(joint_torque=jt, hand_force=F)
    for _ in range(3):
        s.step(arm.gravity(s.d.qpos[s.ix.q_adr]))
        q = s.d.qpos[s.ix.q_adr].copy()
    s.step(arm.gravity(q))
    np.testing.assert_allclose(s.d.qfrc_applied[s.ix.v_adr], arm.frame_jacobian(q, "left_hand")[:3].T @ F + jt,
                               atol=1e-9)
    assert np.all(s.d.qfrc_applied[s.ix.vth_adr] == 0.0)  # nothing on the motors
    s.set_external_load()
    s.step(arm.gravity(q))
    assert np.all(s.d.qfrc_applied == 0.0)
    s.set_external_load(hand_force=F)
    s.reset(q0)
    s.step(arm.gravity(q0))
    assert np.all(s.d.qfrc_applied == 0.0)
    for bad in ({"joint_torque": [1.0] * 6}, {"hand_force": [np.nan, 0.0, 0.0]}, {"hand_force": F, "body": "nope"}):
        with pytest.raises(ValueError, match="set_external_load"):
            s.set_external_load(**bad)
