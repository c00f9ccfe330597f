"""Messages <-> numpy arrays, joint-name matching, and the motor-state estimate from spring torque.

Joint matching: a JointState is matched to the configured joints by NAME. Names that are not
configured (the other arm, head, torso) are ignored. A configured joint that is missing, or
that appears more than once, rejects the whole message (``InputError`` with ``kind``
"missing_joint" / "duplicate_joint"), as do array lengths that differ from ``len(name)``
("length") and non-finite values in the configured entries ("nonfinite"). The index
computation is cached per name list, so a robot that always sends the same list pays for it
once.

Motor state from spring torque (``motor_state_source: spring_torque``; Baxter publishes link
angle and SEA deflection torque, not the motor angle):

    th  = q + tau_s / K                       (tau_s = K (th - q), the effort of joint_states)
    th' = q' + delta_f'                       delta = tau_s / K
    delta_f' : first-order low-pass filtered derivative of delta (a "dirty derivative"),
               H(s) = s / (T s + 1), T = 1 / (2 pi f_c), discretised exactly for the measured
               sample interval dt:  a = exp(-dt / T),
               d_k = a d_{k-1} + (1 - a) (delta_k - delta_{k-1}) / dt

Only the small deflection is differentiated; the link velocity q' is taken as measured. th'
feeds the PSS divisor th_e' = th' - th_d' (eq. 16), so its noise matters. White deflection
noise sigma_delta = sigma_tau / K reaches th' with RMS

    sigma_dth = sigma_delta (1 - a) / dt sqrt(2 / (1 + a))

(f_c = 50 Hz at 2 kHz: 300 /s; a 0.1 Nm torque-sensor noise on a wrist joint, K = 250, gives
0.12 rad/s on th'), and the filter lags by atan(f / f_c) (16 degrees at the 14 Hz motor
resonance). test_nodes_conversions checks both figures. Default f_c: ``DEFAULT_CUTOFF_HZ``.

No rclpy here (only message classes), so this module is testable without a ROS graph.
"""

from __future__ import annotations

import array
import math
import struct
from typing import Sequence

import numpy as np

#: default cutoff of the spring-torque deflection-rate filter (Hz)
DEFAULT_CUTOFF_HZ = 50.0

#: sensor_msgs/JointState array fields
FIELDS = ("position", "velocity", "effort")


class InputError(ValueError):
    """A message rejected by the input guards. ``kind`` is the diagnostics counter name."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


class JointMatcher:
    """Maps a message's ``name`` list to index arrays giving the configured joints in order."""

    def __init__(self, joints: Sequence[str]):
        self.joints = tuple(joints)
        if len(set(self.joints)) != len(self.joints):
            raise ValueError(f"configured joints contain duplicates: {list(self.joints)}")
        self._wanted = set(self.joints)
        self._cache: dict[tuple[str, ...], np.ndarray] = {}

    def indices(self, names: Sequence[str]) -> np.ndarray:
        key = tuple(names)
        idx = self._cache.get(key)
        if idx is not None:
            return idx
        pos: dict[str, int] = {}
        dup = []
        for i, nm in enumerate(key):
            if nm in self._wanted:
                if nm in pos:
                    dup.append(nm)
                pos[nm] = i
        if dup:
            raise InputError("duplicate_joint", f"joint(s) {sorted(set(dup))} appear more than once in {list(key)}")
        missing = [j for j in self.joints if j not in pos]
        if missing:
            raise InputError("missing_joint", f"joint(s) {missing} missing from {list(key)}")
        idx = np.array([pos[j] for j in self.joints], dtype=np.intp)
        if len(self._cache) > 64:  # a sender that changes its list every message: do not grow
            self._cache.clear()
        self._cache[key] = idx
        return idx

    def take(self, names: Sequence[str], arrays: dict[str, Sequence[float]], fields: Sequence[str]) -> list[np.ndarray]:
        """The configured entries of each field, in configured order, validated."""
        idx = self.indices(names)
        n = len(names)
        out = []
        for f in fields:
            a = arrays[f]
            if len(a) != n:
                raise InputError("length", f"{f} has {len(a)} values for {n} names")
            v = np.asarray(a, dtype=float)[idx]
            if not np.isfinite(v).all():
                bad = [self.joints[i] for i in np.flatnonzero(~np.isfinite(v))]
                raise InputError("nonfinite", f"{f} non-finite for {bad}")
            out.append(v)
        return out


def joint_state_arrays(msg, matcher: JointMatcher, fields: Sequence[str] = FIELDS) -> list[np.ndarray]:
    """Arrays of a sensor_msgs/JointState for the configured joints (see ``JointMatcher.take``)."""
    return matcher.take(msg.name, {f: getattr(msg, f) for f in fields}, fields)


def wrench_array(msg) -> np.ndarray:
    """geometry_msgs/WrenchStamped (or Wrench) -> (6,) [force; torque]; InputError if non-finite."""
    w = getattr(msg, "wrench", msg)
    a = np.array([w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z], dtype=float)
    if not np.all(np.isfinite(a)):
        raise InputError("wrench_nonfinite", f"wrench has non-finite components {a.tolist()}")
    return a


def stamp_to_sec(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


def stamp_to_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def set_stamp_ns(stamp, ns: int) -> None:
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)


def sec_to_ns(t: float) -> int:
    """Seconds -> integer nanoseconds, rounded (so that a 5e-4 s grid maps to exact stamps)."""
    return int(round(t * 1e9))


def fill_joint_state(msg, names: Sequence[str], position=None, velocity=None, effort=None):
    """Fill a JointState. Missing arrays become zeros: never an empty float64 array (the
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
    message built once and published many times; the values are copied)."""
    msg.position = f64_array(position)
    msg.velocity = f64_array(velocity)
    msg.effort = f64_array(effort)
    return msg


def fill_float64_array(msg, data, label: str = "", stride_names: Sequence[str] | None = None):
    """Fill a std_msgs/Float64MultiArray (1-D); never empty (a single 0.0 if there is no data)."""
    d = np.asarray(data, dtype=float).reshape(-1).tolist()
    if not d:
        d = [0.0]
    msg.data = d
    if label:
        from std_msgs.msg import MultiArrayDimension

        msg.layout.dim = [MultiArrayDimension(label=label, size=len(d), stride=len(d))]
    return msg


def wrench_fill(msg, w: np.ndarray, frame_id: str = "base"):
    msg.header.frame_id = frame_id
    f, t = msg.wrench.force, msg.wrench.torque
    f.x, f.y, f.z, t.x, t.y, t.z = (float(v) for v in w[:6])
    return msg


# ------------------------------------------------------------------ raw (serialised) input
# Taking a message as rclpy's Python object costs ~50 us of the executor thread on this 2-core
# VM (the object, its Header, Time and arrays are built field by field through their Python
# setters); a raw subscription (``raw=True``) hands over the CDR bytes, read here with struct and
# np.frombuffer in a few us. Layout (plain CDR, little endian, as rmw_fastrtps writes ROS 2
# messages): a 4-byte encapsulation header, then the fields, each aligned to its size relative
# to the end of that header; a string is a uint32 length (with the NUL) and its bytes; a
# sequence a uint32 count and its elements (no alignment padding when it is empty). Anything
# else (another encoding, a size that does not add up) is left to rclpy's deserializer, so the
# result is always the message the sender published.

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_CDR_LE = (b"\x00\x01", b"\x00\x03")  # CDR_LE, PL_CDR_LE (a plain payload either way here)


class _Stamp:
    __slots__ = ("sec", "nanosec")


class _Header:
    __slots__ = ("stamp", "frame_id")


class _Vec3:
    __slots__ = ("x", "y", "z")


class RawJointState:
    """The fields of a sensor_msgs/JointState read from its CDR bytes (position, velocity and
    effort as read-only float64 arrays over the bytes; ``name`` a tuple)."""

    __slots__ = ("header", "name", "position", "velocity", "effort")


class RawWrenchStamped:
    """geometry_msgs/WrenchStamped read from its CDR bytes (``wrench.force/torque.x/y/z``)."""

    __slots__ = ("header", "wrench")


class _Wrench:
    __slots__ = ("force", "torque")


def _header(b, data) -> tuple[_Header, int]:
    h, st = _Header(), _Stamp()
    st.sec, st.nanosec = _STAMP.unpack_from(b, 0)
    (n,) = _U32.unpack_from(b, 8)
    h.stamp = st
    h.frame_id = bytes(b[12:12 + max(n - 1, 0)]).decode("utf-8", "replace")
    return h, 12 + n


class RawReader:
    """Reads JointState / WrenchStamped CDR bytes; falls back to rclpy's deserializer for
    anything it does not recognise. The name list of a JointState is decoded once per distinct
    byte pattern (a robot sends the same names every time)."""

    def __init__(self):
        self._names: dict[bytes, tuple[str, ...]] = {}
        self.fallbacks = 0

    def _fallback(self, data, type_name: str):
        from rclpy.serialization import deserialize_message

        from umvic_ros.nodes.topics import msg_class

        self.fallbacks += 1
        return deserialize_message(data, msg_class(type_name))

    def joint_state(self, data: bytes):
        try:
            if data[:2] not in _CDR_LE:
                raise ValueError("encoding")
            b = memoryview(data)[4:]
            size = len(b)
            h, o = _header(b, data)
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
            return self._fallback(data, "sensor_msgs/msg/JointState")
        m = RawJointState()
        m.header, m.name = h, names
        m.position, m.velocity, m.effort = arrays
        return m

    def wrench_stamped(self, data: bytes):
        try:
            if data[:2] not in _CDR_LE:
                raise ValueError("encoding")
            b = memoryview(data)[4:]
            h, o = _header(b, data)
            o = (o + 7) & ~7
            if o + 48 > len(b):
                raise ValueError("wrench")
            v = struct.unpack_from("<6d", b, o)
        except (ValueError, struct.error):
            return self._fallback(data, "geometry_msgs/msg/WrenchStamped")
        m, w = RawWrenchStamped(), _Wrench()
        w.force, w.torque = _Vec3(), _Vec3()
        w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z = v
        m.header, m.wrench = h, w
        return m


_EMPTY = np.zeros(0)
_EMPTY.flags.writeable = False


class SpringTorqueMotorEstimate:
    """th, th' from link q, q' and spring torque tau_s = K (th - q) (see the module docstring)."""

    def __init__(self, K: np.ndarray, cutoff_hz: float = DEFAULT_CUTOFF_HZ):
        K = np.asarray(K, dtype=float)
        if not (np.all(np.isfinite(K)) and np.all(K > 0)):
            raise ValueError(f"K must be finite and > 0, got {K.tolist()}")
        if not (math.isfinite(cutoff_hz) and cutoff_hz > 0):
            raise ValueError(f"spring-torque filter cutoff {cutoff_hz} Hz must be > 0")
        self.K = K
        self.T = 1.0 / (2.0 * math.pi * cutoff_hz)
        self.cutoff_hz = cutoff_hz
        self.reset()

    def noise_gain(self, dt: float) -> float:
        """RMS of th' per unit RMS of white deflection noise at sample interval dt."""
        a = math.exp(-dt / self.T)
        return (1.0 - a) / dt * math.sqrt(2.0 / (1.0 + a))

    def reset(self) -> None:
        self._t: float | None = None
        self._delta: np.ndarray | None = None
        self._ddelta = np.zeros_like(self.K)

    def update(self, t: float, q: np.ndarray, dq: np.ndarray, tau_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        delta = tau_s / self.K
        if self._t is None or t <= self._t:
            # first sample (or repeated stamp): no derivative information; the deflection rate
            # is assumed zero at start (the node starts from rest) / kept at its last value
            if self._t is None:
                self._ddelta[:] = 0.0
        else:
            dt = t - self._t
            a = math.exp(-dt / self.T)
            self._ddelta = a * self._ddelta + (1.0 - a) * (delta - self._delta) / dt
        self._t = t
        self._delta = delta
        return q + delta, dq + self._ddelta


class JointTrajectoryReference:
    """A trajectory_msgs/JointTrajectory as a reference (``sample(t) -> Reference``, model order).

    Between points: quintic polynomials matching position, velocity and acceleration at both
    ends (missing velocities/accelerations are zero), so q_d is C2 and d3q, d4q exist within a
    segment. Before the first point the reference moves from ``start`` (the reference in use
    when the message was accepted, at ``t_start``) to the first point; after the last point it
    holds. Point times: ``t0 + time_from_start``, with t0 = the header stamp (node time) or, for
    a zero stamp, the time of acceptance. Validation (``InputError``): joint names (matched like
    joint_states), array lengths, finite values, strictly increasing times, positions inside
    [q_min, q_max] and |velocity| <= dq_max, at the points AND along the interpolated path
    (quintic overshoot, a move too fast for the time given).
    """

    def __init__(self, msg, matcher: JointMatcher, t0: float, start, q_min, q_max, dq_max):
        names = list(msg.joint_names)
        if not msg.points:
            raise InputError("reference_empty", "JointTrajectory without points")
        n = len(matcher.joints)
        idx = matcher.indices(names)
        ts, P, V, A = [], [], [], []
        for k, pt in enumerate(msg.points):
            pos = np.asarray(pt.positions, dtype=float)
            if pos.size != len(names):
                raise InputError("reference_length", f"point {k}: {pos.size} positions for {len(names)} names")
            arr = []
            for f in ("velocities", "accelerations"):
                a = np.asarray(getattr(pt, f), dtype=float)
                if a.size == 0:
                    a = np.zeros(len(names))
                elif a.size != len(names):
                    raise InputError("reference_length", f"point {k}: {a.size} {f} for {len(names)} names")
                arr.append(a[idx])
            p = pos[idx]
            for nm, a in (("positions", p), ("velocities", arr[0]), ("accelerations", arr[1])):
                if not np.all(np.isfinite(a)):
                    raise InputError("reference_nonfinite", f"point {k}: non-finite {nm}")
            bad = np.flatnonzero((p < q_min) | (p > q_max))
            if bad.size:
                raise InputError("reference_out_of_limits",
                                 f"point {k}: positions of {[matcher.joints[i] for i in bad]} outside the joint limits")
            bad = np.flatnonzero(np.abs(arr[0]) > dq_max)
            if bad.size:
                raise InputError("reference_out_of_limits",
                                 f"point {k}: velocities of {[matcher.joints[i] for i in bad]} above the limits")
            tk = t0 + pt.time_from_start.sec + 1e-9 * pt.time_from_start.nanosec
            if ts and tk <= ts[-1]:
                raise InputError("reference_time", f"point {k}: time_from_start not increasing")
            ts.append(tk)
            P.append(p)
            V.append(arr[0])
            A.append(arr[1])
        t_start = min(t0, ts[0])
        if ts[0] > t_start:
            ts.insert(0, t_start)
            P.insert(0, np.asarray(start.q, dtype=float).copy())
            V.insert(0, np.asarray(start.dq, dtype=float).copy())
            A.insert(0, np.asarray(start.ddq, dtype=float).copy())
        self.t = np.array(ts)
        self.P, self.V, self.A = np.array(P), np.array(V), np.array(A)
        self.n = n
        self._coef = [self._quintic(k) for k in range(len(ts) - 1)]
        self._check_path(matcher.joints, np.asarray(q_min, float), np.asarray(q_max, float), np.asarray(dq_max, float))

    def _check_path(self, joints, q_min, q_max, dq_max) -> None:
        """Between the points too (the quintics may overshoot): q_d inside [q_min, q_max] and
        |q_d'| <= dq_max over every segment, at the roots of q_d' and q_d'' (issue 7)."""
        for k, c in enumerate(self._coef):
            T = self.t[k + 1] - self.t[k]
            for i in range(self.n):
                ci = c[:, i]  # q(s) = sum ci[m] s^m
                dq = np.array([m * ci[m] for m in range(1, 6)])          # degree 4
                ddq = np.array([m * dq[m] for m in range(1, 5)])        # degree 3
                s = [0.0, T]
                for poly in (dq, ddq):
                    if np.any(poly[1:] != 0.0):
                        r = np.roots(np.trim_zeros(poly[::-1], "f"))
                        s += [float(x.real) for x in r if abs(x.imag) < 1e-9 and 0.0 < x.real < T]
                s = np.array(s)
                q = np.polyval(ci[::-1], s)
                v = np.polyval(dq[::-1], s)
                if q.min() < q_min[i] - 1e-9 or q.max() > q_max[i] + 1e-9:
                    raise InputError("reference_out_of_limits",
                                     f"segment {k}: q_d of {joints[i]} spans [{q.min():.4f}, {q.max():.4f}] rad between "
                                     f"the points, outside the joint limits [{q_min[i]:.4f}, {q_max[i]:.4f}]")
                if np.abs(v).max() > dq_max[i] + 1e-9:
                    raise InputError("reference_out_of_limits",
                                     f"segment {k}: q_d' of {joints[i]} reaches {np.abs(v).max():.3f} rad/s between the "
                                     f"points, above the velocity limit {dq_max[i]:.3f}")

    def _quintic(self, k):
        T = self.t[k + 1] - self.t[k]
        p0, v0, a0 = self.P[k], self.V[k], self.A[k]
        p1, v1, a1 = self.P[k + 1], self.V[k + 1], self.A[k + 1]
        c0, c1, c2 = p0, v0, 0.5 * a0
        h = p1 - p0 - v0 * T - 0.5 * a0 * T * T
        dv = v1 - v0 - a0 * T
        da = a1 - a0
        c3 = (10 * h - 4 * dv * T + 0.5 * da * T * T) / T**3
        c4 = (-15 * h + 7 * dv * T - da * T * T) / T**4
        c5 = (6 * h - 3 * dv * T + 0.5 * da * T * T) / T**5
        return np.array([c0, c1, c2, c3, c4, c5])

    def sample(self, t: float):
        from umvic_ros.control.interface import Reference

        z = np.zeros(self.n)
        if len(self.t) == 1 or t >= self.t[-1] or t < self.t[0]:  # before the start: the start pose
            return Reference(self.P[-1].copy(), z, z.copy(), z.copy(), z.copy()) if t >= self.t[-1] else \
                Reference(self.P[0].copy(), z, z.copy(), z.copy(), z.copy())
        k = max(int(np.searchsorted(self.t, t, side="right")) - 1, 0)
        c = self._coef[k]
        s = t - self.t[k]
        q = c[0] + s * (c[1] + s * (c[2] + s * (c[3] + s * (c[4] + s * c[5]))))
        dq = c[1] + s * (2 * c[2] + s * (3 * c[3] + s * (4 * c[4] + s * 5 * c[5])))
        ddq = 2 * c[2] + s * (6 * c[3] + s * (12 * c[4] + s * 20 * c[5]))
        d3q = 6 * c[3] + s * (24 * c[4] + s * 60 * c[5])
        d4q = 24 * c[4] + s * 120 * c[5]
        return Reference(q, dq, ddq, d3q, d4q)
