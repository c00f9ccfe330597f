"""A second reader: bags written by umvic_ros.bags (rosbags) decode with `mcap` +
`mcap-ros2-support`, every topic, to the same values, with the embedded ros2msg schemas and the
offered QoS as channel metadata. Two written bags cover every message type of the package's
topics; the DDS-recorded bags are checked in test_experiment_dds."""

import pytest

pytest.importorskip("rosbags")  # bags: pip only (no rosdep key); skipped on a robot PC without it
pytest.importorskip("mcap")     # the second reader: pip only (mcap, mcap-ros2-support)
pytest.importorskip("mcap_ros2")

import numpy as np  # noqa: E402

from mcap_check import compare_with_rosbags  # noqa: E402
from run_bag import write_run_bag  # noqa: E402
from umvic_ros.bags import BagWriter  # noqa: E402
from umvic_ros.bags import messages as bm  # noqa: E402
from umvic_ros.bags.typestore import typestore  # noqa: E402
from umvic_ros.runtime import topics as T  # noqa: E402

#: the message types of the two bags below
RUN_BAG_TYPES = {"sensor_msgs/msg/JointState", "geometry_msgs/msg/WrenchStamped", "rosgraph_msgs/msg/Clock",
                 "std_msgs/msg/Float64MultiArray", "std_msgs/msg/String"}
OTHER_TYPES = {"diagnostic_msgs/msg/DiagnosticArray", "trajectory_msgs/msg/JointTrajectory",
               "std_msgs/msg/Float64MultiArray"}


def write_other_types(path):
    """One bag with the topic types the run bag leaves out: diagnostics, truth (with NaN),
    a reference trajectory."""
    store = typestore()
    ty = store.types
    with BagWriter(path) as bag:
        for spec in (T.DIAGNOSTICS, T.SIM_TRUTH, T.REFERENCE):
            bag.add_topic(spec.resolved(), spec.type_name, T.qos_fields(spec, T.LOCKSTEP))
        st = ty["diagnostic_msgs/msg/DiagnosticStatus"](
            level=1, name="umvic_controller: loop", message="HOLD", hardware_id="umvic_ros",
            values=[ty["diagnostic_msgs/msg/KeyValue"](key="state", value="HOLD")])
        bag.write(T.DIAGNOSTICS.resolved(), 5, ty["diagnostic_msgs/msg/DiagnosticArray"](header=bm.header(0.0),
                                                                                          status=[st]))
        bag.write(T.SIM_TRUTH.resolved(), 5, bm.float_array([0.0, 1.5, float("nan")]))
        pt = ty["trajectory_msgs/msg/JointTrajectoryPoint"](
            positions=np.array([0.1, 0.2]), velocities=np.array([0.0, 0.0]), accelerations=np.array([0.0, 0.0]),
            effort=np.array([0.0, 0.0]), time_from_start=ty["builtin_interfaces/msg/Duration"](sec=1, nanosec=5))
        bag.write(T.REFERENCE.resolved(), 6, ty["trajectory_msgs/msg/JointTrajectory"](
            header=bm.header(0.0), joint_names=["a", "b"], points=[pt]))


def test_the_two_bags_cover_every_topic_type():
    assert {s.type_name for s in T.ALL_TOPICS} <= RUN_BAG_TYPES | OTHER_TYPES


@pytest.mark.parametrize("kind", ["run_bag", "other_types"])
def test_every_topic_decodes_to_the_same_values(kind, tmp_path):
    path = tmp_path / "bag"
    if kind == "run_bag":
        write_run_bag(path, rate_hz=200.0, duration_s=0.5)
    else:
        write_other_types(path)
    got = compare_with_rosbags(path)
    types = {sc.name for rows in got.values() for _, _, (sc, _) in rows[:1]}
    assert types == (RUN_BAG_TYPES if kind == "run_bag" else OTHER_TYPES)
    # 100 steps of 14 per-step topics and one event; 3 single messages
    assert sum(len(v) for v in got.values()) == (100 * 14 + 1 if kind == "run_bag" else 3)
