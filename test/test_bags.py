"""umvic_ros.bags: MCAP rosbag2 writing with QoS metadata, read-back with rosbags, and the
Fast-CDR padding of empty float64 arrays (rclpy-serialized bytes rosbags cannot read)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rosbags")  # bags: pip only (no rosdep key); skipped on a robot PC without it

from rosbags.rosbag2 import Reader
from rosbags.serde import SerdeError

from umvic_ros.bags import (
    BagError,
    BagReader,
    BagWriter,
    cdr_readable,
    from_ros_message,
    qos_from_fields,
    typestore,
)
from umvic_ros.bags import messages as bm

JS = 'sensor_msgs/msg/JointState'
F64 = 'std_msgs/msg/Float64MultiArray'
RELIABLE = {'history': 'keep_last', 'depth': 1000, 'reliability': 'reliable', 'durability': 'volatile'}
BEST_EFFORT = {'history': 'keep_last', 'depth': 10, 'reliability': 'best_effort', 'durability': 'volatile'}
NAMES = ['left_s0', 'left_s1', 'left_e0', 'left_e1', 'left_w0', 'left_w1', 'left_w2']


def test_round_trip_values_qos_custom_data_and_mcap(tmp_path):
    path = tmp_path / 'bag'
    rng = np.random.default_rng(1)
    q = rng.normal(size=(50, 7))
    with BagWriter(path, custom_data={'experiment': 'unit', 'joints': NAMES}) as bag:
        bag.add_topic('/joint_states', JS, RELIABLE)
        bag.add_topic('/torque_command', F64, BEST_EFFORT)
        bag.add_topic('/wrench', 'geometry_msgs/msg/WrenchStamped', RELIABLE)
        for i in range(50):
            t = 0.0005 * i
            bag.write('/joint_states', 1_000 + i, bm.joint_state(t, NAMES, q[i], 2 * q[i], 3 * q[i]))
            bag.write('/torque_command', 1_000 + i, bm.float_array(-q[i]))
            bag.write('/wrench', 1_000 + i, bm.wrench(t, [i, 0, -1.5]))
        assert bag.counts == {'/joint_states': 50, '/torque_command': 50, '/wrench': 50}
    assert (path / 'bag.mcap').is_file()
    with BagReader(path) as r:
        topics = r.topics
        assert topics['/joint_states'].count == 50
        assert topics['/joint_states'].qos == [RELIABLE]
        assert topics['/torque_command'].qos == [BEST_EFFORT]
        assert r.custom('experiment') == 'unit'
        assert r.custom('joints') == NAMES
        assert r.custom('missing', 7) == 7
        js = r.joint_states('/joint_states')
        assert js.names == tuple(NAMES)
        np.testing.assert_array_equal(js.position, q)
        np.testing.assert_array_equal(js.effort, 3 * q)
        np.testing.assert_allclose(js.stamp, 0.0005 * np.arange(50), atol=1e-9)
        np.testing.assert_array_equal(js.log_time, (1_000 + np.arange(50)) * 1e-9)
        np.testing.assert_array_equal(js.value('left_w1'), q[:, 5])
        np.testing.assert_array_equal(r.arrays('/torque_command').data, -q)
        w = r.wrenches('/wrench')
        np.testing.assert_array_equal(w.force[:, 0], np.arange(50))
        assert w.force.shape == (50, 3) and np.all(w.force[:, 2] == -1.5)
    # and rosbags' own reader sees the same (no umvic_ros code on the read path)
    with Reader(path) as raw:
        assert raw.message_count == 150
        conn = next(c for c in raw.connections if c.topic == '/joint_states')
        assert conn.ext.offered_qos_profiles[0].depth == 1000


def test_writer_refuses_bad_use(tmp_path):
    path = tmp_path / 'bag'
    with BagWriter(path) as bag:
        bag.add_topic('/a', F64, RELIABLE)
        with pytest.raises(BagError, match="'/a' is registered already"):
            bag.add_topic('/a', F64, RELIABLE)
        with pytest.raises(BagError, match='not in the ROS 2 Jazzy typestore'):
            bag.add_topic('/b', 'nope_msgs/msg/Nope', RELIABLE)
        with pytest.raises(BagError, match="'/c' is not registered"):
            bag.write('/c', 0, bm.float_array([1.0]))
    with pytest.raises(BagError, match='exists already'):
        BagWriter(path)
    with pytest.raises(ValueError, match="reliability: 'sometimes'"):
        qos_from_fields({**RELIABLE, 'reliability': 'sometimes'})
    with pytest.raises(ValueError, match='depth'):
        qos_from_fields({**RELIABLE, 'depth': -1})
    with pytest.raises(ValueError, match='unknown keys'):
        qos_from_fields({**RELIABLE, 'deadline': 3})
    with pytest.raises(BagError, match='not a rosbag2 bag'):
        BagReader(tmp_path)


# ----------------------------------------------------------------- rclpy bytes (Fast-CDR)

def _rclpy():
    ser = pytest.importorskip('rclpy.serialization')
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    return ser, JointState, Float64MultiArray


def test_filled_rclpy_bytes_pass_through_unchanged(tmp_path):
    ser, JointState, _ = _rclpy()
    msg = JointState(name=NAMES, position=[0.1] * 7, velocity=[0.2] * 7, effort=[0.3] * 7)
    msg.header.stamp.sec, msg.header.stamp.nanosec = 3, 500
    data = ser.serialize_message(msg)
    assert cdr_readable(data, JS)
    with BagWriter(tmp_path / 'bag') as bag:
        bag.add_topic('/js', JS, RELIABLE)
        bag.write_cdr('/js', 1, data)  # no repair needed, none given
        assert bag.repaired == {'/js': 0}
    with Reader(tmp_path / 'bag') as raw:
        (_, _, stored), = list(raw.messages())
    assert bytes(stored) == bytes(data)


@pytest.mark.parametrize('empty', ['velocity', 'velocity+effort'])
def test_empty_float_arrays_from_rclpy_are_repaired_not_misread(tmp_path, empty):
    """Fast-CDR pads after the length of an empty float64 sequence: rosbags rejects it (or
    would read the next array at the wrong offset); the writer re-serializes it."""
    ser, JointState, _ = _rclpy()
    msg = JointState(name=NAMES[:3], position=[1.0, 2.0, 3.0])
    if empty == 'velocity':
        msg.effort = [4.0, 5.0, 6.0]
    data = ser.serialize_message(msg)
    with pytest.raises(SerdeError, match='size mismatch'):
        typestore().deserialize_cdr(data, JS)
    assert not cdr_readable(data, JS)

    def repair(raw):
        return from_ros_message(ser.deserialize_message(raw, JointState), JS)

    with BagWriter(tmp_path / 'bag') as bag:
        bag.add_topic('/js', JS, RELIABLE)
        with pytest.raises(BagError, match='not a readable sensor_msgs/msg/JointState'):
            bag.write_cdr('/js', 1, data)
        bag.write_cdr('/js', 1, data, repair=repair)
        assert bag.repaired == {'/js': 1} and bag.counts == {'/js': 1}
    with BagReader(tmp_path / 'bag') as r:
        js = r.joint_states('/js')
    np.testing.assert_array_equal(js.position, [[1.0, 2.0, 3.0]])
    assert np.all(np.isnan(js.velocity))
    if empty == 'velocity':
        np.testing.assert_array_equal(js.effort, [[4.0, 5.0, 6.0]])
    else:
        assert np.all(np.isnan(js.effort))


def test_empty_float64_multiarray_repaired(tmp_path):
    ser, _, Float64MultiArray = _rclpy()
    data = ser.serialize_message(Float64MultiArray())
    assert not cdr_readable(data, F64)
    with BagWriter(tmp_path / 'bag') as bag:
        bag.add_topic('/f', F64, RELIABLE)
        bag.write_cdr('/f', 1, data, repair=lambda raw: from_ros_message(
            ser.deserialize_message(raw, Float64MultiArray), F64))
    with BagReader(tmp_path / 'bag') as r:
        assert r.arrays('/f').data.shape == (1, 0)


def test_from_ros_message_nested_sequences_and_bytes():
    ser = pytest.importorskip('rclpy.serialization')
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    status = DiagnosticStatus(level=DiagnosticStatus.WARN, name='loop', message='late',
                              hardware_id='sim', values=[KeyValue(key='missed', value='3')])
    msg = DiagnosticArray(status=[status, DiagnosticStatus(name='idle')])
    conv = from_ros_message(msg, 'diagnostic_msgs/msg/DiagnosticArray')
    back = typestore().deserialize_cdr(
        typestore().serialize_cdr(conv, 'diagnostic_msgs/msg/DiagnosticArray'),
        'diagnostic_msgs/msg/DiagnosticArray')
    assert back.status[0].level == 1 and back.status[0].values[0].value == '3'
    assert back.status[1].name == 'idle' and back.status[1].values == []
    # rclpy's own deserializer agrees with the rosbags bytes of the converted message
    again = ser.deserialize_message(
        bytes(typestore().serialize_cdr(conv, 'diagnostic_msgs/msg/DiagnosticArray')), DiagnosticArray)
    assert again == msg


def test_from_ros_message_names_the_missing_field():
    class Half:
        data = [1.0]

    with pytest.raises(TypeError, match="Float64MultiArray: source message has no field 'layout'"):
        from_ros_message(Half(), F64)


def test_reader_refuses_changing_names_and_wrong_type(tmp_path):
    with BagWriter(tmp_path / 'bag') as bag:
        bag.add_topic('/js', JS, RELIABLE)
        bag.write('/js', 1, bm.joint_state(0.0, ['a', 'b'], [1, 2]))
        bag.write('/js', 2, bm.joint_state(0.0, ['b', 'a'], [2, 1]))
    with BagReader(tmp_path / 'bag') as r:
        with pytest.raises(BagError, match=r"message 1 names \['b', 'a'\] differ"):
            r.joint_states('/js')
        with pytest.raises(BagError, match='is sensor_msgs/msg/JointState, not std_msgs'):
            r.arrays('/js')
        with pytest.raises(BagError, match="no topic '/nope'"):
            r.arrays('/nope')
        assert r.count('/nope') == 0 and r.count('/js') == 2


def test_time_builder_carries_nanoseconds():
    t = bm.time(12.9999999999)
    assert (t.sec, t.nanosec) == (13, 0)
    t = bm.time(1.25)
    assert (t.sec, t.nanosec) == (1, 250_000_000)
