"""umvic_experiment end to end over real DDS: sea_arm_sim and umvic_controller as separate
processes plus the recorder. In lockstep the bag, read back with rosbags, holds every torque
command the controller published (counted by the simulator, which applies exactly one per
step, and by the DDS sequence numbers); in realtime the loss is measured and reported. Every
process is gone afterwards, also when the run fails. ROS domain: conftest's ``ros_domain``
(set UMVIC_ROS_DOMAIN_RANGE=50-79 to run them in engineer E's range)."""

from __future__ import annotations

import json
import re
import subprocess

import numpy as np
import pytest

pytest.importorskip("rosbags")  # bags: pip only (no rosdep key); skipped on a robot PC without it
pytest.importorskip("mujoco")  # the simulator: pip only (no rosdep key); skipped on a robot PC without it

from rosbags.rosbag2 import Reader

from umvic_ros.bags import typestore
from umvic_ros.bags.run import Run
from umvic_ros.experiments.config import load_experiment
from umvic_ros.experiments.runner import RunError, run_experiment
from umvic_ros.runtime import topics as T



def _alive(out) -> list[str]:
    """Processes whose command line names the run directory (all of a run's processes do)."""
    res = subprocess.run(["pgrep", "-af", str(out)], capture_output=True, text=True)
    return [line for line in res.stdout.splitlines() if "pgrep" not in line]


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory, ros_domain):
    out = tmp_path_factory.mktemp("smoke")
    exp = load_experiment("smoke")
    lines: list[str] = []
    res = run_experiment(exp, out, domain_id=ros_domain, log=lines.append, progress_every=0.5)
    res.log_lines = lines
    yield res
    assert _alive(out) == []


@pytest.mark.timeout(180)
def test_lockstep_records_every_torque_command(lockstep_run):
    res = lockstep_run
    m = res.metrics
    steps = m["sim_steps"]
    dt = 5e-4
    assert steps == round(load_experiment("smoke").duration / dt)
    # read back with rosbags alone: every torque_command, and a stamped one for every state
    store = typestore()
    stamps, commands = [], 0
    with Reader(res.bag) as reader:
        conns = [c for c in reader.connections if c.topic in ("/torque_command", "/torque_command_stamped")]
        for conn, _, data in reader.messages(connections=conns):
            msg = store.deserialize_cdr(data, conn.msgtype)
            if conn.topic == "/torque_command":
                commands += 1
                assert len(msg.data) == 7 and np.all(np.isfinite(msg.data))
            else:
                stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
    assert commands == steps
    assert m["messages_published"]["/torque_command"] == steps      # controller's DDS sequence
    assert m["messages_recorded"]["/torque_command"] == steps
    # one command per state, for the states at k dt, k = 0 .. steps - 1, none missing or repeated
    assert sorted(stamps) == [round(k * dt * 1e9) for k in range(steps)]
    controller = [spec.resolved() for spec in T.CONTROLLER_OUTPUTS + T.CONTROLLER_SIGNALS]
    for name in controller:   # the controller stays up until the recorder has everything
        assert m["messages_lost"][name] == 0, (name, m["messages_lost"][name])
    # the simulator exits right after its last step, taking samples not yet delivered with it
    # (sea_arm_sim does not wait for acknowledgements): such a loss may only be a tail, and is
    # reported as lost = published - recorded
    run = Run(res.bag)
    js = run.joint_states(T.JOINT_STATES)
    k = len(js)
    assert m["messages_lost"]["/joint_states"] == steps - k
    np.testing.assert_allclose(js.stamp, np.arange(k) * dt, atol=1e-9)
    # the controller's own step counter agrees
    assert run.joint_states(T.SIG_TIMING).value("steps")[-1] == steps


@pytest.mark.timeout(180)
def test_lockstep_metrics_and_figures(lockstep_run):
    res = lockstep_run
    m = json.loads(res.metrics_path.read_text())
    for key in ("experiment", "world", "world_hash", "controller", "duration_s", "energy", "command_smoothness",
                "trigger_events", "messages_published", "messages_recorded"):
        assert key in m, key
    assert (m["experiment"], m["world"], m["controller"], m["mode"]) == ("smoke", "free", "umvic", "lockstep")
    assert m["world_hash"] == m["world_hash_sim"] and len(m["world_hash"]) == 64
    assert 0.9 < m["duration_s"] <= 1.0 - 5e-4 + 1e-9   # the recorded states' span
    for j in ("left_s0", "left_s1", "left_e0", "left_e1", "left_w0", "left_w1", "left_w2"):
        pj = m["joints"][j]
        assert pj["max_abs_torque_Nm"] <= pj["tau_max_Nm"] + 1e-9
        assert pj["max_abs_torque_cmd_Nm"] >= 0 and pj["saturation_samples"] >= 0
        assert pj["rms_error_rad"] < 0.05   # bring-up from rest: small, but not zero
    assert m["trigger_events"] == 0          # free world: nothing to touch
    for name, path in res.figures.items():
        assert path is not None and path.stat().st_size > 10_000, name
    assert (res.out / "params" / "umvic_controller.yaml").is_file()


@pytest.mark.timeout(180)
def test_realtime_loss_is_measured(tmp_path, ros_domain):
    exp = load_experiment("smoke").with_options(mode="realtime", duration=1.5)
    res = run_experiment(exp, tmp_path, domain_id=ros_domain, figures=False, log=lambda s: None)
    m = res.metrics
    assert m["mode"] == "realtime"
    steps = m["sim_steps"]
    assert steps == 3000
    # the sim's own count: every state it published is either recorded or reported lost (the
    # realtime sim does not wait for subscribers: what it sends before discovery is lost too)
    for spec in (T.JOINT_STATES, T.MOTOR_STATES, T.WRENCH, T.CLOCK):
        name = spec.resolved()
        pub, rec, lost = m["messages_published"][name], m["messages_recorded"][name], m["messages_lost"][name]
        assert pub == steps and rec <= pub and lost == pub - rec, (name, pub, rec, lost)
    # the controller's: the highest DDS sequence number seen (none seen: nothing claimed)
    for spec in (T.TORQUE_COMMAND, T.SIG_Q_D):
        name = spec.resolved()
        pub, rec, lost = m["messages_published"][name], m["messages_recorded"][name], m["messages_lost"][name]
        if pub is None:
            assert rec == 0 and lost is None, (name, rec, lost)
        else:
            assert rec <= pub and lost == pub - rec, (name, pub, rec, lost)
    assert _alive(tmp_path) == []


@pytest.mark.timeout(120)
def test_refused_parameters_fail_fast_and_leave_nothing(tmp_path, ros_domain):
    bad = tmp_path / "bad.yaml"
    bad.write_text("world: free\nduration: 1.0\ncontroller_params:\n  gains:\n"
                   "    K_PJ: [-1.0, 300.0, 300.0, 300.0, 80.0, 80.0, 80.0]\n")
    with pytest.raises(RunError, match="umvic_controller exited"):
        run_experiment(load_experiment(bad), tmp_path / "run", domain_id=ros_domain, log=lambda s: None)
    assert _alive(tmp_path) == []


PROGRESS = re.compile(r"umvic_experiment: smoke: sim ([0-9.]+) / 1 s, (\?|[0-9.e+-]+)x real time, ETA (.+)$")


@pytest.mark.timeout(180)
def test_lockstep_bag_time_axis_is_sim_time_and_progress_is_printed(lockstep_run):
    res = lockstep_run
    store = typestore()
    stamped, commands, clock = [], [], []
    with Reader(res.bag) as reader:
        for conn, t, data in reader.messages():
            msg = store.deserialize_cdr(data, conn.msgtype)
            if conn.msgtype in ("sensor_msgs/msg/JointState", "geometry_msgs/msg/WrenchStamped"):
                assert t == msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, conn.topic
                if conn.topic == "/torque_command_stamped":
                    stamped.append((t, list(msg.effort)))
            elif conn.topic == "/torque_command":
                commands.append((t, list(msg.data)))
            elif conn.topic == "/clock":
                clock.append((t, msg.clock.sec * 1_000_000_000 + msg.clock.nanosec))
    assert all(t == c for t, c in clock) and len(clock) > 1000
    # every command at the stamp of the state it was computed from: the stamped twin's torques
    assert sorted(commands) == sorted(stamped) and len(commands) == res.metrics["sim_steps"]
    run = Run(res.bag)
    assert run.meta["log_time"] == "sim" and run.meta["recorder_log_time"]["unstamped_commands"] == 0
    with Reader(res.bag) as reader:
        assert reader.duration <= 1e9            # the bag spans the run's 1 s of sim time, not its wall time
    progress = [PROGRESS.search(line) for line in res.log_lines if ": sim " in line]
    assert progress and all(progress), res.log_lines
    sims = [float(m.group(1)) for m in progress]
    assert sims == sorted(sims) and 0 <= sims[0] and sims[-1] <= 1.0


@pytest.mark.timeout(180)
def test_lean_profile_records_its_topics_at_its_rates(tmp_path, ros_domain):
    from umvic_ros.bags.recording import profile

    exp = load_experiment("smoke")
    res = run_experiment(exp, tmp_path, domain_id=ros_domain, figures=False, log=lambda s: None,
                         record_profile="lean")
    m = res.metrics
    steps = m["sim_steps"]
    lean = profile("lean")
    assert m["record_profile"] == "lean"
    assert {k for k, v in m["messages_recorded"].items() if v} == {s.resolved() for s in lean.topics()} - {"/reference"}
    run = Run(res.bag)
    for spec in (T.JOINT_STATES, T.MOTOR_STATES, T.TORQUE_COMMAND_STAMPED, T.SIG_Q_D, T.SIG_GAINS, T.SIG_ENERGY,
                 T.SIG_CONTACT):
        series = run.joint_states(spec)
        k = np.round(series.stamp / 5e-4).astype(int)
        # the kept steps: every 10th (200 Hz), the same on every topic (the sim may lose a tail)
        assert list(k) == list(range(0, 10 * len(k), 10)), spec.name
        name = spec.resolved()
        pub, rec, dec, lost = (m["messages_published"][name], m["messages_recorded"][name],
                               m["messages_decimated"].get(name, 0), m["messages_lost"][name])
        assert rec + dec + lost == pub == steps, (name, pub, rec, dec, lost)
        if spec.publisher == "controller":
            assert lost == 0 and rec == steps // 10, (name, rec)
    clock = run.get(T.CLOCK)
    assert list(np.round(clock / 0.1).astype(int)) == list(range(len(clock))) and len(clock) >= 9   # 10 Hz
    assert m["messages_recorded"].get("/torque_command", 0) == 0 and "/sim/truth" not in run.counts
    assert m["bag_mb_per_sim_min"] is not None and m["bag_bytes"] > 0
    assert np.isfinite(m["joints"]["left_w1"]["rms_error_rad"])     # metrics come from the lean bag
    # a 200 Hz command's steps are not the 2 kHz command's: the smoothness is not measured, and says so
    assert "unavailable" in m["command_smoothness"] and m["joints"]["left_w1"]["torque_chatter_Nm"] is None
    assert m["energy"]["floor_steps"] == 0 and m["energy"]["E_psi_min_J"] is not None


@pytest.mark.timeout(180)
def test_recorded_bag_reads_with_a_second_reader(lockstep_run):
    """The bag recorded over DDS decodes with mcap + mcap-ros2-support (the Foxglove / ros2 bag
    libraries, not the writer's) on every topic to the same values as rosbags, and that reader
    sees the sim-time axis too: log time = header stamp."""
    pytest.importorskip("mcap")  # pip only, like rosbags
    pytest.importorskip("mcap_ros2")
    from mcap_check import compare_with_rosbags

    res = lockstep_run
    got = compare_with_rosbags(res.bag)
    recorded = {k: v for k, v in res.metrics["messages_recorded"].items() if v}
    assert {k: len(v) for k, v in got.items()} == recorded
    assert len(got) == len(T.ALL_TOPICS) - 1          # every topic but the unused reference
    stamped = 0
    for topic, rows in got.items():
        schema = rows[0][2][0]
        if schema.name in ("sensor_msgs/msg/JointState", "geometry_msgs/msg/WrenchStamped"):
            assert all(t == m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for t, m, _ in rows), topic
            stamped += 1
    assert stamped == 4 + len(T.CONTROLLER_SIGNALS)   # joint_states, motor_states, wrench, the stamped command
