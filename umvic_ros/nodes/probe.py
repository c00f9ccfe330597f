"""One side of ``umvic_bench loop --probe``: publish or receive 7-joint JointStates at 2 kHz.

    python -m umvic_ros.nodes.probe pub|sub RAW CPU N      (RAW: 1 = a raw subscription)

Prints one JSON line: ``publish_us`` (pub) or ``received``, ``executor_thread_cpu_us_per_msg``,
``process_cpu_us_per_msg`` (sub).
"""

from __future__ import annotations

import json
import os
import sys
import time

import numpy as np
import rclpy
from rclpy.node import Node

from umvic_ros.nodes.msgs import fill_joint_state, msg_class, qos_profile
from umvic_ros.nodes.spin import make_executor
from umvic_ros.runtime import topics as T

RATE_HZ = 2000.0


def probe_child(role: str, raw: bool, cpu: int, n: int) -> None:
    """One side of ``--probe`` on topic ``umvic_probe`` (the realtime QoS of ``joint_states``).

    Args:
        role: ``pub`` sends ``n`` JointStates (7 joints) at 2 kHz on absolute deadlines
            (busy-waiting between them, so only the publish call is timed), after a
            subscriber matched and 1 s more; ``sub`` receives them with ``make_executor()``
            and a counting callback, from its first message for 0.8 x the publisher's
            duration (60 s at most for the first message).
        raw: ``sub`` only: a raw subscription (CDR bytes, no message objects).
        cpu: CPU to pin the process to (-1: none).
        n: messages the publisher sends.

    Prints one JSON line: ``{"publish_us"}`` (mean per publish call) for ``pub``;
    ``{"received", "executor_thread_cpu_us_per_msg", "process_cpu_us_per_msg"}`` for ``sub``.
    """
    if cpu >= 0:
        os.sched_setaffinity(0, {cpu})
    rclpy.init()
    node = Node(f"umvic_probe_{role}")
    qos = qos_profile(T.JOINT_STATES, T.REALTIME, control=True)
    JS = msg_class(T.JOINT_STATE)
    if role == "sub":
        got = [0]
        node.create_subscription(JS, "umvic_probe", lambda m: got.__setitem__(0, got[0] + 1), qos, raw=raw)
        ex = make_executor()
        ex.add_node(node)
        t_end = time.monotonic() + 60.0
        while got[0] == 0 and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.1)
        k0, c0, tc0, w0 = got[0], time.process_time(), time.thread_time(), time.monotonic()
        while time.monotonic() - w0 < n / RATE_HZ * 0.8:
            ex.spin_once(timeout_sec=0.1)
        k = max(got[0] - k0, 1)
        print(json.dumps({"received": k, "executor_thread_cpu_us_per_msg": round((time.thread_time() - tc0) / k * 1e6, 1),
                          "process_cpu_us_per_msg": round((time.process_time() - c0) / k * 1e6, 1)}), flush=True)
    else:
        pub = node.create_publisher(JS, "umvic_probe", qos)
        while pub.get_subscription_count() == 0:
            time.sleep(0.05)
        time.sleep(1.0)
        m = fill_joint_state(JS(), [f"j{i}" for i in range(7)], np.arange(7.0), np.arange(7.0), np.arange(7.0))
        spent, period, deadline = 0, int(1e9 / RATE_HZ), time.monotonic_ns()
        for _ in range(n):
            t = time.monotonic_ns()
            pub.publish(m)
            spent += time.monotonic_ns() - t
            deadline += period
            while time.monotonic_ns() < deadline:
                pass
        print(json.dumps({"publish_us": round(spent / n * 1e-3, 1)}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    probe_child(sys.argv[1], sys.argv[2] == "1", int(sys.argv[3]), int(sys.argv[4]))
