"""The link reference from outside the parameters: the ``reference`` topic and the ~/hold service.

``ReferenceSample`` is one trajectory_msgs/JointTrajectory as plain data (``nodes/msgs.py``
makes it); ``JointTrajectoryReference`` interpolates and validates it; ``HoldTrajectory`` holds a
pose. Both provide ``sample(t) -> Reference`` like ``control.trajectory.Trajectory``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from umvic_ros.control.interface import Reference
from umvic_ros.runtime.inputs import InputError, JointMatcher

#: a reference from the topic is refused when it would move q_d (rad) / q_d' (rad/s) by more
#: than this at the moment it is accepted (its first points at or before now, a past stamp)
REFERENCE_JUMP_Q = 1e-3
REFERENCE_JUMP_DQ = 1e-2


@dataclass
class ReferencePoint:
    """One trajectory point: positions, velocities, accelerations (empty: zeros) in the sample's
    joint order, and ``time_from_start`` (s)."""

    positions: Sequence[float]
    velocities: Sequence[float] = ()
    accelerations: Sequence[float] = ()
    time_from_start: float = 0.0


@dataclass
class ReferenceSample:
    """A joint trajectory: stamp (ns; 0 = "from the time it is accepted"), names, points."""

    stamp_ns: int
    joint_names: Sequence[str]
    points: list[ReferencePoint] = field(default_factory=list)


class HoldTrajectory:
    """q_d = q0 constant (used by ~/hold)."""

    def __init__(self, q0: np.ndarray):
        """Args: q0: (n,) the pose to hold, rad."""
        z = np.zeros_like(q0)
        self.ref = Reference(np.array(q0, dtype=float), z, z.copy(), z.copy(), z.copy())

    def sample(self, t: float) -> Reference:
        """The held pose, at rest."""
        return self.ref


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

    def __init__(self, msg: "ReferenceSample", matcher: JointMatcher, t0: float, start, q_min, q_max, dq_max):
        """Args:
            msg: the trajectory (``ReferenceSample``: joint names, points).
            matcher: the model-order joint matcher.
            t0: node time (s) the points' ``time_from_start`` counts from.
            start: the reference in use (its q, dq, ddq), where the new one starts.
            q_min, q_max, dq_max: (n,) limits, model order.
        Raises:
            InputError: kind reference_empty / reference_length / reference_nonfinite /
                reference_out_of_limits / reference_time.
        """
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
            tk = t0 + pt.time_from_start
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
        |q_d'| <= dq_max over every segment, at the roots of q_d' and q_d''."""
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
        """Coefficients c0..c5 of segment k (rows), matching p, v, a at both ends."""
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

    def sample(self, t: float) -> Reference:
        """q_d and its derivatives (up to the 4th) at time t."""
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


class LastSample:
    """The last reference sample the loop took. A trajectory may return the same object for
    every t (its buffers overwritten by the next call), so a sample can be reused only while it
    is the last one taken: ``take`` samples and remembers, ``at`` reuses the remembered sample
    of the same source at the same t, or takes a new one. A source whose samples may change for
    the same t (a task trajectory that switches on what it ``observe``s) has a ``revision``
    that changes when they do; a sample taken under another revision is not reused."""

    def __init__(self) -> None:
        """Nothing taken yet."""
        self.last: tuple | None = None  # (source, t, Reference, revision)

    def take(self, src, t: float) -> Reference:
        """``src.sample(t)`` (t in s), remembered."""
        ref = src.sample(t)
        self.last = (src, t, ref, getattr(src, "revision", None))
        return ref

    def at(self, src, t: float) -> Reference:
        """``src.sample(t)``: the remembered one when it is that, else ``take``."""
        last = self.last
        if last is not None and last[0] is src and last[1] == t and last[3] == getattr(src, "revision", None):
            return last[2]
        return self.take(src, t)
