"""A lockstep DDS run with injected faults (sim node ``faults`` parameter, umvic_ros.sim.faults)
stays bounded: sea_arm_sim and umvic_controller as separate processes, the test process
records what the controller sends, the true state (sim/truth) and /diagnostics."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")  # the simulator: pip only (no rosdep key); skipped on a robot PC without it

import yaml

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from umvic_ros.model import ArmModel  # noqa: E402
from umvic_ros.runtime import topics as T  # noqa: E402
from umvic_ros.nodes.msgs import msg_class, qos_profile, stamp_to_ns  # noqa: E402
from umvic_ros.sim.truth import truth_offsets  # noqa: E402
from nodes_support import NodeSpinner, stop  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable
START = np.array([0.0, 0.9, 0.0, 0.8, 0.0, 0.0, 0.0])  # the free world's start pose
DURATION = 1.6
CONTROLLER = {
    "trajectory": {"home": (START + [0.0, -0.05, 0.0, 0.08, 0.0, 0.05, 0.0]).tolist(), "home_time": 1.0,
                   "settle_time": 0.2, "pattern": ["hold"] * 7},
    "gains": {"ramp_time": 0.3},
    "safety": {"recovery_samples": 10},
}
FAULTS = """
seed: 4
command_timeout: 0.2
events:
  - {kind: dropout, start: 0.5, duration: 0.02}
  - {kind: wrench_spike, start: 0.6, duration: 0.003, force: [0.0, 0.0, 900.0]}
  - {kind: nan, start: 0.7, duration: 0.002, signal: q, joint: left_e1}
  - {kind: command_delay, start: 0.8, duration: 0.05, steps: 3}
  - {kind: command_drop, start: 0.9, duration: 0.01}
  - {kind: noise_burst, start: 0.95, duration: 0.05, std: {q: 0.003, dq: 0.1, force: 5.0}}
  - {kind: nan, start: 1.0, duration: 0.001, signal: dtheta, joint: left_w1, value: inf}
random:
  start: 1.05
  end: 1.5
  dropout: {rate: 8.0, duration: [0.0005, 0.01]}
  nan: {rate: 8.0, duration: [0.0005, 0.002]}
"""
STEPS = int(round(DURATION / 5e-4))


def _record(ctx, tmp: Path) -> dict:
    spinner = NodeSpinner(ctx, "test_faults_harness")
    node = spinner.node
    q = qos_profile(T.JOINT_STATES, T.LOCKSTEP)
    rec = {"cmd": [], "truth": [], "diag": [], "js": []}
    lock = threading.Lock()

    def keep(key):
        def cb(m):
            with lock:
                rec[key].append(m)
        return cb

    cmd_sub = node.create_subscription(JointState, "torque_command_stamped", keep("cmd"), q)
    node.create_subscription(Float64MultiArray, "sim/truth", keep("truth"), q)
    for topic in ("motor_states", "wrench"):  # the sim starts once these exist too (min_subscribers 2)
        node.create_subscription(JointState if topic == "motor_states" else msg_class(T.WRENCH), topic,
                                 lambda m: None, q)
    node.create_subscription(JointState, "joint_states", keep("js"), q)
    node.create_subscription(DiagnosticArray, "/diagnostics", keep("diag"), qos_profile(T.DIAGNOSTICS, T.LOCKSTEP))
    spinner.start()
    ctl_file = tmp / "controller.yaml"
    ctl_file.write_text(yaml.safe_dump({"umvic_controller": {"ros__parameters": CONTROLLER}}))
    sim_file = tmp / "sim.yaml"
    sim_file.write_text(yaml.safe_dump({"sea_arm_sim": {"ros__parameters": {
        "duration": DURATION, "truth_decimation": 5, "faults": FAULTS, "min_subscribers": 2}}}))
    logs = {k: open(tmp / f"{k}.log", "w") for k in ("controller", "sim")}
    env = dict(os.environ)
    ctl = subprocess.Popen([PY, "-m", "umvic_ros.nodes.controller_node", "--ros-args",
                            "--params-file", str(ctl_file), "-p", "autostart:=true",
                            "-p", "use_sim_time:=true", "-p", "loop.diagnostics_rate:=5.0"],
                           cwd=ROOT, env=env, stdout=logs["controller"], stderr=subprocess.STDOUT)
    t0 = time.monotonic()  # the sim only once this process has matched the controller's commands
    while cmd_sub.get_publisher_count() < 1 and time.monotonic() - t0 < 90 and ctl.poll() is None:
        time.sleep(0.05)
    sim = subprocess.Popen([PY, "-m", "umvic_ros.nodes.sim_node", "--ros-args", "--params-file", str(sim_file)],
                           cwd=ROOT, env=env, stdout=logs["sim"], stderr=subprocess.STDOUT)
    try:
        sim.wait(timeout=240)
        # the controller's diagnostics after the last step (5 Hz), and the last samples
        n0 = len(rec["diag"])
        t0 = time.monotonic()
        while time.monotonic() - t0 < 10 and len(rec["diag"]) < n0 + 4:
            time.sleep(0.1)
    finally:
        for p in (sim, ctl):
            stop(p)
        spinner.close()
        for f in logs.values():
            f.close()
    rec["sim_log"] = (tmp / "sim.log").read_text()
    rec["ctl_log"] = (tmp / "controller.log").read_text()
    return rec


@pytest.fixture(scope="module")
def faulty_run(tmp_path_factory, ros_context):
    return _record(ros_context, tmp_path_factory.mktemp("faults_dds"))


def _last_controller_inputs(diags) -> dict:
    out = {}
    for arr in diags:
        for st in arr.status:
            if st.name.endswith(": inputs") and st.name.startswith("umvic_controller"):
                out = {kv.key: kv.value for kv in st.values}
    return out


@pytest.mark.timeout(300)
def test_lockstep_with_injected_faults_stays_bounded(faulty_run):
    r = faulty_run
    assert f"{STEPS} steps" in r["sim_log"], r["sim_log"][-2000:] + r["ctl_log"][-2000:]
    counts = json.loads(re.search(r"sea_arm_sim: counts (\{.*\})", r["sim_log"]).group(1))
    f = counts["faults"]
    for kind in ("dropout", "wrench_spike", "nan", "command_delay", "command_drop", "noise_burst"):
        assert f.get(kind, 0) > 0, f
    assert f["dropped_states"] > 40 + 5  # the 0.02 s window plus random ones
    # every complete state was answered by a command for THAT state, nothing else was applied
    pub = counts["published"]
    assert pub["joint_states"] == STEPS - f["dropped_states"]
    assert counts["commands"] == pub["joint_states"] and counts["unmatched_stamps"] == 0
    assert counts["bad_commands"] == 0
    # the controller's commands: one per published state (the sim started once this third
    # participant subscribed, min_subscribers 2; should the command stream still have matched a
    # few steps late, from then on it misses nothing: reliable)
    cmd = sorted(r["cmd"], key=lambda m: stamp_to_ns(m.header.stamp))
    js = {stamp_to_ns(m.header.stamp) for m in r["js"]}
    assert len(js) == pub["joint_states"]
    s0 = stamp_to_ns(cmd[0].header.stamp)
    assert {stamp_to_ns(m.header.stamp) for m in cmd} == {s for s in js if s >= s0}
    assert s0 < 0.4e9, s0 * 1e-9  # before the first fault
    model = ArmModel()
    lim = np.asarray(model.sea.tau_max)
    tau = np.array([m.effort for m in cmd])
    t = np.array([stamp_to_ns(m.header.stamp) * 1e-9 for m in cmd])
    assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= lim + 1e-12)
    gap = np.maximum(np.diff(t), 5e-4)
    assert np.all(np.abs(np.diff(tau, axis=0)) <= 50000.0 * gap[:, None] + 1e-9)
    # the true state stays bounded: inside the joint limits, slow, near the commanded pose
    off = truth_offsets()
    truth = np.array([m.data for m in r["truth"]])
    assert len(truth) >= STEPS // 5 - 2
    q, dq = truth[:, off["q"]], truth[:, off["dq"]]
    assert np.all(q >= model.q_min) and np.all(q <= model.q_max)
    assert np.abs(dq).max() < 1.0, np.abs(dq).max()
    home = np.asarray(CONTROLLER["trajectory"]["home"])
    late = truth[:, off["time"]][:, 0] > 1.2
    assert np.abs(q[late] - home).max() < 0.05, np.abs(q[late] - home).max()
    # the safe behaviour ran and recovered each time: the run ends in RUN
    inputs = _last_controller_inputs(r["diag"])
    assert int(inputs.get("state.invalid", 0)) >= 4 and int(inputs.get("safety.holds", 0)) >= 2, inputs
    assert int(inputs.get("wrench.wrench_too_large", 0)) >= 6, inputs
    assert inputs.get("safety.recoveries") == inputs.get("safety.holds"), inputs


@pytest.mark.timeout(120)
def test_sim_node_refuses_an_invalid_fault_file(tmp_path, ros_domain):
    f = tmp_path / "bad_faults.yaml"
    f.write_text("events:\n  - {kind: dropout, start: 0.5, topics: [joint_state]}\n")
    r = subprocess.run([PY, "-m", "umvic_ros.nodes.sim_node", "--ros-args", "-p", f"faults_file:={f}"],
                       cwd=ROOT, capture_output=True, text=True, timeout=100)
    assert r.returncode != 0 and "events[0].topics" in r.stderr and "joint_state" in r.stderr, r.stderr[-2000:]


@pytest.mark.timeout(120)
def test_lockstep_publishes_an_unanswered_state_again(tmp_path, ros_context):
    """A controller that never saw the first state (its reader matched a moment too late: the
    state topics are volatile) gets it again after ``resend_after``; the run then goes on."""
    from umvic_ros.nodes.msgs import fill_joint_state, set_stamp_ns

    spinner = NodeSpinner(ros_context, "test_resend_controller")
    node = spinner.node
    q = qos_profile(T.JOINT_STATES, T.LOCKSTEP)
    pub = node.create_publisher(JointState, "torque_command_stamped", q)
    seen: list[int] = []

    def on_js(m):  # the holding torque K (th - q) = effort; the first copy of state 0 is ignored
        seen.append(stamp_to_ns(m.header.stamp))
        if len(seen) == 1:
            return
        out = JointState()
        out.header.stamp = m.header.stamp
        fill_joint_state(out, list(m.name), effort=list(m.effort))
        pub.publish(out)

    node.create_subscription(JointState, "joint_states", on_js, q)
    for topic, typ in (("motor_states", JointState), ("wrench", msg_class(T.WRENCH))):
        node.create_subscription(typ, topic, lambda m: None, q)
    spinner.start()
    log = open(tmp_path / "sim.log", "w")
    sim = subprocess.Popen([PY, "-m", "umvic_ros.nodes.sim_node", "--ros-args", "-p", "duration:=0.01",
                            "-p", "resend_after:=0.5", "-p", "truth_decimation:=0"],
                           cwd=ROOT, env=dict(os.environ), stdout=log, stderr=subprocess.STDOUT)
    try:
        sim.wait(timeout=90)
    finally:
        stop(sim)
        spinner.close()
        log.close()
    text = (tmp_path / "sim.log").read_text()
    assert "published it again (1 resends)" in text, text
    counts = json.loads(re.search(r"sea_arm_sim: counts (\{.*\})", text).group(1))
    assert counts["steps"] == 20 and counts["resends"] == 1 and counts["commands"] == 20, counts
    assert counts["published"]["joint_states"] == 20  # distinct states; the resend is counted apart
    assert seen[:2] == [0, 0] and len(set(seen)) == 20
