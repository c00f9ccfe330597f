"""ROS messages <-> the runtime's samples, stamps, refilled output messages, raw CDR input.

Inputs: ``joint_sample(msg)``, ``wrench_sample(msg)``, ``reference_sample(msg)`` turn
sensor_msgs/JointState, geometry_msgs/WrenchStamped and trajectory_msgs/JointTrajectory into
``runtime.inputs`` / ``runtime.reference`` samples. ``RawReader`` reads JointState and
WrenchStamped straight from their CDR bytes (a raw subscription) into the same samples.

Outputs: messages are built once and refilled (``set_joint_arrays``, ``set_stamp_ns``); float
arrays are never left empty (rclpy's serialisation of an empty float64 sequence carries padding
that the rosbags reader rejects).

Also ``msg_class`` (the Python message class of a topic) and ``qos_profile`` (the rclpy QoS of a
``runtime.topics.TopicSpec`` in a mode).
"""

from __future__ import annotations

import array
import importlib
import struct
from typing import Sequence

import numpy as np

from umvic_ros.runtime.inputs import JointSample, WrenchSample
from umvic_ros.runtime.reference import ReferencePoint, ReferenceSample
from umvic_ros.runtime.topics import CONTROL_DEPTH, REALTIME, TopicSpec, qos_fields

def stamp_to_ns(stamp) -> int:
    """builtin_interfaces/Time -> integer ns (sec * 1e9 + nanosec)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def set_stamp_ns(stamp, ns: int) -> None:
    """Write integer ns into a builtin_interfaces/Time in place (sec, nanosec; ns >= 0)."""
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)


def joint_sample(msg) -> JointSample:
    """sensor_msgs/JointState -> ``JointSample`` (stamp in ns; names and the position,
    velocity, effort sequences as the message has them, in the message's joint order)."""
    return JointSample(stamp_to_ns(msg.header.stamp), msg.name, msg.position, msg.velocity, msg.effort)


def wrench_sample(msg) -> WrenchSample:
    """geometry_msgs/WrenchStamped -> ``WrenchSample``: stamp in ns, (6,) [force (N); torque
    (Nm)] in the message's frame."""
    f, t = msg.wrench.force, msg.wrench.torque
    return WrenchSample(stamp_to_ns(msg.header.stamp), np.array([f.x, f.y, f.z, t.x, t.y, t.z], dtype=float))


def reference_sample(msg) -> ReferenceSample:
    """trajectory_msgs/JointTrajectory -> ``ReferenceSample``: stamp in ns, the joint names,
    one ``ReferencePoint`` per point (positions rad, velocities, accelerations as given;
    ``time_from_start`` in s)."""
    pts = [ReferencePoint(pt.positions, pt.velocities, pt.accelerations,
                          pt.time_from_start.sec + 1e-9 * pt.time_from_start.nanosec) for pt in msg.points]
    return ReferenceSample(stamp_to_ns(msg.header.stamp), list(msg.joint_names), pts)


def msg_class(spec_or_type: TopicSpec | str):
    """The Python message class of a ``TopicSpec`` or a type name ``pkg/msg/Name``, e.g.
    ``sensor_msgs/msg/JointState`` -> sensor_msgs.msg.JointState (imported on demand).

    Raises:
        ValueError: a type name without exactly two '/'; ImportError / AttributeError: no
        such package or message.
    """
    type_name = spec_or_type.type_name if isinstance(spec_or_type, TopicSpec) else spec_or_type
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def qos_profile(spec: TopicSpec, mode: str, control: bool = False):
    """The rclpy QoSProfile (KEEP_LAST) of ``spec`` in ``mode`` (``lockstep`` | ``realtime``,
    the values of ``topics.qos_fields``); ``control``: a control-path subscription, whose depth
    is ``CONTROL_DEPTH`` for a per-step stream in realtime (the newest sample only).

    Raises:
        ValueError: an unknown mode.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    f = qos_fields(spec, mode)
    depth = CONTROL_DEPTH if (control and mode == REALTIME and spec.stream) else f["depth"]
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if f["reliability"] == "reliable" else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if f["durability"] == "transient_local" else DurabilityPolicy.VOLATILE,
    )


def fill_joint_state(msg, names: Sequence[str], position=None, velocity=None, effort=None):
    """Fill a JointState's name, position, velocity, effort (copied, in the order of
    ``names``); returns ``msg``. Missing arrays become zeros: never an empty float64 array (the
    rosbags reader rejects rclpy's serialisation of empty float64 sequences)."""
    n = len(names)
    msg.name = list(names)
    z = None
    for f, v in (("position", position), ("velocity", velocity), ("effort", effort)):
        if v is None:
            if z is None:
                z = [0.0] * n
            setattr(msg, f, z)
        else:
            setattr(msg, f, np.asarray(v, dtype=float).tolist())
    return msg


def f64_array(v) -> array.array:
    """``v`` as array.array('d'), the type rclpy keeps a float64[] field in (its setter takes
    one as is; a list or ndarray is converted element by element)."""
    return array.array("d", np.ascontiguousarray(v, dtype=float).tobytes())


def set_joint_arrays(msg, position, velocity, effort):
    """Refill position, velocity, effort of a JointState whose ``name`` is already set (a
    message built once and published many times; the values are copied, each array as long as
    ``name``); returns ``msg``."""
    msg.position = f64_array(position)
    msg.velocity = f64_array(velocity)
    msg.effort = f64_array(effort)
    return msg


def fill_float64_array(msg, data, label: str = "", stride_names: Sequence[str] | None = None):
    """Fill a std_msgs/Float64MultiArray with ``data`` flattened to 1-D; never empty (a single
    0.0 if there is no data). ``label``: one layout dimension of that label and size (none
    without). ``stride_names`` is not used. Returns ``msg``."""
    d = np.asarray(data, dtype=float).reshape(-1).tolist()
    if not d:
        d = [0.0]
    msg.data = d
    if label:
        from std_msgs.msg import MultiArrayDimension

        msg.layout.dim = [MultiArrayDimension(label=label, size=len(d), stride=len(d))]
    return msg


def wrench_fill(msg, w: np.ndarray, frame_id: str = "base"):
    """Fill a WrenchStamped from ``w`` (6,) [force (N); torque (Nm)] and its frame_id (the
    stamp is left as it is); returns ``msg``."""
    msg.header.frame_id = frame_id
    f, t = msg.wrench.force, msg.wrench.torque
    f.x, f.y, f.z, t.x, t.y, t.z = (float(v) for v in w[:6])
    return msg


# ------------------------------------------------------------------ raw (serialised) input
# A raw subscription (``raw=True``) hands over the CDR bytes instead of an rclpy message object;
# they are read here with struct and np.frombuffer (why: docs/decisions/raw-inputs.md). Layout
# (plain CDR, little endian, as rmw_fastrtps writes ROS 2 messages): a 4-byte encapsulation
# header, then the fields, each aligned to its size relative to the end of that header; a
# string is a uint32 length (with the NUL) and its bytes; a sequence a uint32 count and its
# elements (no alignment padding when it is empty). Anything else (another encoding, a size
# that does not add up) is left to rclpy's deserializer, so the result is always the message
# the sender published.

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_CDR_LE = (b"\x00\x01", b"\x00\x03")  # CDR_LE, PL_CDR_LE (a plain payload either way here)


def _stamp_ns(b) -> tuple[int, int]:
    """(stamp ns, offset after the header) of CDR bytes ``b`` (after the encapsulation)."""
    sec, nanosec = _STAMP.unpack_from(b, 0)
    (n,) = _U32.unpack_from(b, 8)
    return sec * 1_000_000_000 + nanosec, 12 + n


class RawReader:
    """Reads JointState / WrenchStamped CDR bytes into the samples ``joint_sample`` /
    ``wrench_sample`` give; falls back to rclpy's deserializer for anything it does not
    recognise (counted in ``fallbacks``). The name list of a JointState is decoded once per
    distinct byte pattern (a robot sends the same names every time; at most 65 cached)."""

    def __init__(self):
        """An empty name cache."""
        self._names: dict[bytes, tuple[str, ...]] = {}
        self.fallbacks = 0

    def _fallback(self, data, type_name: str):
        from rclpy.serialization import deserialize_message

        self.fallbacks += 1
        return deserialize_message(data, msg_class(type_name))

    def joint_state(self, data: bytes) -> JointSample:
        """A sensor_msgs/JointState's CDR bytes (with the encapsulation header) as a
        ``JointSample``; the arrays are read-only float64 views into ``data`` (an empty one is
        a shared read-only empty array)."""
        try:
            if data[:2] not in _CDR_LE:
                raise ValueError("encoding")
            b = memoryview(data)[4:]
            size = len(b)
            stamp, o = _stamp_ns(b)
            o = (o + 3) & ~3
            (count,) = _U32.unpack_from(b, o)
            start = o
            o += 4
            spans = []
            for _ in range(count):
                o = (o + 3) & ~3
                (n,) = _U32.unpack_from(b, o)
                spans.append((o + 4, o + 3 + n))
                o += 4 + n
            if o > size:
                raise ValueError("names")
            key = bytes(b[start:o])
            names = self._names.get(key)
            if names is None:
                names = tuple(bytes(b[a:e]).decode("utf-8") for a, e in spans)
                if len(self._names) > 64:
                    self._names.clear()
                self._names[key] = names
            arrays = []
            for _ in range(3):
                o = (o + 3) & ~3
                (n,) = _U32.unpack_from(b, o)
                o += 4
                if n:
                    o = (o + 7) & ~7
                    if o + 8 * n > size:
                        raise ValueError("array")
                    arrays.append(np.frombuffer(data, dtype="<f8", count=n, offset=4 + o))
                    o += 8 * n
                else:
                    arrays.append(_EMPTY)
        except (ValueError, struct.error, UnicodeDecodeError):
            return joint_sample(self._fallback(data, "sensor_msgs/msg/JointState"))
        return JointSample(stamp, names, arrays[0], arrays[1], arrays[2])

    def wrench_stamped(self, data: bytes) -> WrenchSample:
        """A geometry_msgs/WrenchStamped's CDR bytes (with the encapsulation header) as a
        ``WrenchSample`` ((6,) force, torque)."""
        try:
            if data[:2] not in _CDR_LE:
                raise ValueError("encoding")
            b = memoryview(data)[4:]
            stamp, o = _stamp_ns(b)
            o = (o + 7) & ~7
            if o + 48 > len(b):
                raise ValueError("wrench")
            v = struct.unpack_from("<6d", b, o)
        except (ValueError, struct.error):
            return wrench_sample(self._fallback(data, "geometry_msgs/msg/WrenchStamped"))
        return WrenchSample(stamp, np.array(v))


_EMPTY = np.zeros(0)
_EMPTY.flags.writeable = False
