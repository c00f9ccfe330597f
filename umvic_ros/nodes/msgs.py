"""ROS messages <-> the runtime's samples, stamps, refilled output messages, raw CDR input.

Inputs: ``joint_sample(msg)``, ``wrench_sample(msg)``, ``reference_sample(msg)`` turn
sensor_msgs/JointState, geometry_msgs/WrenchStamped and trajectory_msgs/JointTrajectory into
``runtime.inputs`` / ``runtime.reference`` samples. ``RawReader`` reads JointState and
WrenchStamped straight from their CDR bytes (a raw subscription) into the same samples.

Outputs: messages are built once and refilled (``set_joint_arrays``, ``set_stamp_ns``); float
arrays are never left empty (rclpy's serialisation of an empty float64 sequence carries padding
that the rosbags reader rejects). Per-step publications of a fixed layout go out as CDR bytes
refilled in place (``CdrJointState``, ``CdrWrenchStamped``, ``CdrFloat64Array``, ``CdrClock``;
``Publisher.publish(bytes)``): no message setters, no conversion, no serialisation per message.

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
from umvic_ros.runtime.topics import CONTROL_DEPTH, REALTIME, ROS2_CONTROL, TopicSpec, qos_fields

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
    """The rclpy QoSProfile (KEEP_LAST) of ``spec`` in ``mode`` (``lockstep`` | ``realtime`` |
    ``ros2_control``, the values of ``topics.qos_fields``); ``control``: a control-path
    subscription, whose depth is ``CONTROL_DEPTH`` for a per-step stream outside lockstep (the
    newest sample only). A new profile object each call (rclpy's QoS overrides modify it).

    Raises:
        ValueError: an unknown mode.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    f = qos_fields(spec, mode)
    depth = CONTROL_DEPTH if (control and mode in (REALTIME, ROS2_CONTROL) and spec.stream) else f["depth"]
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
    distinct byte pattern (a robot sends the same names every time; at most 65 cached), and the
    layout of the last one is kept: a message of the same length whose bytes before the stamp
    and from the frame_id to the position count are the same, with the same velocity and effort
    counts, has its arrays where that one had them (one slice comparison instead of the walk)."""

    def __init__(self):
        """An empty name cache."""
        self._names: dict[bytes, tuple[str, ...]] = {}
        self._layout = None  # (size, sig_end, signature, names, ((offset, count) x 3), (count field, bytes) x 2)
        self.fallbacks = 0

    def _fallback(self, data, type_name: str):
        from rclpy.serialization import deserialize_message

        self.fallbacks += 1
        return deserialize_message(data, msg_class(type_name))

    def joint_state(self, data: bytes) -> JointSample:
        """A sensor_msgs/JointState's CDR bytes (with the encapsulation header) as a
        ``JointSample``; the arrays are read-only float64 views into ``data`` (an empty one is
        a shared read-only empty array)."""
        L = self._layout
        if L is not None and len(data) == L[0] and data[12:L[1]] == L[2] and data[:4] == L[6]:
            (a, ab), (c, cb) = L[5]
            if data[a:a + 4] == ab and data[c:c + 4] == cb:
                sec, nanosec = _STAMP.unpack_from(data, 4)
                arrays = [np.frombuffer(data, dtype="<f8", count=k, offset=o) if k else _EMPTY for o, k in L[4]]
                return JointSample(sec * 1_000_000_000 + nanosec, L[3], arrays[0], arrays[1], arrays[2])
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
            arrays, where, counts = [], [], []
            for _ in range(3):
                o = (o + 3) & ~3
                (n,) = _U32.unpack_from(b, o)
                counts.append(4 + o)  # in data: after the encapsulation header
                o += 4
                if n:
                    o = (o + 7) & ~7
                    if o + 8 * n > size:
                        raise ValueError("array")
                    arrays.append(np.frombuffer(data, dtype="<f8", count=n, offset=4 + o))
                    o += 8 * n
                else:
                    arrays.append(_EMPTY)
                where.append((4 + o - 8 * n, n))
        except (ValueError, struct.error, UnicodeDecodeError):
            return joint_sample(self._fallback(data, "sensor_msgs/msg/JointState"))
        if o == size:  # exactly this message: keep its layout
            end = counts[0] + 4
            self._layout = (len(data), end, bytes(data[12:end]), names, tuple(where),
                            tuple((c, bytes(data[c:c + 4])) for c in counts[1:]), bytes(data[:4]))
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


# ------------------------------------------------------------------ raw (serialised) output
# A template is rclpy's own serialisation of a message filled with marker values; the markers
# locate the stamp and the float64 fields once, numpy views into the bytes refill them per
# message. So rclpy reads the bytes back as the message with the same content, float64 values bit
# for bit, and they are as long as serialize_message's (only alignment padding, which Fast-CDR
# leaves uninitialised, can differ; test/test_bench_loop.py). A layout the markers cannot be
# found in (another encoding) raises ValueError: the caller publishes messages then.

_MARKS = (1.0625, 2.0625, 3.0625)
_MARK_SEC, _MARK_NSEC = 0x5A5A5A5A, 0x3C3C3C3C


class _Template:
    """CDR bytes of ``msg`` (a message filled with markers) with a view on its header stamp."""

    def __init__(self, msg, stamp):
        from rclpy.serialization import serialize_message

        stamp.sec, stamp.nanosec = _MARK_SEC, _MARK_NSEC
        self._b = b = bytearray(serialize_message(msg))
        if bytes(b[:2]) not in _CDR_LE or b[4:12] != _STAMP.pack(_MARK_SEC, _MARK_NSEC):
            raise ValueError(f"{type(msg).__name__}: not a plain little-endian CDR layout with the stamp first")
        self._stamp = np.frombuffer(b, dtype="<u4", count=2, offset=4)

    def _view(self, values: np.ndarray) -> np.ndarray:
        o = self._b.find(values.astype("<f8").tobytes())
        if o < 0:
            raise ValueError("template: marker values not found")
        return np.frombuffer(self._b, dtype="<f8", count=values.size, offset=o)

    def _set_stamp(self, ns: int) -> None:
        self._stamp[:] = divmod(int(ns), 1_000_000_000)


class CdrJointState(_Template):
    """A sensor_msgs/JointState with fixed ``names`` as CDR bytes: ``fill(stamp_ns, p, v, e)``."""

    def __init__(self, msg_class, names: Sequence[str]):
        """Args: msg_class: the JointState class; names: the joint names (not empty). Raises
        ValueError when the layout is not plain CDR."""
        n = len(names)
        if not n:
            raise ValueError("CdrJointState: no joints")
        marks = [np.full(n, m) for m in _MARKS]
        msg = fill_joint_state(msg_class(), names, *marks)
        super().__init__(msg, msg.header.stamp)
        self._p, self._v, self._e = (self._view(m) for m in marks)

    def fill(self, stamp_ns: int, position, velocity, effort) -> bytes:
        """The message with this stamp (ns) and arrays (len(names) values each), as bytes."""
        self._set_stamp(stamp_ns)
        self._p[:] = position
        self._v[:] = velocity
        self._e[:] = effort
        return bytes(self._b)


class CdrWrenchStamped(_Template):
    """A geometry_msgs/WrenchStamped in ``frame_id`` as CDR bytes: ``fill(stamp_ns, w)``."""

    def __init__(self, msg_class, frame_id: str = "base"):
        """Args: msg_class: the WrenchStamped class; frame_id. Raises ValueError when the layout
        is not plain CDR."""
        marks = np.array(_MARKS + (4.0625, 5.0625, 6.0625))
        msg = wrench_fill(msg_class(), marks, frame_id)
        super().__init__(msg, msg.header.stamp)
        self._w = self._view(marks)

    def fill(self, stamp_ns: int, w) -> bytes:
        """The message with this stamp (ns) and ``w`` (6,) [force; torque], as bytes."""
        self._set_stamp(stamp_ns)
        self._w[:] = w[:6]
        return bytes(self._b)


class CdrFloat64Array(_Template):
    """A std_msgs/Float64MultiArray of ``size`` values (one layout dimension ``label``, as
    ``fill_float64_array`` writes it) as CDR bytes: ``data`` is the writable view of its values,
    ``bytes()`` the message."""

    def __init__(self, msg_class, size: int, label: str = ""):
        """Args: msg_class: the Float64MultiArray class; size (>= 1); label (none: no layout
        dimension). Raises ValueError when the layout is not plain CDR."""
        from rclpy.serialization import serialize_message

        marks = np.full(int(size), _MARKS[0])
        msg = fill_float64_array(msg_class(), marks, label=label)
        self._b = bytearray(serialize_message(msg))
        if bytes(self._b[:2]) not in _CDR_LE or size < 1 or not self._b.endswith(marks.tobytes()):
            raise ValueError("Float64MultiArray template: not a plain little-endian CDR layout")
        self.data = np.frombuffer(self._b, dtype="<f8", count=marks.size, offset=len(self._b) - 8 * marks.size)

    def fill(self, data) -> bytes:
        """The message with these values (``size`` of them), as bytes."""
        self.data[:] = data
        return bytes(self._b)

    def bytes(self) -> bytes:
        """The message as it is now (after writing into ``data``)."""
        return bytes(self._b)


class CdrClock(_Template):
    """A rosgraph_msgs/Clock as CDR bytes: ``fill(ns)``."""

    def __init__(self, msg_class):
        """Args: msg_class: the Clock class. Raises ValueError when the layout is not plain CDR."""
        msg = msg_class()
        super().__init__(msg, msg.clock)

    def fill(self, ns: int) -> bytes:
        """The clock at ``ns``, as bytes."""
        self._set_stamp(ns)
        return bytes(self._b)
