"""A recorder that falls behind loses nothing in lockstep (nodes/recorder.py ``_reader_qos``).

A reliable KEEP_LAST 1000 writer (the lockstep QoS of every topic) sends 3000 joint_states while
the recorder's node is not spun at all (its Python side as starved as it gets; DDS's own threads
still run). The recorder's lockstep reader (``LOCKSTEP_READER_DEPTH``) holds and acknowledges
every sample: once spun it records all 3000 with ``lost`` 0. A KEEP_LAST 1000 reader beside it on the same node, under the
same conditions, keeps only the newest 1000: the backlog the test creates is real.
"""

from __future__ import annotations

import time

import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("rosbags")

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from umvic_ros.nodes.msgs import qos_profile  # noqa: E402
from umvic_ros.nodes.recorder import Recorder  # noqa: E402
from umvic_ros.runtime import topics as T  # noqa: E402

N = 3000


@pytest.mark.timeout(120)
def test_a_starved_recorder_records_every_lockstep_sample(ros_context, tmp_path):
    pub_node = rclpy.create_node("backlog_driver", context=ros_context)
    rec_node = rclpy.create_node("backlog_recorder", context=ros_context)
    try:
        rec = Recorder(rec_node, tmp_path / "bag", T.LOCKSTEP, specs=[T.JOINT_STATES])
        kept = []
        rec_node.create_subscription(JointState, T.JOINT_STATES.name, lambda m: kept.append(m.header.stamp.nanosec),
                                     qos_profile(T.JOINT_STATES, T.LOCKSTEP))
        pub = pub_node.create_publisher(JointState, T.JOINT_STATES.name, qos_profile(T.JOINT_STATES, T.LOCKSTEP))
        t0 = time.monotonic()
        while pub.get_subscription_count() < 2:
            assert time.monotonic() - t0 < 30.0, "the recorder's subscriptions did not match"
            time.sleep(0.05)
        msg = JointState(name=["a"], position=[0.0], velocity=[0.0], effort=[0.0])
        for k in range(N):
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 500_000, 1_000_000_000)
            msg.position[0] = float(k)
            pub.publish(msg)
        assert pub.wait_for_all_acked(rclpy.duration.Duration(seconds=30.0))  # the readers hold them all
        ex = SingleThreadedExecutor(context=ros_context)
        ex.add_node(rec_node)
        t0 = time.monotonic()
        while rec.stats["/joint_states"].received < N and time.monotonic() - t0 < 30.0:
            ex.spin_once(timeout_sec=0.1)
        for _ in range(20):
            ex.spin_once(timeout_sec=0.05)
        summary = rec.close()
        ex.shutdown()
    finally:
        rec_node.destroy_node()
        pub_node.destroy_node()
    st = summary["/joint_states"]
    assert st["recorded"] == N and st["published_seq"] == N and st["lost"] == 0, st
    assert len(kept) <= 1000, len(kept)  # the KEEP_LAST reader lost the oldest
