"""The control loop's inputs: samples, joint matching, guards, sync, motor state from spring torque.

Samples are plain objects (``nodes/msgs.py`` makes them from ROS messages, the in-process harness
from the simulator): a ``JointSample`` is one sensor_msgs/JointState (names and position,
velocity, effort arrays), a ``WrenchSample`` one geometry_msgs/WrenchStamped. Stamps are integer
nanoseconds.

Joint matching: a sample is matched to the configured joints by NAME. Names that are not
configured (the other arm, head, torso) are ignored. A configured joint that is missing or
appears more than once rejects the whole sample (``InputError`` with ``kind`` "missing_joint" /
"duplicate_joint"), as do array lengths that differ from ``len(name)`` ("length") and
non-finite values in the configured entries ("nonfinite").

Motor state from spring torque (``motor_state_source: spring_torque``; Baxter publishes link
angle and SEA deflection torque, not the motor angle):

    th  = q + tau_s / K                       (tau_s = K (th - q), the effort of joint_states)
    th' = q' + delta_f'                       delta = tau_s / K
    delta_f' : first-order low-pass filtered derivative of delta, H(s) = s / (T s + 1),
               T = 1 / (2 pi f_c), discretised exactly for the measured interval dt:
               a = exp(-dt / T), d_k = a d_{k-1} + (1 - a) (delta_k - delta_{k-1}) / dt

White deflection noise sigma_delta = sigma_tau / K reaches th' with RMS
sigma_delta (1 - a) / dt sqrt(2 / (1 + a)) (``noise_gain``), and the filter lags by atan(f / f_c).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Sequence

import numpy as np


class InputError(ValueError):
    """A sample rejected by the input guards. ``kind`` is the diagnostics counter name."""

    def __init__(self, kind: str, message: str):
        """Args: kind: counter name (e.g. "missing_joint"); message: the reason."""
        super().__init__(message)
        self.kind = kind


@dataclass(slots=True)
class JointSample:
    """One joint-state sample: stamp (ns), joint names, and position, velocity, effort arrays
    (rad, rad/s, Nm; joint_states: q, q', K (th - q); motor_states: th, th', tau_m)."""

    stamp_ns: int
    name: Sequence[str]
    position: Sequence[float]
    velocity: Sequence[float]
    effort: Sequence[float]


@dataclass(slots=True)
class WrenchSample:
    """One hand wrench sample: stamp (ns) and (6,) [force (N); torque (Nm)] in base axes."""

    stamp_ns: int
    wrench: np.ndarray


def sec_to_ns(t: float) -> int:
    """Seconds -> integer nanoseconds, rounded (so that a 5e-4 s grid maps to exact stamps)."""
    return int(round(t * 1e9))


class JointMatcher:
    """Maps a sample's ``name`` list to index arrays giving the configured joints in order
    (cached per name list)."""

    def __init__(self, joints: Sequence[str]):
        """Args: joints: the configured joint names (distinct)."""
        self.joints = tuple(joints)
        if len(set(self.joints)) != len(self.joints):
            raise ValueError(f"configured joints contain duplicates: {list(self.joints)}")
        self._wanted = set(self.joints)
        self._cache: dict[tuple[str, ...], np.ndarray] = {}
        self._last: tuple | None = None  # (names object, idx, identity) of the last take

    def indices(self, names: Sequence[str]) -> np.ndarray:
        """Index of each configured joint in ``names``; raises InputError (missing/duplicate)."""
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

    def take(self, names: Sequence[str], arrays: Sequence[Sequence[float]], fields: Sequence[str]) -> list[np.ndarray]:
        """The configured entries of each array (named ``fields`` in messages), in configured
        order, validated (length, finite); raises InputError. The arrays returned are rows of
        one fresh (len(fields), n) block.

        Per sample the common case costs one block copy and one sum: the names object of the
        last sample (a reader that keeps its layout hands the same tuple) skips the lookup, names
        in configured order skip the fancy index, and a finite sum of the block proves every
        entry finite (a non-finite or overflowing sum takes the per-field checks below, which
        raise what they always raised)."""
        last = self._last
        if last is not None and last[0] is names:
            idx, ident = last[1], last[2]
        else:
            idx = self.indices(names)
            ident = len(names) == len(self.joints) and bool(np.array_equal(idx, np.arange(len(idx))))
            self._last = (names, idx, ident) if isinstance(names, tuple) else None
        n = len(names)
        for a in arrays:
            if len(a) != n:
                return self._take_checked(idx, n, arrays, fields)
        block = np.array(arrays, dtype=float) if ident else np.array(arrays, dtype=float)[:, idx]
        if math.isfinite(sum(block.ravel().tolist())):
            return list(block)
        return self._take_checked(idx, n, arrays, fields)

    def _take_checked(self, idx: np.ndarray, n: int, arrays, fields) -> list[np.ndarray]:
        out = []
        for f, a in zip(fields, arrays):
            if len(a) != n:
                raise InputError("length", f"{f} has {len(a)} values for {n} names")
            v = np.asarray(a, dtype=float)[idx]
            if not np.isfinite(v).all():
                bad = [self.joints[i] for i in np.flatnonzero(~np.isfinite(v))]
                raise InputError("nonfinite", f"{f} non-finite for {bad}")
            out.append(v)
        return out


class SpringTorqueMotorEstimate:
    """th, th' from link q, q' and spring torque tau_s = K (th - q) (see the module docstring)."""

    def __init__(self, K: np.ndarray, cutoff_hz: float):
        """Args: K: (n,) spring stiffness, Nm/rad (> 0); cutoff_hz: f_c of the deflection-rate filter."""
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
        """Forget the filter state (the next sample starts it with a zero deflection rate)."""
        self._t: float | None = None
        self._delta: np.ndarray | None = None
        self._ddelta = np.zeros_like(self.K)

    def update(self, t: float, q: np.ndarray, dq: np.ndarray, tau_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(th, th') (rad, rad/s; fresh arrays) at time t (s) from q, q' and tau_s (Nm), (n,)
        each. A repeated or earlier stamp keeps the last deflection rate."""
        delta = tau_s / self.K
        if self._t is None or t <= self._t:
            # first sample (or repeated stamp): no derivative information; the deflection rate
            # is assumed zero at start (the node starts from rest) / kept at its last value
            if self._t is None:
                self._ddelta[:] = 0.0
        else:
            dt = t - self._t
            a = math.exp(-dt / self.T)
            # a d + ((1 - a) (delta - delta_prev)) / dt, in place: the same operations, the same bits
            tmp = np.subtract(delta, self._delta, out=self._delta)  # the previous delta is not needed after
            tmp *= 1.0 - a
            tmp /= dt
            dd = self._ddelta
            dd *= a
            dd += tmp
        self._t = t
        self._delta = delta
        return q + delta, dq + self._ddelta


@dataclass
class Bounds:
    """The guards' limits, per joint in model order: q within [q_lo, q_hi], |q'| <= vlim,
    |th - q| <= dlim (``rows``: the same per joint as floats, for ``guard_state``)."""

    q_lo: np.ndarray
    q_hi: np.ndarray
    vlim: np.ndarray
    dlim: np.ndarray
    rows: tuple = ()  # (q_lo, q_hi, vlim, dlim) per joint as floats, made from the arrays

    def __post_init__(self):
        self.rows = tuple(zip(*(np.asarray(a, dtype=float).tolist() for a in (self.q_lo, self.q_hi, self.vlim,
                                                                              self.dlim))))


class InputSync:
    """The latest sample of each state topic, their stamps and the sync rule of ``loop.sync``.

    ``exact``: a step is ready when joint_states, motor_states (if used) and the wrench (if
    ``require_wrench``) with the SAME stamp are in; ``latest``: on each joint_states, with the
    latest others. Stamps going backwards or repeated are counted and dropped. Wrench samples are
    queued for the contact trigger (``take_wrenches``).
    """

    def __init__(self, matcher: JointMatcher, count):
        """Args: matcher: the model-order matcher; count: ``count(kind)`` of the loop's counters."""
        self.matcher = matcher
        self.count = count
        self.js: dict | None = None  # latest parsed joint state (pending step if not consumed)
        self.js_consumed = True
        self.ms: dict | None = None
        self.wr: dict | None = None
        self.wr_queue: deque = deque()
        self._last = {"joint_states": None, "motor_states": None, "wrench": None}
        self.recv_intervals: deque = deque(maxlen=200)
        self._last_js_recv: int | None = None
        self.wr_intervals: deque = deque(maxlen=200)

    def _new_stamp(self, topic: str, stamp: int) -> bool:
        last = self._last[topic]
        if last is not None and stamp <= last:
            self.count(f"{topic}.stamp_backwards" if stamp < last else f"{topic}.stamp_repeated")
            return False
        self._last[topic] = stamp
        return True

    def joint_state(self, s: JointSample, recv_ns: int) -> bool:
        """Take a joint_states sample; False if its stamp was dropped."""
        stamp = s.stamp_ns
        if self._last_js_recv is not None:
            self.recv_intervals.append(recv_ns - self._last_js_recv)
        self._last_js_recv = recv_ns
        if not self._new_stamp("joint_states", stamp):
            return False
        entry = {"stamp": stamp, "recv": recv_ns, "error": None}
        try:
            q, dq, tau_s = self.matcher.take(s.name, (s.position, s.velocity, s.effort),
                                             ("position", "velocity", "effort"))
            entry.update(q=q, dq=dq, tau_s=tau_s)
        except InputError as e:
            self.count(f"joint_states.{e.kind}")
            entry["error"] = f"joint_states: {e}"
        self.js = entry
        self.js_consumed = False
        return True

    def motor_state(self, s: JointSample, recv_ns: int) -> bool:
        """Take a motor_states sample; False if its stamp was dropped."""
        stamp = s.stamp_ns
        if not self._new_stamp("motor_states", stamp):
            return False
        entry = {"stamp": stamp, "recv": recv_ns, "error": None}
        try:
            th, dth = self.matcher.take(s.name, (s.position, s.velocity), ("position", "velocity"))
            entry.update(theta=th, dtheta=dth)
        except InputError as e:
            self.count(f"motor_states.{e.kind}")
            entry["error"] = f"motor_states: {e}"
        self.ms = entry
        return True

    def wrench(self, s: WrenchSample, wrench_max: float) -> bool:
        """Take a wrench sample (rejected: non-finite or force norm above ``wrench_max`` N);
        False if its stamp was dropped."""
        stamp = s.stamp_ns
        last = self._last["wrench"]
        if not self._new_stamp("wrench", stamp):
            return False
        if last is not None:
            self.wr_intervals.append(stamp - last)
        entry = {"stamp": stamp, "w": None}
        try:
            w = np.array(s.wrench, dtype=float).reshape(-1)
            if w.shape != (6,) or not (math.isfinite(sum(w.tolist())) or np.all(np.isfinite(w))):
                raise InputError("wrench_nonfinite", f"wrench has non-finite components {w.tolist()}")
            f = w[:3]
            fn = math.sqrt(f.dot(f))  # np.linalg.norm's own formula: the same bits
            if fn > wrench_max:
                raise InputError("wrench_too_large", f"wrench force {fn:.1f} N above safety.wrench_max")
            entry["w"] = w
            self.wr_queue.append((stamp, w))
            if len(self.wr_queue) > 10000:
                self.wr_queue.popleft()
        except InputError as e:
            self.count(f"wrench.{e.kind}")
        self.wr = entry
        return True

    def ready(self, exact: bool, motor_states: bool, require_wrench: bool) -> bool:
        """Whether a state-triggered step can run on the pending joint state."""
        js = self.js
        if js is None or self.js_consumed:
            return False
        if exact:
            s = js["stamp"]
            if motor_states and (self.ms is None or self.ms["stamp"] != s):
                return False
            if require_wrench and (self.wr is None or self.wr["stamp"] != s):
                return False
        elif motor_states and self.ms is None:
            return False
        return True

    def take_wrenches(self, n: int | None = None):
        """The queued (stamp, wrench) samples, oldest first (at most ``n``; None: all), removed
        from the queue."""
        q = self.wr_queue
        n = len(q) if n is None else min(n, len(q))
        for _ in range(n):
            yield q.popleft()

    def state_period(self) -> float:
        """Median joint_states receive interval (s; NaN before 5 samples)."""
        if len(self.recv_intervals) < 5:
            return float("nan")
        return float(np.median(self.recv_intervals)) * 1e-9

    def wrench_period(self) -> float:
        """Median wrench stamp interval (s; NaN before 2 samples)."""
        return float(np.median(self.wr_intervals)) * 1e-9 if len(self.wr_intervals) >= 2 else float("nan")


def guard_state(q, dq, th, b: Bounds, names: Sequence[str], count, factors: tuple[float, float]) -> str | None:
    """The range guards: q within the URDF limits + margin, |q'| within velocity_factor x the
    limits, |th - q| within deflection_factor x tau_max / K. Returns the reason of a refusal
    (counted) or None. ``factors`` = (velocity_factor, deflection_factor), for the message.

    The comparisons run on Python floats (the same IEEE values and comparisons as numpy's,
    a NaN passing each as it does there); a refusal is then found and worded by numpy."""
    rows = b.rows
    for x, v, m, (lo, hi, vl, dl) in zip(q.tolist(), dq.tolist(), th.tolist(), rows):
        if x < lo or x > hi or abs(v) > vl or abs(m - x) > dl:
            break
    else:
        if len(rows) == len(q) == len(dq) == len(th):
            return None
    out = (q < b.q_lo) | (q > b.q_hi)
    if out.any():
        count("state.position_out_of_limits")
        return f"q outside joint limits for {_names(names, out)}"
    out = np.abs(dq) > b.vlim
    if out.any():
        count("state.velocity_out_of_limits")
        return f"q' beyond {factors[0]} x velocity limit for {_names(names, out)}"
    out = np.abs(th - q) > b.dlim
    if out.any():
        count("state.deflection_too_large")
        return f"spring deflection |th - q| beyond {factors[1]} x tau_max/K for {_names(names, out)}"
    return None


def _names(names: Sequence[str], mask) -> list[str]:
    return [names[i] for i in np.flatnonzero(mask)]
