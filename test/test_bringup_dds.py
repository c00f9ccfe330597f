"""Bringing the controller up against a driver that is not the simulator, over DDS.

* A driver whose joint_states and wrench carry different stamps (as real drivers' do) under the
  shipped ``loop.sync: exact``: the node never steps, says why in a WARN naming the sync rule and
  the stamps, and exits without a loop line of NaNs. Its first log lines are printed
  (``pytest -s``).
* config/ros2_control.yaml: a reliable, joint_states-only publisher with its own stamps and a
  reliable depth-1 subscriber on the remapped command topic /effort_controller/commands get
  commands; the node's command publisher is RELIABLE keep-last 1 and it reads joint_states only.
* A best-effort command publisher (``loop.qos: realtime``) and that reliable subscriber: nothing
  is delivered and the node logs the incompatible QoS; rclpy's QoS override on the remapped
  name (``qos_overrides./effort_controller/commands.publisher.reliability``) repairs it.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from nodes_support import HOME, FakeDriver, NodeSpinner, stop
from plant import SpongPlant

rclpy = pytest.importorskip("rclpy")

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from umvic_ros.model import ArmModel  # noqa: E402
from umvic_ros.paths import config_path  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable
COMMANDS = "/effort_controller/commands"
#: a reliable keep-last-1 reader, as an effort forward-command controller on Cyclone DDS subscribes
RELIABLE_1 = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
#: joint_state_broadcaster's publisher on Fast DDS (SystemDefaultsQoS: reliable, transient local)
JSB_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def controller(args, log_path: Path) -> subprocess.Popen:
    # a params file given before a -p would override it (rcl): the file first. The stale timeout
    # is far above any pause of the test's driver thread under load (no HOLD from the test itself)
    return subprocess.Popen([PY, "-m", "umvic_ros.nodes.controller_node", "--ros-args", *args, "-p", "autostart:=true",
                             "-p", "loop.stale_timeout:=5.0"], cwd=ROOT, env=dict(os.environ),
                            stdout=open(log_path, "w"), stderr=subprocess.STDOUT)


def wait_for(cond, timeout: float, what: str, proc=None, log: Path | None = None):
    t0 = time.monotonic()
    while not cond():
        if proc is not None and proc.poll() is not None:
            pytest.fail(f"the controller exited ({proc.returncode}) while waiting for {what}:\n"
                        + (log.read_text()[-3000:] if log else ""))
        if time.monotonic() - t0 > timeout:
            pytest.fail(f"no {what} in {timeout} s" + ("\n" + log.read_text()[-3000:] if log else ""))
        time.sleep(0.05)


class Commands:
    """Torque commands received on ``topic`` with ``qos``."""

    def __init__(self, node, topic: str, qos):
        self.lock = threading.Lock()
        self.msgs: list[np.ndarray] = []
        node.create_subscription(Float64MultiArray, topic, self._on, qos)

    def _on(self, m):
        with self.lock:
            self.msgs.append(np.array(m.data))

    def __len__(self):
        with self.lock:
            return len(self.msgs)


@pytest.fixture
def side(ros_context):
    sp = NodeSpinner(ros_context, "test_driver")
    yield sp
    sp.close()


@pytest.mark.timeout(120)
def test_mismatched_stamps_are_named_and_nothing_steps(side, tmp_path):
    model = ArmModel()
    log = tmp_path / "controller.log"
    cmds = Commands(side.node, "torque_command", RELIABLE_1)
    drv = FakeDriver(side.node, SpongPlant(model).at_rest(HOME), model.sea.K, wrench_offset_ns=137_000)
    side.start()
    ctl = controller(["--params-file", str(config_path("umvic.yaml"))], log)
    drv.start()
    try:
        wait_for(lambda: "loop.sync: exact waits for" in log.read_text(), 30.0, "WARN about the stamps", ctl, log)
    finally:
        drv.stop()
        if ctl.poll() is None:
            ctl.send_signal(signal.SIGINT)
        try:
            ctl.wait(timeout=20)
        finally:
            stop(ctl)
    text = log.read_text()
    lines = text.splitlines()
    print("\nfirst 10 log lines of the controller (joint_states and wrench stamped 0.137 ms apart):")
    for line in lines[:10]:
        print("  " + line)
    warn = next(line for line in lines if "loop.sync: exact waits for" in line)
    assert warn.startswith("[WARN]")
    m = re.search(r"joint_states (\d+\.\d{9}) s, motor_states (\d+\.\d{9}) s, wrench (\d+\.\d{9}) s", warn)
    assert m, warn
    js, ms, wr = (int(x.replace(".", "")) for x in m.groups())  # ns, as the driver stamped them
    assert wr not in (js, ms) and max(js, ms, wr) - min(js, ms, wr) < 10_000_000, warn
    assert "loop.sync: latest" in warn  # and what to do about it
    assert len(cmds) == 0
    assert "[INFO]" in lines[0] and "robot:" in text and "a step waits for joint_states, motor_states and wrench" \
        in text
    assert "exit: no step ran" in text and "nan" not in text.split("exit:")[-1].lower()
    assert ctl.returncode == 0, text[-2000:]


@pytest.mark.timeout(120)
def test_ros2_control_profile_delivers_to_a_reliable_depth_1_subscriber(side, tmp_path):
    model = ArmModel()
    log = tmp_path / "controller.log"
    cmds = Commands(side.node, COMMANDS, RELIABLE_1)
    drv = FakeDriver(side.node, SpongPlant(model).at_rest(HOME), model.sea.K, qos=JSB_QOS, joint_states_only=True)
    side.start()
    ctl = controller(["--params-file", str(config_path("ros2_control.yaml")), "-r", f"torque_command:={COMMANDS}"],
                     log)
    drv.start()
    try:
        wait_for(lambda: len(cmds) >= 300, 40.0, "300 commands on " + COMMANDS, ctl, log)
        infos = side.node.get_publishers_info_by_topic(COMMANDS)
        readers = {t: [i.node_name for i in side.node.get_subscriptions_info_by_topic(t)]
                   for t in ("/joint_states", "/motor_states", "/wrench")}
    finally:
        drv.stop()
        stop(ctl)
    assert len(infos) == 1
    # joint_states only: th from the spring torque, the trigger on the observer (status.inputs_used)
    assert readers == {"/joint_states": ["umvic_controller"], "/motor_states": [], "/wrench": []}, readers
    q = infos[0].qos_profile
    assert q.reliability == ReliabilityPolicy.RELIABLE and q.durability == DurabilityPolicy.VOLATILE
    with cmds.lock:
        c = np.array(cmds.msgs)
    assert c.shape[1] == 7 and np.isfinite(c).all()
    assert np.abs(c[-1]).max() > 1.0  # holding the arm against gravity: th from the spring torque
    text = log.read_text()
    assert "qos ros2_control" in text and "motor state from th = q + effort / K" in text and "reads joint_states;" in text


@pytest.mark.timeout(120)
@pytest.mark.parametrize("override", [False, True], ids=["best_effort", "qos_override"])
def test_incompatible_qos_is_logged_and_the_override_repairs_it(side, tmp_path, override):
    model = ArmModel()
    log = tmp_path / "controller.log"
    cmds = Commands(side.node, COMMANDS, RELIABLE_1)
    drv = FakeDriver(side.node, SpongPlant(model).at_rest(HOME), model.sea.K, qos=JSB_QOS, joint_states_only=True)
    side.start()
    args = ["--params-file", str(config_path("ros2_control.yaml")), "-r", f"torque_command:={COMMANDS}",
            "-p", "loop.qos:=realtime"]
    if override:
        args += ["-p", f"qos_overrides.{COMMANDS}.publisher.reliability:=reliable"]
    ctl = controller(args, log)
    drv.start()
    try:
        if override:
            wait_for(lambda: len(cmds) >= 300, 40.0, "300 commands", ctl, log)
        else:
            wait_for(lambda: "incompatible QoS" in log.read_text(), 40.0, "incompatible-QoS WARN", ctl, log)
            wait_for(lambda: "RUN" in log.read_text(), 20.0, "the law running", ctl, log)
            time.sleep(0.5)
    finally:
        drv.stop()
        stop(ctl)
    text = log.read_text()
    if override:
        assert "incompatible QoS" not in text
    else:
        line = next(x for x in text.splitlines() if "incompatible QoS" in x)
        assert line.startswith("[WARN]") and COMMANDS in line and "RELIABILITY" in line, line
        assert len(cmds) == 0
