"""Link references q_d(t) with derivatives up to order 4, starting from the measured pose.

    traj = make_trajectory(tc, model, q0, t0)   # tc: the trajectory section (Config.trajectory)
    ref = traj.sample(t)                        # Reference(q, dq, ddq, d3q, d4q), model order
    check_gravity_budget(traj, model)           # max |g_s1(q_d)| (Nm) <= budget, else TrajectoryError

``sample`` writes into preallocated arrays and returns the same ``Reference`` object every
call (copy what you keep); it allocates only small temporaries.

Types (the ``trajectory`` section of config/umvic.yaml):

* ``pattern`` (per joint ``hold`` | ``sinusoid`` | ``ramp``), in phases from the start time t0:
  1. homing (if ``home`` is given): q0 -> home along ``q0 + (home - q0) h(tau / home_time)``;
  2. hold at home for ``settle_time`` (gains ramp in: see control/gains/schedule.py);
  3. from t_p = t0 + home_time + settle_time: ``sinusoid`` joints follow
     ``home + A e(u) sin(2 pi u / period + phase)``, u = t - t_p, with the envelope
     ``e(u) = h(u / fade_in)``; ``ramp`` joints follow ``home + (ramp_to - home) h(u / ramp_duration)``
     (a smooth transition to a constant); ``hold`` joints stay at home.
  Without ``home`` the pattern is centred on q0 (home = q0, no homing phase).
* ``waypoints``: rest-to-rest segments q0 -> w_1 -> ... -> w_m along the same h, reaching w_k at
  t0 + waypoint_times[k]; holds at w_m afterwards.

h is the 9th-order smoothstep ``h(x) = 126 x^5 - 420 x^6 + 540 x^7 - 315 x^8 + 70 x^9``
(h(0) = 0, h(1) = 1, derivatives 1..4 zero at both ends), so every phase joins the next with
q_d, q_d', ..., q_d'''' continuous (C4), and the product e(u) sin(...) starts with all of them
zero; q_d(t0) = q0 exactly (the start at the measured pose).

Checks at construction (``TrajectoryError`` naming the joint and the numbers): non-finite
values; every position inside the joint limits shrunk by ``limit_margin`` (analytically for the
pattern's box, and by sampling); |q_d'| <= dq_max (sampled); the gravity budget: max over the
reference of |g_j(q_d)| <= ``gravity_budget`` on ``gravity_budget_joint`` (default 40 Nm on
left_s1: the arm stretched out needs 53 Nm there, above its 50 Nm limit). For the homing
segment, whose start is the measured pose, the bound is max(budget, |g_j(q0)|) (it must not
make things worse than where the arm already is).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from umvic_ros.control.interface import Reference


class TrajectoryError(ValueError):
    """The reference is non-finite, leaves the joint limits, or breaks the gravity budget."""


# --------------------------------------------------------- 9th-order smoothstep
def h9(x: float) -> tuple[float, float, float, float, float]:
    """(h, h', h'', h^(3), h^(4)) of the 9th-order smoothstep at x (clamped to [0, 1]), in the
    factored forms (u = x (1 - x), u' = 1 - 2x): h' = 630 u^4, h'' = 2520 u^3 u',
    h^(3) = 2520 u^2 (3 u'^2 - 2 u), h^(4) = 15120 u u' (u'^2 - 3 u). Plain floats (hot path)."""
    if x <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0, 0.0, 0.0, 0.0
    u = x - x * x
    up = 1.0 - 2.0 * x
    u2 = u * u
    x2 = x * x
    h0 = x2 * x2 * x * (126.0 + x * (-420.0 + x * (540.0 + x * (-315.0 + 70.0 * x))))
    return h0, 630.0 * u2 * u2, 2520.0 * u2 * u * up, 2520.0 * u2 * (3.0 * up * up - 2.0 * u), \
        15120.0 * u * up * (up * up - 3.0 * u)


def smoothstep9(x: float) -> np.ndarray:
    """[h, h', h'', h^(3), h^(4)] at x, clamped to [0, 1] (derivatives zero outside), where
    h(x) = 126 x^5 - 420 x^6 + 540 x^7 - 315 x^8 + 70 x^9."""
    return np.array(h9(float(x)))


# ------------------------------------------------------------------- base class
class Trajectory:
    """Base: ``sample(t) -> Reference`` into preallocated buffers. Subclasses fill ``_fill(tau)``
    with tau = t - t0 writing self._D (5, n): rows q, q', q'', q''', q''''."""

    kind = "trajectory"

    def __init__(self, q0: np.ndarray, t0: float):
        """Args: q0: (n,) start pose (rad, model order); t0: start time (s). Raises
        ``TrajectoryError`` for a non-finite q0."""
        q0 = np.array(q0, dtype=float).reshape(-1)
        if not np.all(np.isfinite(q0)):
            raise TrajectoryError(f"start pose q0 = {q0.tolist()} is not finite")
        self.q0 = q0
        self.t0 = float(t0)
        self.n = q0.size
        self._D = np.zeros((5, self.n))
        self.ref = Reference(*self._D)  # views
        self.warnings: list[str] = []

    def sample(self, t: float) -> Reference:
        """q_d and its derivatives 1..4 at time t (s), model order. Returns the same object
        every call (its arrays are overwritten by the next call)."""
        self._fill(float(t) - self.t0)
        return self.ref

    def _fill(self, tau: float) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    #: end of the transient part (s after t0); the check samples up to ``check_horizon``
    check_horizon: float = 0.0
    #: the shortest time scale (s), for the sampling step of the checks
    time_scale: float = 1.0
    #: end of the homing segment (s after t0), whose gravity bound is relaxed (module docstring)
    homing_end: float = 0.0

    def sample_grid(self, dt: float | None = None, horizon: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(times (N,) s, derivatives (5, N, n)) on a uniform grid of step ``dt`` (default
        ``time_scale / 100``) over [t0, t0 + horizon] (default ``check_horizon``)."""
        dt = dt or self.time_scale / 100.0
        horizon = self.check_horizon if horizon is None else horizon
        ts = self.t0 + np.arange(0.0, horizon + dt, dt)
        out = np.empty((5, ts.size, self.n))
        for i, t in enumerate(ts):
            self.sample(t)
            out[:, i] = self._D
        return ts, out

    def extra_poses(self) -> np.ndarray:
        """Poses the reference can reach beyond the sampled window (checked too); (N, n)."""
        return np.zeros((0, self.n))


class PatternTrajectory(Trajectory):
    """Per-joint hold / sinusoid / ramp around ``home`` (see the module docstring)."""

    kind = "pattern"

    def __init__(self, q0, t0, *, pattern: Sequence[str], home=None, home_time: float = 5.0,
                 settle_time: float = 2.0, amplitude=None, period=None, phase=None, fade_in: float = 2.0,
                 ramp_to=None, ramp_duration=None, joint_names: Sequence[str] | None = None):
        """Args (per-joint arrays (n,), model order; the ``trajectory`` section's keys): pattern:
        hold | sinusoid | ramp per joint; home: rad (None: q0, no homing); home_time,
        settle_time, fade_in: s; amplitude: rad; period: s; phase: rad; ramp_to: rad;
        ramp_duration: s; joint_names: for the messages. Raises ``TrajectoryError`` naming the
        key and the joint for a wrong length, a non-finite or out-of-range value."""
        super().__init__(q0, t0)
        n = self.n
        names = list(joint_names) if joint_names is not None else [f"joint {i}" for i in range(n)]
        self.joint_names = names

        def vec(v, default, key):
            a = np.full(n, default, float) if v is None else np.array(v, dtype=float).reshape(-1)
            if a.shape != (n,):
                raise TrajectoryError(f"trajectory.{key}: {a.size} values for {n} joints")
            bad = np.flatnonzero(~np.isfinite(a))
            if bad.size:
                raise TrajectoryError(f"trajectory.{key} of {names[bad[0]]}: {a[bad[0]]} is not finite")
            return a

        pattern = list(pattern)
        if len(pattern) != n:
            raise TrajectoryError(f"trajectory.pattern: {len(pattern)} values for {n} joints")
        for i, p in enumerate(pattern):
            if p not in ("hold", "sinusoid", "ramp"):
                raise TrajectoryError(f"trajectory.pattern of {names[i]}: {p!r} is not hold | sinusoid | ramp")
        self.pattern = tuple(pattern)
        self.has_home = home is not None
        self.home = vec(home, 0.0, "home") if home is not None else self.q0.copy()
        for key, v, lo_open in (("home_time", home_time, True), ("settle_time", settle_time, False),
                                ("fade_in", fade_in, True)):
            if not (math.isfinite(v) and (v > 0 if lo_open else v >= 0)):
                raise TrajectoryError(f"trajectory.{key}: {v}; must be finite and {'>' if lo_open else '>='} 0")
        self.home_time = float(home_time) if self.has_home else 0.0
        self.settle_time = float(settle_time)
        self.fade_in = float(fade_in)
        self.t_pattern = self.home_time + self.settle_time
        A = vec(amplitude, 0.0, "amplitude")
        T = vec(period, 10.0, "period")
        ph = vec(phase, 0.0, "phase")
        R = vec(ramp_to, np.nan, "ramp_to") if ramp_to is not None else None
        Tr = vec(ramp_duration, 4.0, "ramp_duration")
        self.sj = np.array([i for i, p in enumerate(pattern) if p == "sinusoid"], dtype=int)
        self.rj = np.array([i for i, p in enumerate(pattern) if p == "ramp"], dtype=int)
        for i in self.sj:
            if A[i] < 0 or T[i] <= 0:
                raise TrajectoryError(f"trajectory: sinusoid of {names[i]} needs amplitude >= 0 and period > 0, "
                                      f"got {A[i]}, {T[i]}")
        for i in self.rj:
            if R is None:
                raise TrajectoryError(f"trajectory.ramp_to: required for the ramp of {names[i]}")
            if Tr[i] <= 0:
                raise TrajectoryError(f"trajectory.ramp_duration of {names[i]}: {Tr[i]}; must be > 0")
        self.amplitude, self.period, self.phase = A, T, ph
        self.ramp_to = R if R is not None else self.home.copy()
        self.ramp_duration = Tr
        # per-joint constants for the plain-float hot path
        self._sins = [(int(i), float(A[i]), 2.0 * math.pi / float(T[i]), float(ph[i])) for i in self.sj]
        self._delta_home = self.home - self.q0
        self._Tr = Tr[self.rj]
        self._ramps = [(int(i), float(self.ramp_to[i] - self.home[i]), float(Tr[i])) for i in self.rj]
        self._ramp_end = float(self._Tr.max()) if self.rj.size else 0.0
        self._home_scale = (self.home_time ** -np.arange(5.0))[:, None] if self.has_home else None
        self._hbuf = np.zeros((5, 1))
        self._steady = self.home.copy()  # position after all ramps are done
        self._steady[self.rj] = self.ramp_to[self.rj]
        self._rest_home = np.zeros((5, n))
        self._rest_home[0] = self.home
        self._rest_steady = np.zeros((5, n))
        self._rest_steady[0] = self._steady
        periods = T[self.sj]
        scales = [self.fade_in] + ([self.home_time] if self.has_home else []) + list(self._Tr) + list(periods)
        self.time_scale = float(min(scales))
        self.check_horizon = self.t_pattern + max(self.fade_in, self._ramp_end) + (
            2.0 * float(periods.max()) if periods.size else 0.0)
        self.homing_end = self.home_time

    def _fill(self, tau: float) -> None:
        D = self._D
        if self.has_home and tau < self.home_time:
            if tau <= 0.0:
                D[:] = 0.0
                D[0] = self.q0
                return
            hb = self._hbuf
            hb[:, 0] = h9(tau / self.home_time)
            hb *= self._home_scale
            np.multiply(hb, self._delta_home, out=D)
            D[0] += self.q0
            return
        u = tau - self.t_pattern
        if u <= 0.0:
            D[:] = self._rest_home
            return
        ramping = u < self._ramp_end
        D[:] = self._rest_home if ramping else self._rest_steady
        if ramping:  # per ramp joint, plain floats (few joints: cheaper than small-array numpy)
            for i, dq, T in self._ramps:
                h0, h1, h2, h3, h4 = h9(u / T)
                iT = 1.0 / T
                D[0, i] += dq * h0
                D[1, i] = dq * h1 * iT
                D[2, i] = dq * h2 * iT * iT
                D[3, i] = dq * h3 * iT * iT * iT
                D[4, i] = dq * h4 * iT * iT * iT * iT
        if self._sins:
            fading = u < self.fade_in
            if fading:
                f = 1.0 / self.fade_in
                e0, e1, e2, e3, e4 = h9(u * f)
                e1 *= f
                e2 *= f * f
                e3 *= f * f * f
                e4 *= f * f * f * f
            for i, A, w, ph in self._sins:
                th = w * u + ph
                sn, cs = math.sin(th), math.cos(th)
                Aw = A * w
                Aw2 = Aw * w
                Aw3 = Aw2 * w
                s0, s1, s2, s3, s4 = A * sn, Aw * cs, -Aw2 * sn, -Aw3 * cs, Aw3 * w * sn
                if fading:  # Leibniz: (e s)^(k) = sum_j C(k, j) e^(j) s^(k - j)
                    D[0, i] += e0 * s0
                    D[1, i] = e0 * s1 + e1 * s0
                    D[2, i] = e0 * s2 + 2.0 * e1 * s1 + e2 * s0
                    D[3, i] = e0 * s3 + 3.0 * (e1 * s2 + e2 * s1) + e3 * s0
                    D[4, i] = e0 * s4 + 4.0 * (e1 * s3 + e3 * s1) + 6.0 * e2 * s2 + e4 * s0
                else:
                    D[0, i] += s0
                    D[1, i] = s1
                    D[2, i] = s2
                    D[3, i] = s3
                    D[4, i] = s4

    def extra_poses(self) -> np.ndarray:
        """The box the sinusoids sweep (5 levels per sinusoid joint, ramps at their end)."""
        if not self.sj.size:
            return self._steady[None, :].copy()
        lv = np.linspace(-1.0, 1.0, 5)
        idx = np.indices((5,) * self.sj.size).reshape(self.sj.size, -1).T
        poses = np.repeat(self._steady[None, :], len(idx), axis=0)
        poses[:, self.sj] += lv[idx] * self.amplitude[self.sj]
        return poses

    def position_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-joint [lo, hi] of every position the reference takes (exact for this pattern)."""
        lo = np.minimum(self.q0, self.home)
        hi = np.maximum(self.q0, self.home)
        lo = np.minimum(lo, self.ramp_to)
        hi = np.maximum(hi, self.ramp_to)
        lo[self.sj] = np.minimum(lo[self.sj], self.home[self.sj] - self.amplitude[self.sj])
        hi[self.sj] = np.maximum(hi[self.sj], self.home[self.sj] + self.amplitude[self.sj])
        return lo, hi


class WaypointTrajectory(Trajectory):
    """Rest-to-rest C4 segments q0 -> w_1 -> ... -> w_m (9th-order smoothstep per segment)."""

    kind = "waypoints"

    def __init__(self, q0, t0, *, times: Sequence[float], waypoints, joint_names: Sequence[str] | None = None):
        """Args: q0, t0: start pose (rad) and time (s); times: (m,) s after t0, > 0 and
        increasing; waypoints: (m, n) rad (or flattened rows), model order. Raises
        ``TrajectoryError`` for a wrong shape, non-finite values or times that do not increase."""
        super().__init__(q0, t0)
        n = self.n
        names = list(joint_names) if joint_names is not None else [f"joint {i}" for i in range(n)]
        self.joint_names = names
        W = np.array(waypoints, dtype=float)
        if W.ndim == 1:
            W = W.reshape(-1, n) if W.size % n == 0 else W
        if W.ndim != 2 or W.shape[1] != n or W.shape[0] == 0:
            raise TrajectoryError(f"trajectory.waypoints: shape {W.shape}, expected (m >= 1, {n})")
        T = np.array(times, dtype=float).reshape(-1)
        if T.size != W.shape[0]:
            raise TrajectoryError(f"trajectory.waypoint_times: {T.size} times for {W.shape[0]} waypoints")
        if not np.all(np.isfinite(W)):
            k, i = np.argwhere(~np.isfinite(W))[0]
            raise TrajectoryError(f"trajectory.waypoints[{k}] of {names[i]}: {W[k, i]} is not finite")
        if not np.all(np.isfinite(T)) or T[0] <= 0.0 or np.any(np.diff(T) <= 0.0):
            raise TrajectoryError(f"trajectory.waypoint_times: {T.tolist()}; must be finite, > 0 and increasing")
        self.points = np.vstack([self.q0, W])
        self.times = np.concatenate([[0.0], T])
        self._dur = np.diff(self.times)
        self._scale = self._dur[:, None] ** -np.arange(5.0)[None, :]
        self._delta = np.diff(self.points, axis=0)
        self._hbuf = np.zeros((5, 1))
        self.time_scale = float(self._dur.min())
        self.check_horizon = float(T[-1]) + 0.1 * self.time_scale
        self.homing_end = float(self.times[1])

    def _fill(self, tau: float) -> None:
        D = self._D
        if tau <= 0.0:
            D[:] = 0.0
            D[0] = self.q0
            return
        if tau >= self.times[-1]:
            D[:] = 0.0
            D[0] = self.points[-1]
            return
        k = int(np.searchsorted(self.times, tau, side="right")) - 1
        hb = self._hbuf
        hb[:, 0] = h9((tau - self.times[k]) / self._dur[k])
        hb *= self._scale[k][:, None]
        np.multiply(hb, self._delta[k], out=D)
        D[0] += self.points[k]

    def position_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-joint [lo, hi] of every position the reference takes (exact: each segment is
        monotone between its end points)."""
        return self.points.min(axis=0), self.points.max(axis=0)


# ----------------------------------------------------------------- checks
@dataclass
class BudgetReport:
    """Outcome of ``check_gravity_budget``: the joint and its budget (Nm); max_abs: max |g_j(q_d)|
    (Nm) over the whole reference (sampled + extra poses), at t_max (s after t0; NaN at an extra
    pose) and pose q_max (rad); max_abs_after_homing (Nm); g_q0 = |g_j(q0)| (Nm)."""

    joint: str
    budget: float
    max_abs: float  # Nm, over the whole reference (sampled + extra poses)
    t_max: float  # s (NaN if the max is at an extra pose)
    q_max: np.ndarray
    max_abs_after_homing: float
    g_q0: float  # |g_j(q0)|


def check_limits(traj: Trajectory, model, margin: float = 0.0, grid=None) -> None:
    """Check positions within [q_min + margin, q_max - margin] (rad; ``position_bounds`` if the
    trajectory has it, and the sampled grid) and |q_d'| <= dq_max (sampled). ``grid``: a
    precomputed ``sample_grid()``. Raises ``TrajectoryError`` naming the joint and the numbers
    (also for a non-finite reference)."""
    names = getattr(traj, "joint_names", list(model.joint_names))
    lo, hi = model.q_min + margin, model.q_max - margin
    if hasattr(traj, "position_bounds"):
        plo, phi = traj.position_bounds()
        for i in range(traj.n):
            if plo[i] < lo[i] or phi[i] > hi[i]:
                raise TrajectoryError(
                    f"trajectory: {names[i]} spans [{plo[i]:.4f}, {phi[i]:.4f}] rad, outside its joint limits "
                    f"[{model.q_min[i]:.4f}, {model.q_max[i]:.4f}] shrunk by the margin {margin:g}")
    ts, D = grid if grid is not None else traj.sample_grid()
    if not np.all(np.isfinite(D)):
        raise TrajectoryError("trajectory: the reference is not finite")
    for name, arr, bnd_lo, bnd_hi in (("position", D[0], lo, hi),):
        bad = np.argwhere((arr < bnd_lo) | (arr > bnd_hi))
        if bad.size:
            k, i = bad[0]
            raise TrajectoryError(f"trajectory: {names[i]} at t = {ts[k] - traj.t0:.3f} s: q_d = {arr[k, i]:.4f} "
                                  f"outside [{bnd_lo[i]:.4f}, {bnd_hi[i]:.4f}]")
    vmax = np.abs(D[1]).max(axis=0)
    for i in range(traj.n):
        if vmax[i] > model.dq_max[i]:
            raise TrajectoryError(f"trajectory: {names[i]} needs |q_d'| = {vmax[i]:.3f} rad/s > its velocity "
                                  f"limit {model.dq_max[i]:g} rad/s")


def check_gravity_budget(traj: Trajectory, model, budget: float = 40.0, joint: str = "left_s1",
                         grid=None, raise_error: bool = True) -> BudgetReport:
    """max |g_joint(q_d(t))| (Nm) over the reference (sampled over ``traj.check_horizon``, plus
    the poses of ``traj.extra_poses()``), as a ``BudgetReport``. With ``raise_error`` raises
    ``TrajectoryError`` if it exceeds ``budget`` (after homing) or max(budget, |g_joint(q0)|)
    (during homing)."""
    j = list(model.joint_names).index(joint)
    ts, D = grid if grid is not None else traj.sample_grid()
    g = np.array([model.gravity(q)[j] for q in D[0]])
    extra = traj.extra_poses()
    ge = np.array([model.gravity(q)[j] for q in extra]) if len(extra) else np.zeros(0)
    g0 = abs(float(model.gravity(traj.q0)[j]))
    homing = (ts - traj.t0) < traj.homing_end
    after = np.concatenate([np.abs(g[~homing]), np.abs(ge)])
    all_ = np.concatenate([np.abs(g), np.abs(ge)])
    k = int(np.argmax(all_))
    rep = BudgetReport(joint, float(budget), float(all_[k]),
                       float(ts[k] - traj.t0) if k < len(g) else float("nan"),
                       (D[0][k] if k < len(g) else extra[k - len(g)]).copy(),
                       float(after.max()) if after.size else 0.0, g0)
    if raise_error:
        if rep.max_abs_after_homing > budget:
            raise TrajectoryError(f"trajectory: |g_{joint}(q_d)| reaches {rep.max_abs_after_homing:.2f} Nm > the "
                                  f"gravity budget {budget:g} Nm (at q = {np.round(rep.q_max, 3).tolist()})")
        hm = float(np.abs(g[homing]).max()) if homing.any() else 0.0
        if hm > max(budget, g0) + 1e-9:
            raise TrajectoryError(f"trajectory: the homing path reaches |g_{joint}| = {hm:.2f} Nm > "
                                  f"max(budget {budget:g}, start {g0:.2f}) Nm")
    return rep


# ------------------------------------------------------------------ factory
def make_trajectory(tc, model, q0, t0: float, *, check: str = "full") -> Trajectory:
    """Build the configured trajectory starting at the measured pose q0 at time t0.

    Args:
        tc: the validated ``trajectory`` section (attributes as in umvic_ros/params/schema.yaml).
        model: ``ArmModel`` (joint names, limits, gravity).
        q0: (n,) start pose, rad, model order; t0: start time, s.
        check: "full" runs ``check_limits`` and ``check_gravity_budget`` over the whole reference
            (~10 ms); "homing" checks only the homing segment of a homed pattern (whose
            q0-independent rest the loader checked; ~1 ms, so a node can restart from the
            measured pose inside its loop) and is "full" otherwise; "none" skips the checks.
    Raises:
        TrajectoryError: the reference leaves the limits or the gravity budget.
    """
    names = list(model.joint_names)
    q0 = np.array(q0, dtype=float).reshape(-1)
    if q0.shape != (model.n,):
        raise TrajectoryError(f"start pose q0: {q0.size} values for {model.n} joints")
    if tc.type == "pattern":
        traj: Trajectory = PatternTrajectory(
            q0, t0, pattern=tc.pattern, home=tc.home, home_time=tc.home_time, settle_time=tc.settle_time,
            amplitude=tc.amplitude, period=tc.period, phase=tc.phase, fade_in=tc.fade_in,
            ramp_to=tc.ramp_to, ramp_duration=tc.ramp_duration, joint_names=names)
    elif tc.type == "waypoints":
        traj = WaypointTrajectory(q0, t0, times=tc.waypoint_times, waypoints=tc.waypoints, joint_names=names)
    else:
        raise TrajectoryError(f"trajectory.type: {tc.type!r} is not pattern | waypoints")
    if check != "none":
        homing_only = check == "homing" and isinstance(traj, PatternTrajectory) and traj.has_home
        grid = traj.sample_grid(traj.home_time / 100.0, traj.home_time) if homing_only else traj.sample_grid()
        check_limits(traj, model, tc.limit_margin, grid=grid)
        check_gravity_budget(traj, model, tc.gravity_budget, tc.gravity_budget_joint, grid=grid)
    return traj
