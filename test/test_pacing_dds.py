"""The lockstep simulator paced by a recorder's progress (``pace_topic``, ``pace_lead``), over DDS:
the simulator node as a process, this test as its controller (a zero torque per state) and as the
recorder (the progress it publishes). The simulator holds a state that would run more than
``pace_lead`` ahead of the progress, goes on once the progress moves, and counts the holds."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from nodes_support import NodeSpinner, stop

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("mujoco")

from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from umvic_ros.nodes.msgs import qos_profile, set_stamp_ns, stamp_to_ns  # noqa: E402
from umvic_ros.runtime import topics as T  # noqa: E402

LEAD = 0.01  # s of sim time: 20 states


@pytest.mark.timeout(180)
def test_the_lockstep_sim_waits_for_the_recorders_progress(ros_context, tmp_path):
    sp = NodeSpinner(ros_context, "pacing_test")
    n = sp.node
    q = qos_profile(T.JOINT_STATES, T.LOCKSTEP)
    cmd_pub = n.create_publisher(JointState, T.TORQUE_COMMAND_STAMPED.name, qos_profile(T.TORQUE_COMMAND_STAMPED,
                                                                                           T.LOCKSTEP))
    prog_pub = n.create_publisher(Clock, "test/progress", qos_profile(T.CLOCK, T.LOCKSTEP))
    stamps: list[int] = []
    lock = threading.Lock()

    def on_state(m):  # answer every state with a zero torque, stamped with its stamp
        with lock:
            stamps.append(stamp_to_ns(m.header.stamp))
        c = JointState()
        c.header.stamp = m.header.stamp
        c.name = list(m.name)
        c.position, c.velocity, c.effort = [0.0] * len(m.name), [0.0] * len(m.name), [0.0] * len(m.name)
        cmd_pub.publish(c)

    n.create_subscription(JointState, T.JOINT_STATES.name, on_state, q)
    sp.start()

    def progress(t_s: float):
        m = Clock()
        set_stamp_ns(m.clock, int(round(t_s * 1e9)))
        prog_pub.publish(m)

    def count():
        with lock:
            return len(stamps)

    def settle(timeout=20.0, quiet=1.0):
        t0, last, t_last = time.monotonic(), -1, time.monotonic()
        while time.monotonic() - t0 < timeout:
            c = count()
            if c != last:
                last, t_last = c, time.monotonic()
            elif time.monotonic() - t_last > quiet:
                return c
            progress(progress.at)
            time.sleep(0.05)
        return count()

    log = open(tmp_path / "sim.log", "w")
    sim = subprocess.Popen([sys.executable, "-m", "umvic_ros.nodes.sim_node", "--ros-args", "-p", "duration:=0.2",
                            "-p", "pace_topic:=test/progress", "-p", f"pace_lead:={LEAD}", "-p", "truth_decimation:=0",
                            "-p", "start_topics:=[joint_states]"], stdout=log, stderr=subprocess.STDOUT)
    try:
        t0 = time.monotonic()
        while prog_pub.get_subscription_count() == 0 and time.monotonic() - t0 < 60:
            time.sleep(0.05)
        progress.at = 0.0
        held = settle()
        last = stamps[held - 1] * 1e-9
        assert 0 < held <= 30 and last <= LEAD + 0.0015, (held, last)  # held at pace_lead ahead of 0
        progress.at = 0.05
        moved = settle()
        last = stamps[moved - 1] * 1e-9
        assert moved > held and 0.05 + LEAD - 0.0015 <= last <= 0.05 + LEAD + 0.0015, (held, moved, last)
        progress.at = 1.0  # past the end: the run finishes
        t0 = time.monotonic()
        while sim.poll() is None and time.monotonic() - t0 < 60:
            progress(1.0)
            time.sleep(0.05)
        assert sim.returncode == 0
    finally:
        stop(sim)
        log.close()
        sp.close()
    text = (tmp_path / "sim.log").read_text()
    assert '"paced": ' in text and "400 steps" in text, text[-2000:]
    assert np.all(np.diff(stamps[:moved]) > 0)
