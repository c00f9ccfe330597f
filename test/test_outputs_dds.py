"""The controller node's outputs (``nodes/outputs.py``) on a real DDS graph, in this process: a
lockstep stamped command written while no reader has matched reaches none (volatile, reliable),
so it is kept and published again once a reader has matched, once."""

from __future__ import annotations

import time

import numpy as np
import pytest

from nodes_support import NodeSpinner
from umvic_ros.model import ArmModel
from umvic_ros.nodes.controller_node import default_params
from umvic_ros.runtime import topics as T
from umvic_ros.runtime.loop import ControlLoop, Output


def _wait(cond, timeout=20.0):
    t0 = time.monotonic()
    while not cond():
        assert time.monotonic() - t0 < timeout, "timed out"
        time.sleep(0.01)


@pytest.mark.timeout(120)
def test_a_stamped_command_no_reader_got_is_published_again_once_one_matches(ros_context):
    from rclpy.lifecycle import LifecycleNode
    from sensor_msgs.msg import JointState

    from umvic_ros.nodes.msgs import qos_profile, stamp_to_ns
    from umvic_ros.nodes.outputs import Outputs

    loop = ControlLoop.from_params(ArmModel(), default_params())
    assert loop.qos_mode == T.LOCKSTEP
    node = LifecycleNode("outputs_under_test", context=ros_context)
    out = Outputs(node, loop, None, lambda topic, side: None)
    for p in out.entities:
        p.on_activate(None)
    tau = np.arange(7.0)
    try:
        out.publish(Output(5_000_000, tau, True, np.zeros(7), np.zeros(7), None))
        assert not out.retry_unsent()  # still no reader: kept
        got = []
        sp = NodeSpinner(ros_context, "outputs_reader")
        sp.node.create_subscription(JointState, T.TORQUE_COMMAND_STAMPED.name, got.append,
                                    qos_profile(T.TORQUE_COMMAND_STAMPED, T.LOCKSTEP))
        sp.start()
        try:
            _wait(lambda: out.pub_cmd_stamped.get_subscription_count() > 0)
            assert out.retry_unsent() and loop.counts["command.republished"] == 1
            assert not out.retry_unsent()  # once
            _wait(lambda: len(got) >= 1)
            m = got[0]
            assert stamp_to_ns(m.header.stamp) == 5_000_000 and np.array_equal(np.asarray(m.effort), tau)
            # with a reader matched, a command is not kept
            out.publish(Output(5_500_000, tau + 1.0, True, np.zeros(7), np.zeros(7), None))
            assert not out.retry_unsent()
            _wait(lambda: len(got) >= 2)
            assert [stamp_to_ns(x.header.stamp) for x in got] == [5_000_000, 5_500_000]
            assert list(got[1].name) == list(loop.joints)
        finally:
            sp.close()
    finally:
        node.destroy_node()
