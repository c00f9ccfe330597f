"""What the recorder writes and when (umvic_ros/bags/recording.py, nodes/recorder.py): log time =
sim time in lockstep, the torque command paired with its stamped twin, the recording profiles'
topics and decimation; then the recorder itself, in process over DDS, without the simulator."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

pytest.importorskip("rosbags")  # bags: pip only (no rosdep key); skipped on a robot PC without it
rclpy = pytest.importorskip("rclpy")

from rclpy.serialization import serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String  # noqa: E402

from umvic_ros.bags import recording as R  # noqa: E402
from umvic_ros.bags.reader import BagReader  # noqa: E402
from umvic_ros.nodes.msgs import fill_joint_state, set_stamp_ns  # noqa: E402
from umvic_ros.runtime import topics as T  # noqa: E402

STEP = 500_000  # ns, 2 kHz
NODE = "umvic_controller"


def js(ns, effort=(0.0, 0.0)):
    m = fill_joint_state(JointState(), ["a", "b"], [0.1, 0.2], [0.0, 0.0], list(effort))
    set_stamp_ns(m.header.stamp, ns)
    return serialize_message(m)


def cmd(effort=(0.0, 0.0)):
    return serialize_message(Float64MultiArray(data=list(effort)))


def name(spec):
    return spec.resolved(NODE)


def test_stamp_and_float_array_read_from_the_cdr_bytes():
    c = Clock()
    set_stamp_ns(c.clock, 123 * 10**9 + 456)
    assert R.cdr_stamp_ns(serialize_message(c)) == 123 * 10**9 + 456
    assert R.cdr_stamp_ns(js(7 * STEP)) == 7 * STEP
    assert R.cdr_stamp_ns(b"\x00\x00" + bytes(20)) is None        # big-endian encapsulation: not read
    for data, dims in (([1.5, -2.0, 3.25], []), ([], []), ([4.0], ["joint", "xy"])):
        m = Float64MultiArray(data=data)
        m.layout.dim = [MultiArrayDimension(label=lb, size=1, stride=1) for lb in dims]
        raw = serialize_message(m)
        off, n = R.f64_array_block(raw)
        assert n == len(data)
        assert list(memoryview(raw)[off:off + 8 * n].cast("d")) == data


def test_truth_time_is_the_first_element_of_the_truth_layout():
    pytest.importorskip("mujoco")  # umvic_ros.sim needs the simulator
    from umvic_ros.sim.truth import truth_offsets

    assert truth_offsets()["time"] == slice(R.TRUTH_TIME_INDEX, R.TRUTH_TIME_INDEX + 1)


def test_sim_log_time_rules_and_twin_pairing_in_and_out_of_order():
    lt = R.LogTime(T.ALL_TOPICS, NODE, "sim")
    out = []
    out += lt.take(name(T.JOINT_STATES), 11, js(0))
    out += lt.take(name(T.TORQUE_COMMAND), 12, cmd((1.0, 2.0)))              # before its twin: held
    assert [o[0] for o in out] == ["/joint_states"]
    out += lt.take(name(T.TORQUE_COMMAND_STAMPED), 13, js(0, (1.0, 2.0)))    # the twin: both at t = 0
    out += lt.take(name(T.TORQUE_COMMAND_STAMPED), 14, js(STEP, (3.0, 4.0)))  # twin first, then its command
    out += lt.take(name(T.TORQUE_COMMAND), 15, cmd((3.0, 4.0)))
    truth = Float64MultiArray(data=[2 * STEP * 1e-9, 1.0])
    out += lt.take(name(T.SIM_TRUTH), 16, serialize_message(truth))
    out += lt.take(name(T.SIM_EVENTS), 17, serialize_message(String(data="{}")))   # the latest sim time
    assert [(topic, t) for topic, t, _, _ in out] == [
        ("/joint_states", 0), ("/torque_command_stamped", 0), ("/torque_command", 0),
        ("/torque_command_stamped", STEP), ("/torque_command", STEP),
        ("/sim/truth", 2 * STEP), ("/sim/events", 2 * STEP)]
    assert all(t == key for _, t, key, _ in out)
    assert lt.flush() == [] and lt.unstamped == 0


def test_a_command_without_a_twin_goes_at_the_latest_sim_time_and_is_counted():
    lt = R.LogTime(T.ALL_TOPICS, NODE, "sim")
    lt.take(name(T.JOINT_STATES), 1, js(3 * STEP))
    assert lt.take(name(T.TORQUE_COMMAND), 2, cmd((0.0, 0.0))) == []             # a watchdog zero command
    got = lt.take(name(T.TORQUE_COMMAND_STAMPED), 3, js(4 * STEP, (5.0, 6.0)))   # not its torques
    assert [(topic, t) for topic, t, _, _ in got] == [("/torque_command_stamped", 4 * STEP),
                                                      ("/torque_command", 4 * STEP)]
    assert lt.unstamped == 1
    got = lt.take(name(T.TORQUE_COMMAND), 4, cmd((5.0, 6.0)))                    # the twin's own command
    assert [(topic, t) for topic, t, _, _ in got] == [("/torque_command", 4 * STEP)]
    assert lt.take(name(T.TORQUE_COMMAND), 5, cmd((7.0, 8.0))) == []             # never gets a twin
    assert [(topic, t) for topic, t, _, _ in lt.flush()] == [("/torque_command", 4 * STEP)]
    assert lt.unstamped == 2


def test_receive_log_time_keeps_the_receive_time_and_decimates_by_stamp():
    lt = R.LogTime(T.ALL_TOPICS, NODE, "receive")
    raw = js(5 * STEP)  # one serialization: rclpy leaves CDR padding bytes uninitialised, two may differ there
    assert lt.take(name(T.JOINT_STATES), 999, raw) == [("/joint_states", 999, 5 * STEP, raw)]
    assert lt.take(name(T.TORQUE_COMMAND), 1000, cmd())[0][:3] == ("/torque_command", 1000, 1000)
    with pytest.raises(ValueError, match="log_time 'wall'"):
        R.LogTime(T.ALL_TOPICS, NODE, "wall")


def test_lean_profile_records_what_it_states_at_the_stated_rates():
    lean = R.profile("lean")
    assert set(lean.topics()) == {T.JOINT_STATES, T.MOTOR_STATES, T.WRENCH, T.TORQUE_COMMAND_STAMPED, T.SIG_Q_D,
                                  T.SIG_GAINS, T.SIG_ENERGY, T.SIG_CONTACT, T.CLOCK, T.DIAGNOSTICS, T.SIM_EVENTS,
                                  T.REFERENCE}
    assert R.profile("full").topics() == T.ALL_TOPICS
    dec = R.Decimator({s.resolved(NODE): round(lean.period_s(s) * 1e9) for s in lean.topics()})
    kept: dict[str, list[int]] = {}
    for k in range(2000):                                   # 1 s at 2 kHz
        stamp = round(k * 5e-4 * 1e9) - (k % 3 == 1)       # stamps 1 ns early now and then (float rounding)
        for spec in (T.JOINT_STATES, T.SIG_Q_D, T.SIG_GAINS, T.CLOCK, T.DIAGNOSTICS):
            if dec.keep(spec.resolved(NODE), stamp):
                kept.setdefault(spec.name, []).append(k)
    assert kept["joint_states"] == kept["~/q_d"] == kept["~/gains"] == list(range(0, 2000, 10))   # 200 Hz
    assert kept["/clock"] == list(range(0, 2000, 200))                                             # 10 Hz
    assert len(kept["/diagnostics"]) == 2000                                                       # whole
    with pytest.raises(ValueError, match="recording profile 'tiny'"):
        R.profile("tiny")


def test_umvic_recorder_help_exits_0_also_with_ros_args():
    from umvic_ros.nodes.recorder import split_ros_args

    assert split_ros_args(["--out", "x", "--ros-args", "-r", "__node:=rec", "--", "--mode", "realtime"]) == (
        ["--out", "x", "--mode", "realtime"], ["--ros-args", "-r", "__node:=rec"])
    for extra in ([], ["--ros-args", "-r", "__node:=rec", "--params-file", "/nonexistent.yaml"]):
        r = subprocess.run([sys.executable, "-m", "umvic_ros.nodes.recorder", "--help", *extra],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        assert r.stdout.startswith("usage: umvic_recorder") and "--profile {full,lean}" in r.stdout


def _record(ctx, tmp_path, profile, steps, log_time=None):
    """Publish ``steps`` lockstep-like steps (state, command pair, signals, truth, events) into a
    Recorder in this process; returns the bag path and the recorder's summary."""
    from nodes_support import NodeSpinner

    from umvic_ros.nodes.msgs import msg_class, qos_profile
    from umvic_ros.nodes.recorder import Recorder

    spin = NodeSpinner(ctx, "recording_test").start()
    bag = tmp_path / f"bag_{profile}"
    rec = Recorder(spin.node, bag, T.LOCKSTEP, controller_node=NODE, profile=profile, log_time=log_time,
                   meta={"joints": ["a", "b"]})
    specs = (T.JOINT_STATES, T.TORQUE_COMMAND_STAMPED, T.TORQUE_COMMAND, T.SIG_Q_D, T.CLOCK, T.SIM_TRUTH,
             T.SIM_EVENTS)
    pubs = {s: spin.node.create_publisher(msg_class(s), s.resolved(NODE), qos_profile(s, T.LOCKSTEP)) for s in specs}
    t0 = time.monotonic()
    while any(p.get_subscription_count() == 0 for s, p in pubs.items() if s in R.profile(profile).topics()):
        assert time.monotonic() - t0 < 20, "the recorder's subscriptions were not matched"
        time.sleep(0.05)
    for k in range(steps):
        ns = round(k * 5e-4 * 1e9)
        tau = [float(k), -float(k)]
        m = fill_joint_state(JointState(), ["a", "b"], [0.1, 0.2], [0.0, 0.0], [0.0, 0.0])
        set_stamp_ns(m.header.stamp, ns)
        pubs[T.JOINT_STATES].publish(m)
        c = Clock()
        set_stamp_ns(c.clock, ns)
        pubs[T.CLOCK].publish(c)
        if k % 4 == 0:
            pubs[T.SIM_TRUTH].publish(Float64MultiArray(data=[k * 5e-4, 1.0, 2.0]))
        s = fill_joint_state(JointState(), ["a", "b"], [0.1, 0.2], [0.0, 0.0], tau)
        set_stamp_ns(s.header.stamp, ns)
        pubs[T.TORQUE_COMMAND_STAMPED].publish(s)
        pubs[T.TORQUE_COMMAND].publish(Float64MultiArray(data=tau))
        q = fill_joint_state(JointState(), ["a", "b"], [0.1, 0.2], [0.0, 0.0], [0.0, 0.0])
        set_stamp_ns(q.header.stamp, ns)
        pubs[T.SIG_Q_D].publish(q)
    pubs[T.SIM_EVENTS].publish(String(data='{"contact": false}'))
    t0 = time.monotonic()
    while rec.stats[name(T.JOINT_STATES)].received < steps or rec.stats[name(T.SIG_Q_D)].received < steps:
        assert time.monotonic() - t0 < 30, "the recorder did not receive every step"
        time.sleep(0.05)
    time.sleep(0.3)
    spin.close()
    summary = rec.close()
    return bag, summary


@pytest.mark.timeout(120)
def test_recorder_writes_sim_time_log_times_and_decimates_as_its_profile_says(ros_context, tmp_path):
    steps = 400                                                 # 0.2 s of sim time
    bag, summary = _record(ros_context, tmp_path, "full", steps)
    with BagReader(bag) as r:
        assert r.custom("log_time") == "sim" and r.custom("record_profile") == "full"
        assert r.custom("recorder_log_time") == {"log_time": "sim", "unstamped_commands": 0}
        rows: dict[str, list] = {}
        for topic, t, msg in r.messages():
            rows.setdefault(topic, []).append((t, msg))
    stamps = [round(k * 5e-4 * 1e9) for k in range(steps)]
    for topic in ("/joint_states", "/torque_command_stamped", "/umvic_controller/q_d"):
        assert [t for t, _ in rows[topic]] == stamps, topic
        assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in rows[topic]] == stamps
    assert [t for t, _ in rows["/clock"]] == stamps
    # each command at the stamp of the state it was computed from (its twin's torques)
    assert [(t, list(m.data)) for t, m in rows["/torque_command"]] == [
        (round(k * 5e-4 * 1e9), [float(k), -float(k)]) for k in range(steps)]
    assert [t for t, _ in rows["/sim/truth"]] == stamps[::4]
    # no stamp: the latest sim time written when it was taken (DDS delivers topics in any order)
    (t_events, _), = rows["/sim/events"]
    assert t_events in stamps
    assert summary["/joint_states"]["decimated"] == 0 and summary["/joint_states"]["lost"] == 0

    bag, summary = _record(ros_context, tmp_path, "lean", steps)
    with BagReader(bag) as r:
        assert r.custom("record_profile") == "lean"
        counts = {k: v.count for k, v in r.topics.items()}
        times = {topic: [] for topic in counts}
        for topic, t, _ in r.messages():
            times[topic].append(t)
    assert set(counts) == {s.resolved(NODE) for s in R.profile("lean").topics()}
    assert "/torque_command" not in counts and "/sim/truth" not in counts
    for topic in ("/joint_states", "/torque_command_stamped", "/umvic_controller/q_d"):
        assert times[topic] == stamps[::10], topic                    # 200 Hz, the same steps on every topic
        assert summary[topic]["decimated"] == steps - steps // 10 and summary[topic]["lost"] == 0
    assert times["/clock"] == stamps[::200]                            # 10 Hz
    assert counts["/sim/events"] == 1


def test_the_rules_need_neither_rclpy_nor_the_simulator():
    """Log time and decimation are plain functions of bytes and stamps: the module imports
    neither rclpy nor MuJoCo (a robot PC's recorder has no simulator)."""
    code = ("import json, sys, umvic_ros.bags.recording\n"
            "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'mujoco'))))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == []


def test_umvic_experiment_takes_the_recording_profile():
    from umvic_ros.experiments.cli import parser

    assert parser().parse_args(["smoke", "--out", "x"]).record_profile == "full"
    assert parser().parse_args(["smoke", "--out", "x", "--record-profile", "lean"]).record_profile == "lean"
    with pytest.raises(SystemExit) as e:
        parser().parse_args(["smoke", "--out", "x", "--record-profile", "tiny"])
    assert e.value.code == 2
