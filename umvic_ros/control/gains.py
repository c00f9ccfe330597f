"""UMVIC gain rules (paper V.A-V.C, eq. 38) and gain validation (eqs. 29, 31; design note).

Gains are diagonal, one value per joint, in the model's joint order:

    K_PM  motor position gain    (tau_m term K_PM th_E, eq. 5; appears in V, eq. 13)
    K_DM  motor damping gain     (K_DM th_E')
    K_PJ  link position gain     (K_PJ q_ES; appears in V)
    K_DJ  link damping gain      (a_v1 K_DJ q_E'; cancelled by the PSS, eq. 17)

Schedule (``GainSchedule``)
---------------------------
* Increases ramp from the current value to the target along the quintic smoothstep
  ``K = K0 + (K1 - K0) h(s)``, ``h(s) = 10 s^3 - 15 s^4 + 6 s^5``, ``s' = 1 / ramp_time``, so K is
  C2 in time and the rate ``K' = (K1 - K0) h'(s) s'`` is known exactly: it is what the law's
  eq. (38) needs, ``p_sse = p_ss - 0.5 th_E^T K_PM' th_E - 0.5 q_ES^T K_PJ' q_ES``.
* Ramps of the stiffness gains K_PM, K_PJ are *suspended* (s' = 0, K' = 0) while th_E' ~ 0
  (Theorem 2: the PSS can only deliver power through th_e'), i.e. while
  ``max_i |th_E'_i| <= rest_velocity``, except on a joint where also |th_E_i| <= rest_error and
  |q_ES_i| <= rest_error (V.C: "if th_E' = 0 and q_ES = th_E = 0, then even impedance increases
  are permitted" -- so gains can be raised at rest after homing; the energy such a ramp
  injects is at most 0.5 dK rest_error^2 per joint). The exception is per joint because the
  residual terms of (37)/(40) are per joint (the gains are diagonal). K_DM and K_DJ do not
  appear in V, so their ramps are never suspended (they are ramped only for smooth torque).
* Decreases are abrupt (the paper drops gains "abruptly" on contact): applied at the next
  ``update``; the energy they remove from V (eq. 13),
  ``released = 0.5 sum_i (K_PM_old - K_PM_new)_i th_E_i^2 + 0.5 sum_i (K_PJ_old - K_PJ_new)_i q_ES_i^2``
  (>= 0), is returned so the law's energy ledger can account for it.

Timing convention: ``update(t, ...)`` first advances the ramps over [t_prev, t] with the
suspension decided at t_prev, then applies pending decreases, then decides the suspension for
the coming interval from the state at t and returns K(t) and K'(t) for that interval. So
K(t_next) - K(t) ~= K'(t) (t_next - t) under the zero-order hold of a sampled loop.

Hot path: when no ramp is active and no target is pending, ``update`` returns the same
preallocated objects after a couple of attribute tests (no numpy call).

Validation (``validate_gains``)
-------------------------------
Refused (``GainError``, naming the joint and the numbers): non-finite gains, K_PM <= 0,
K_PJ <= 0 for a nominal set (V of eq. 13 must be positive definite; a contact set may use
K_PJ = 0), K_DM < 0, K_DJ < 0; and, for the conversions where the arm holds at
(I + K_PM K^-1)(g(q) - g(q_d)) = (K_PM + K_PJ) q_E ("simplified", a_v1 at all times, eq. 9; also
"full_model" and motor_pd with K_PJ = 0), a hold equilibrium that is not stable somewhere in the
workspace: with ``c = (K_PM + K_PJ) / (1 + K_PM / K)`` per joint, the quasi-static stiffness of
the closed loop about a rest pose q is ``diag(c) + G(q)`` (G = dg/dq). It must be positive
definite at every pose of the joint box: that is NECESSARY (otherwise the hold at such a q_d is
a saddle) and, over the convex joint box, SUFFICIENT for the equilibrium to be unique (the map
q -> B^-1 [(K_PM+K_PJ) q_E - B (g(q) - g(q_d))], B = I + K_PM K^-1, has a symmetric negative
definite Jacobian there, so it is injective). Checked on a cached set of poses (a 3-level grid
of every joint's range plus random poses, ``gravity_gradient_samples``).

Warned (``GainReport.warnings``), not refused:
* the paper's band (29) ``0.5 (T_M + T_M^T) > 0``, per joint ``4 K K_PM > (K_PJ - K)^2`` (for
  "switching" and "simplified"), or (31) with T_ML, ``4 K (K_PM + K) > (K_PJ - K)^2`` (for the
  linear-K alternative (30), conversion "linear_c0"): SUFFICIENT conditions of the switching
  law's GAS proof, stricter than needed (det T_M = K (K_PM + K_PJ) > 0 already gives the
  trivial solution of T_M x = 0);
* the per-joint Gershgorin bound ``c_i > max_q (-G_ii(q) + sum_{j != i} |G_ij(q)|)`` (max over
  the samples): where it holds for every joint, diag(c) + G(q) > 0 follows joint by joint with
  a margin; where it fails, the verdict rests on the sampled eigenvalue test alone, which is
  not a proof between samples. (Measured on Baxter's left arm: the cached 3187 poses give
  min lambda within 0.01 Nm/rad of 20000 random poses, max ||G|| 57.5 vs 58.6 Nm/rad.)
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

GAIN_NAMES: tuple[str, ...] = ("K_PM", "K_DM", "K_PJ", "K_DJ")
#: rows of GainSet.array
PM, DM, PJ, DJ = 0, 1, 2, 3
#: the gains that appear in V (13); their rates enter p_sse (38), their decreases release energy
STIFFNESS_GAINS: tuple[str, ...] = ("K_PM", "K_PJ")
#: at most this many active ramps are advanced with plain floats, more with numpy arrays
FEW_RAMPS = 32  # (measured: as fast as numpy for all 28 gains of the 7-joint arm, 4x faster for 2)

#: conversions (the umvic.conversion option) and which equilibrium / band check applies
HOLD_EQUILIBRIUM_MODES = ("simplified", "full_model")
BAND_T_M_MODES = ("switching", "simplified")
BAND_T_ML_MODES = ("linear_c0",)


class GainError(ValueError):
    """A gain set is unsafe; the message names the gain, the joint and the numbers."""


# --------------------------------------------------------------------------- GainSet
class GainSet:
    """Four per-joint gain arrays, as named views ``K_PM, K_DM, K_PJ, K_DJ`` of one (4, n)
    float array ``array`` (rows PM, DM, PJ, DJ). Also used for the rates K'."""

    __slots__ = ("array", "K_PM", "K_DM", "K_PJ", "K_DJ")

    def __init__(self, n_or_array: int | np.ndarray):
        if isinstance(n_or_array, (int, np.integer)):
            self.array = np.zeros((4, int(n_or_array)))
        else:
            a = np.array(n_or_array, dtype=float)
            if a.ndim != 2 or a.shape[0] != 4:
                raise ValueError(f"GainSet: array of shape {a.shape}, expected (4, n)")
            self.array = a
        self.K_PM, self.K_DM, self.K_PJ, self.K_DJ = self.array

    @classmethod
    def from_mapping(cls, gains: Mapping[str, Sequence[float]] | "GainSet", n: int,
                     joint_names: Sequence[str] | None = None) -> "GainSet":
        """From ``{"K_PM": [...], ...}`` (all four required; arrays in model order). Checks
        shapes and finiteness only (``check_gain_values`` checks signs)."""
        if isinstance(gains, GainSet):
            return gains.copy()
        missing = [k for k in GAIN_NAMES if k not in gains]
        unknown = [k for k in gains if k not in GAIN_NAMES]
        if missing or unknown:
            raise GainError(f"gains: missing {missing}, unknown {unknown}; need exactly {list(GAIN_NAMES)}")
        out = cls(n)
        for r, k in enumerate(GAIN_NAMES):
            out.array[r] = _as_vector(gains[k], n, f"gains.{k}", joint_names)
        return out

    def copy(self) -> "GainSet":
        """A writable copy."""
        return GainSet(self.array.copy())

    def freeze(self) -> "GainSet":
        """Make the array and its views read-only (returns self)."""
        for a in (self.array, self.K_PM, self.K_DM, self.K_PJ, self.K_DJ):
            a.setflags(write=False)
        return self

    def as_dict(self) -> dict[str, np.ndarray]:
        """Copies, keyed by gain name."""
        return {k: self.array[r].copy() for r, k in enumerate(GAIN_NAMES)}

    def __repr__(self) -> str:
        return "GainSet(" + ", ".join(f"{k}={self.array[r].tolist()}" for r, k in enumerate(GAIN_NAMES)) + ")"


def _as_vector(v, n: int, key: str, joint_names: Sequence[str] | None = None) -> np.ndarray:
    try:
        a = np.array(v, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise GainError(f"{key}: {v!r} is not a list of numbers") from None
    if a.shape != (n,):
        raise GainError(f"{key}: {a.size} values for {n} joints")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        i = int(bad[0])
        raise GainError(f"{key} of {_jn(joint_names, i)}: {a[i]} is not finite")
    return a


def _jn(joint_names: Sequence[str] | None, i: int) -> str:
    return joint_names[i] if joint_names is not None else f"joint {i}"


# ------------------------------------------------------------------ smoothstep ramp
def _h(s):
    """Quintic smoothstep h(s) = 10 s^3 - 15 s^4 + 6 s^5 (h(0)=0, h(1)=1, h', h'' = 0 at ends)."""
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def _abs_max(a: np.ndarray) -> float:
    """max_i |a_i| as ``float(np.abs(a).max())`` (NaN if any element is NaN), with Python floats
    (3x cheaper for 7 elements)."""
    v = a.tolist()
    t = sum(v)
    return max(map(abs, v)) if t == t else float(np.abs(a).max())


def _dh(s):
    """h'(s) = 30 s^2 (1 - s)^2."""
    return 30.0 * s * s * (1.0 - s) * (1.0 - s)


# --------------------------------------------------------------------- schedule
class GainSchedule:
    """Time-varying gains with ramped increases, suspension (V.C) and abrupt decreases.

    ::

        sched = GainSchedule(targets, ramp_time=2.0, joint_names=model.joint_names)
        sched.reset(t0)                                  # gains = initial, ramp to targets
        K, dK, released = sched.update(t, theta_E, dtheta_E, q_ES)   # every control step
        K.K_PJ, dK.K_PM                                  # views, overwritten by the next call
        sched.set_targets({"K_PJ": k}, t)                # trigger: decrease abrupt / increase ramps

    targets:        GainSet or mapping of the four gains (model order), validated for finiteness.
    ramp_time:      s, duration of every ramp (> 0).
    initial_scale:  at ``reset`` the gains start at ``initial_scale * targets`` (0 < . <= 1) unless
                    ``reset(initial=...)`` gives them, and ramp to the targets.
    rest_velocity:  rad/s, th_E' ~ 0 threshold on max_i |th_E'_i| (ramps of K_PM/K_PJ suspended).
    rest_error:     rad, |th_E_i|, |q_ES_i| <= rest_error lets joint i ramp at rest (V.C).

    Attributes (read-only views): ``gains``, ``rates``, ``targets`` (GainSet), ``released_total``
    (J, sum of released energies), ``suspended`` ((4, n) bool: ramp held in the last update),
    ``ramping`` (any ramp unfinished), ``suspended_updates`` (count of updates in which some
    ramp was held).
    """

    def __init__(
        self,
        targets: Mapping[str, Sequence[float]] | GainSet,
        ramp_time: float = 2.0,
        *,
        joint_names: Sequence[str] | None = None,
        n: int | None = None,
        initial_scale: float = 1.0,
        rest_velocity: float = 0.01,
        rest_error: float = 2e-3,
    ) -> None:
        if n is None:
            n = len(joint_names) if joint_names is not None else np.asarray(
                targets.array if isinstance(targets, GainSet) else targets["K_PM"]).shape[-1]
        self.n = int(n)
        self.joint_names = tuple(joint_names) if joint_names is not None else None
        for key, v, lo_open in (("ramp_time", ramp_time, True), ("rest_velocity", rest_velocity, False),
                                ("rest_error", rest_error, False)):
            if not (math.isfinite(v) and (v > 0 if lo_open else v >= 0)):
                raise GainError(f"gains.{key}: {v}; must be finite and {'> 0' if lo_open else '>= 0'}")
        if not (math.isfinite(initial_scale) and 0.0 < initial_scale <= 1.0):
            raise GainError(f"gains.initial_scale: {initial_scale}; must be in (0, 1]")
        self.ramp_time = float(ramp_time)
        self.initial_scale = float(initial_scale)
        self.rest_velocity = float(rest_velocity)
        self.rest_error = float(rest_error)
        n = self.n
        self.targets = GainSet.from_mapping(targets, n, self.joint_names)
        self.gains = self.targets.copy()
        self.rates = GainSet(n)
        self._start = np.zeros((4, n))
        self._delta = np.zeros((4, n))
        self._s = np.ones((4, n))
        self._active = np.zeros((4, n), dtype=bool)
        self.suspended = np.zeros((4, n), dtype=bool)
        self._K_flat = self.gains.array.reshape(-1)  # views
        self._rates_flat = self.rates.array.reshape(-1)
        self._susp_flat = self.suspended.reshape(-1)
        self._pending = False
        self._compact()
        self.released_total = 0.0
        self.suspended_updates = 0
        self._t_prev: float | None = None
        self._ramp_rate = 1.0 / self.ramp_time

    # ------------------------------------------------------------------ control
    def reset(self, t: float, initial: Mapping[str, Sequence[float]] | GainSet | None = None) -> None:
        """Start at time t with ``initial`` gains (default ``initial_scale * targets``) and
        ramp every gain below its target up to it (gains above their target drop at the
        first ``update``)."""
        init = (self.targets.array * self.initial_scale if initial is None
                else GainSet.from_mapping(initial, self.n, self.joint_names).array)
        self.gains.array[:] = init
        self.rates.array[:] = 0.0
        self._active[:] = False
        self._s[:] = 1.0
        self._compact()
        self.released_total = 0.0
        self.suspended_updates = 0
        self.suspended[:] = False
        self._t_prev = float(t)
        self._pending = True

    def set_targets(self, targets: Mapping[str, Sequence[float]], t: float | None = None) -> None:
        """New targets for some gains (model order), e.g. ``{"K_PJ": k}`` from the trigger.

        Applied at the next ``update``: gains above their new target drop at once (energy
        released reported), gains below it ramp up from their current value over
        ``ramp_time``. Unknown names raise ``KeyError``; bad values ``GainError``. Signs and
        the gain conditions are the caller's (``validate_gains``) to check beforehand.
        ``t`` is accepted for the interface's signature; timing comes from ``update``.
        """
        unknown = [k for k in targets if k not in GAIN_NAMES]
        if unknown:
            raise KeyError(f"unknown gain(s) {unknown}; known: {list(GAIN_NAMES)}")
        new = {k: _as_vector(v, self.n, f"gains.{k}", self.joint_names) for k, v in targets.items()}
        for k, v in new.items():
            self.targets.array[GAIN_NAMES.index(k)] = v
        self._pending = True

    def update(self, t: float, theta_E: np.ndarray, dtheta_E: np.ndarray, q_ES: np.ndarray
               ) -> tuple[GainSet, GainSet, float]:
        """Advance to time t; return (gains K(t), rates K'(t), released energy in J).

        theta_E = th_d - th, dtheta_E = th_d' - th', q_ES = a_vs q_d - q (model order).
        The returned GainSets are this schedule's own buffers (overwritten by the next call).
        """
        t = float(t)
        if not self._pending and not self.ramping:
            self._t_prev = t
            return self.gains, self.rates, 0.0
        if self._grouped and not self._pending and not self._g_held and self._groups_moving(t, theta_E, dtheta_E, q_ES):
            return self.gains, self.rates, 0.0
        dt = 0.0 if self._t_prev is None else t - self._t_prev
        self._t_prev = t
        Kf = self._K_flat
        if self.ramping and dt > 0.0:
            # advance the active ramps with the suspension decided at the previous update
            if self._grouped:
                self._advance_grouped(dt)
            elif self._ent is not None:
                self._advance_few(dt)
            else:
                sa = self._sa
                sa += self._allowed_a * (dt * self._ramp_rate)
                np.minimum(sa, 1.0, out=sa)
                Kf[self._idx] = self._start_a + self._delta_a * _h(sa)
                if sa.max() >= 1.0:  # some ramps done (ramps may finish at different times)
                    self._s.flat[self._idx] = sa
                    self._active.flat[self._idx[sa >= 1.0]] = False
                    self._compact()
        released = 0.0
        if self._pending:
            released = self._apply_targets(theta_E, q_ES)
            self._pending = False
        if not self.ramping:
            self.rates.array[:] = 0.0
            self.suspended[:] = False
            return self.gains, self.rates, released
        # suspension for the coming interval (Theorem 2 / V.C)
        if self._grouped:
            self._decide_grouped(theta_E, dtheta_E, q_ES)
            return self.gains, self.rates, released
        if self._ent is not None:
            self._decide_few(theta_E, dtheta_E, q_ES)
            return self.gains, self.rates, released
        allowed = self._allowed_a
        if float(np.abs(dtheta_E).max()) > self.rest_velocity:
            if self._any_held:
                allowed[:] = 1.0
                self.suspended[:] = False
                self._any_held = False
        else:
            col = self._col_a
            at_rest = (np.abs(theta_E[col]) <= self.rest_error) & (np.abs(q_ES[col]) <= self.rest_error)
            held = self._stiff_a & ~at_rest
            np.logical_not(held, out=self._allowed_bool)
            allowed[:] = self._allowed_bool
            self.suspended[:] = False
            self.suspended.flat[self._idx[held]] = True
            self._any_held = bool(held.any())
            if self._any_held:
                self.suspended_updates += 1
        sa = self._sa
        self._rates_flat[self._idx] = self._delta_a * _dh(sa) * allowed * self._ramp_rate
        return self.gains, self.rates, released

    # Grouped mode (the per-entry ramps of ``_ent`` with numpy whole-array updates): entries
    # with the same progress s and the same hold decision form a group (the bring-up ramp: one
    # group until a hold splits it); per step h(s) and h'(s) are computed once per group and the
    # (4, n) arrays K = start + delta h, K' = 30 delta u u / ramp_time (u = s - s^2) in a few
    # whole-array operations. Bit-identical to ``_advance_few`` / ``_decide_few`` (the same
    # floating-point operations per entry; test/test_umvic_fast.py). Group 0 is the inactive
    # entries (delta = 0, h = u = 0).
    def _group_init(self) -> None:
        self._grouped = self._ent is not None and bool(self._ent)
        if not self._grouped:
            return
        by_s: dict = {}
        for m, e in enumerate(self._ent):
            by_s.setdefault(e[5], []).append(m)
        self._g_s = [0.0] + list(by_s)
        self._g_ok = [True] * len(self._g_s)
        self._g_members = [[]] + list(by_s.values())
        self._g_cols = [self._stiff_cols(m) for m in self._g_members]
        self._g_held = False
        gmap = np.zeros(self._K_flat.size, dtype=np.intp)
        start = self.gains.array.copy()  # inactive entries: K + 0
        delta = np.zeros_like(start)
        for gi in range(1, len(self._g_s)):
            for m in self._g_members[gi]:
                e = self._ent[m]
                gmap[e[0]] = gi
                start.flat[e[0]] = e[3]
                delta.flat[e[0]] = e[4]
        self._gmap = gmap.reshape(start.shape)
        self._gmap2 = None  # see _groups_moving
        self._gstart, self._gdelta, self._gd30 = start, delta, delta * 30.0
        # scaling by a power of two is exact, so ((30 delta) u) u / T == ((30 delta / T) u) u bit for bit
        self._gd30r = self._gd30 * self._ramp_rate if math.frexp(self._ramp_rate)[0] == 0.5 else None

    def _stiff_cols(self, members) -> list:
        """Joints of the stiffness-gain entries among ``members`` (indices into ``_ent``)."""
        return sorted({self._ent[m][1] for m in members if self._ent[m][2]})

    def _groups_moving(self, t: float, theta_E, dtheta_E, q_ES) -> bool:
        """``update`` when no group is held and none finishes or starts holding in this step (the
        bring-up ramp while moving): the same operations as _advance_grouped + _decide_grouped
        with fewer Python steps and one gather. False (nothing changed) in any other case."""
        if self._t_prev is None:
            return False
        dt = t - self._t_prev
        xs = self._g_s[1:]
        if dt > 0.0:
            step = dt * self._ramp_rate
            xs = [x + step for x in xs]
            if max(xs) >= 1.0:
                return False
        if self._any_stiff and not _abs_max(dtheta_E) > self.rest_velocity:
            re = self.rest_error
            for cols in self._g_cols[1:]:
                for c in cols:
                    if not (abs(theta_E[c]) <= re and abs(q_ES[c]) <= re):
                        return False
        self._t_prev = t
        K, R = self.gains.array, self.rates.array
        if len(xs) == 1:  # scalars
            x = xs[0]
            if dt > 0.0:
                self._g_s[1] = x
                np.multiply(self._gdelta, x * x * x * (10.0 + x * (-15.0 + 6.0 * x)), out=K)
                K += self._gstart
            u = x - x * x
        else:
            self._g_s[1:] = xs
            G = len(self._g_s)
            if self._gmap2 is None or self._gmap2_G != G:  # groups changed: [gmap, gmap + G]
                self._gmap2, self._gmap2_G = np.stack([self._gmap, self._gmap + G]), G
            HU = np.array([0.0] + [x * x * x * (10.0 + x * (-15.0 + 6.0 * x)) for x in xs]
                          + [0.0] + [x - x * x for x in xs])[self._gmap2]
            if dt > 0.0:
                np.multiply(self._gdelta, HU[0], out=K)
                K += self._gstart
            u = HU[1]
        if self._gd30r is not None:  # 1 / ramp_time a power of two: (30 delta / T) u u, the same bits
            np.multiply(self._gd30r, u, out=R)
            R *= u
        else:
            np.multiply(self._gd30, u, out=R)  # group 0 (inactive): 0
            R *= u
            R *= self._ramp_rate
        return True

    def _group_sync(self) -> None:
        """Group progress and hold flags back into the entries."""
        ent = self._ent
        for gi in range(1, len(self._g_s)):
            x, ok = self._g_s[gi], self._g_ok[gi]
            for m in self._g_members[gi]:
                ent[m][5] = x
                ent[m][6] = ok

    def _advance_grouped(self, dt: float) -> None:
        step = dt * self._ramp_rate
        finished = False
        gs, ok = self._g_s, self._g_ok
        hs = [0.0]
        for gi in range(1, len(gs)):
            x = gs[gi]
            if ok[gi]:
                x += step
                if x >= 1.0:
                    x = 1.0
                    finished = True
                gs[gi] = x
            hs.append(x * x * x * (10.0 + x * (-15.0 + 6.0 * x)))
        K = self.gains.array
        np.multiply(self._gdelta, hs[1] if len(hs) == 2 else np.array(hs)[self._gmap], out=K)
        K += self._gstart
        if finished:
            self._end_finished_ramps()

    def _decide_grouped(self, theta_E, dtheta_E, q_ES) -> None:
        gs, ok = self._g_s, self._g_ok
        if not self._any_stiff or _abs_max(dtheta_E) > self.rest_velocity:  # moving
            if self._g_held:
                for gi in range(len(ok)):
                    ok[gi] = True
                self.suspended[:] = False
                self._g_held = False
        else:
            re, ent = self.rest_error, self._ent
            at_rest = [abs(a) <= re and abs(b) <= re for a, b in zip(theta_E.tolist(), q_ES.tolist())]
            held = False
            for gi in range(1, len(gs)):
                if all(at_rest[c] for c in self._g_cols[gi]):  # every entry of the group may ramp
                    ok[gi] = True
                    continue
                members = self._g_members[gi]
                oks = [(not ent[m][2]) or at_rest[ent[m][1]] for m in members]
                held = True
                if not any(oks):
                    ok[gi] = False
                    continue
                # split: the held entries form a new group (same s now, diverging from here)
                self._g_members[gi] = [m for m, o in zip(members, oks) if o]
                moved = [m for m, o in zip(members, oks) if not o]
                self._g_cols[gi] = self._stiff_cols(self._g_members[gi])
                ok[gi] = True
                gs.append(gs[gi])
                ok.append(False)
                self._g_members.append(moved)
                self._g_cols.append(self._stiff_cols(moved))
                self._gmap.flat[[ent[m][0] for m in moved]] = len(gs) - 1
            self.suspended[:] = False
            if held:
                Sf = self._susp_flat
                for gi in range(1, len(gs)):
                    if not ok[gi]:
                        for m in self._g_members[gi]:
                            Sf[ent[m][0]] = True
                self.suspended_updates += 1
            self._g_held = held
        us = [0.0]
        for gi in range(1, len(gs)):
            x = gs[gi]
            us.append(x - x * x if ok[gi] else 0.0)
        R = self.rates.array
        u = us[1] if len(us) == 2 else np.array(us)[self._gmap]
        np.multiply(self._gd30, u, out=R)  # group 0 (inactive) and held groups: 0
        R *= u
        R *= self._ramp_rate

    # few active ramps (e.g. a trigger restore of 2 joints): plain floats beat small-array numpy
    def _advance_few(self, dt: float) -> None:
        Kf = self._K_flat
        step = dt * self._ramp_rate
        finished = False
        for e in self._ent:  # e = [flat index, joint, stiffness gain?, start, delta, s, allowed]
            if e[6]:
                x = e[5] + step
                if x >= 1.0:
                    x = 1.0
                    finished = True
                e[5] = x
                Kf[e[0]] = e[3] + e[4] * (x * x * x * (10.0 + x * (-15.0 + 6.0 * x)))
        if finished:
            self._end_finished_ramps()

    def _end_finished_ramps(self) -> None:
        """Deactivate the per-entry ramps that reached s = 1 (ramps may finish at different times)."""
        self._sync_s()
        for e in self._ent:
            if e[5] >= 1.0:
                self._active.flat[e[0]] = False
        self._compact()

    def _decide_few(self, theta_E, dtheta_E, q_ES) -> None:
        Rf, Sf = self._rates_flat, self._susp_flat
        rate, re = self._ramp_rate, self.rest_error
        moving = float(np.abs(dtheta_E).max()) > self.rest_velocity if self._any_stiff else True
        held = False
        for e in self._ent:
            if moving or not e[2]:
                ok = True
            else:
                c = e[1]
                ok = abs(theta_E[c]) <= re and abs(q_ES[c]) <= re
            e[6] = ok
            Sf[e[0]] = not ok
            if ok:
                x = e[5]
                u = x - x * x
                Rf[e[0]] = e[4] * 30.0 * u * u * rate
            else:
                Rf[e[0]] = 0.0
                held = True
        if held:
            self.suspended_updates += 1

    def _sync_s(self) -> None:
        """Write the compact ramp progress back to the (4, n) array."""
        if self._grouped:
            self._group_sync()
        if self._ent is not None:
            for e in self._ent:
                self._s.flat[e[0]] = e[5]
        elif self._idx.size:
            self._s.flat[self._idx] = self._sa

    def _compact(self) -> None:
        """Rebuild the compact arrays of the active ramps (flat indices into the (4, n) arrays)."""
        idx = np.flatnonzero(self._active)
        self._idx = idx
        self._sa = self._s.flat[idx].copy()
        self._start_a = self._start.flat[idx].copy()
        self._delta_a = self._delta.flat[idx].copy()
        self._col_a = idx % self.n
        self._stiff_a = (idx // self.n == PM) | (idx // self.n == PJ)
        self._allowed_a = np.ones(idx.size)
        self._allowed_bool = np.ones(idx.size, dtype=bool)
        self._any_held = True  # force a refresh of ``suspended`` at the next decision
        self._rates_flat[:] = 0.0
        self.suspended[:] = False
        self.ramping = bool(idx.size)
        self._any_stiff = bool(self._stiff_a.any())
        self._ent = ([[int(i), int(i % self.n), bool(st), float(self._start.flat[i]), float(self._delta.flat[i]),
                       float(self._s.flat[i]), True] for i, st in zip(idx, self._stiff_a)]
                     if idx.size <= FEW_RAMPS else None)
        self._group_init()

    def _apply_targets(self, theta_E: np.ndarray, q_ES: np.ndarray) -> float:
        self._sync_s()
        K = self.gains.array
        T = self.targets.array
        down = K > T
        released = 0.0
        if down.any():
            dK = np.where(down, K - T, 0.0)
            released = 0.5 * float(dK[PM] @ (theta_E * theta_E) + dK[PJ] @ (q_ES * q_ES))
            K[down] = T[down]
            self.released_total += released
        # (re)start a ramp wherever the target is above the gain, unless one already heads there
        up = T > K
        same = self._active & np.isclose(self._start + self._delta, T, rtol=0.0, atol=1e-12)
        retarget = up & ~same
        if retarget.any():
            self._start[retarget] = K[retarget]
            self._delta[retarget] = T[retarget] - K[retarget]
            self._s[retarget] = 0.0
        self._active = up  # a ramp is active only while its target is above the gain
        self._compact()
        return released


# ------------------------------------------------------------------- validation
@dataclass
class GainReport:
    """Outcome of ``validate_gains`` (returned only when nothing was refused).

    label:          "nominal", "contact", ...
    conversion:     the mode checked
    warnings:       human-readable, each naming the joint and the numbers
    band:           per joint (lo, hi) of the K_PJ band of the paper's (29) or (31) at the given
                    K_PM (NaN when the mode has no band)
    c:              per joint hold stiffness (K_PM + K_PJ) / (1 + K_PM / K) (Nm/rad)
    gershgorin:     per joint max_q (-G_ii + sum_{j != i} |G_ij|) over the samples (Nm/rad)
    G_norm_max:     max_q ||G(q)||_2 over the samples (Nm/rad)
    lambda_min:     min over the samples of lambda_min(diag(c) + G(q)) (Nm/rad; NaN if not checked)
    lambda_min_q:   the pose where it occurs
    """

    label: str
    conversion: str
    warnings: list[str] = field(default_factory=list)
    band: np.ndarray | None = None
    c: np.ndarray | None = None
    gershgorin: np.ndarray | None = None
    G_norm_max: float = float("nan")
    lambda_min: float = float("nan")
    lambda_min_q: np.ndarray | None = None

    def summary(self) -> dict:
        """JSON-friendly numbers."""
        f = lambda a: None if a is None else np.asarray(a).tolist()  # noqa: E731
        return {"label": self.label, "conversion": self.conversion, "warnings": list(self.warnings),
                "band": f(self.band), "c": f(self.c), "gershgorin": f(self.gershgorin),
                "G_norm_max": self.G_norm_max, "lambda_min": self.lambda_min,
                "lambda_min_q": f(self.lambda_min_q)}


@dataclass(frozen=True)
class GravityGradientSamples:
    """G(q) at a fixed set of poses in the joint box (computed once per model)."""

    q: np.ndarray  # (N, n)
    G: np.ndarray  # (N, n, n), symmetrised
    gershgorin: np.ndarray  # (n,) max_q (-G_ii + sum_{j != i} |G_ij|)
    G_norm_max: float


_SAMPLES: "weakref.WeakKeyDictionary[object, GravityGradientSamples]" = weakref.WeakKeyDictionary()


def gravity_gradient_samples(model, n_random: int = 1000, seed: int = 0) -> GravityGradientSamples:
    """G(q) = dg/dq over the joint box: a 3-level grid (q_min, mid, q_max) on every joint whose
    axis moves gravity (all, for n <= 8) plus ``n_random`` uniform poses. Cached per model."""
    try:
        return _SAMPLES[model]
    except (KeyError, TypeError):
        pass
    n = model.n
    lo, hi = np.asarray(model.q_min, float), np.asarray(model.q_max, float)
    levels = np.stack([lo, 0.5 * (lo + hi), hi])  # (3, n)
    if n <= 8:
        idx = np.indices((3,) * n).reshape(n, -1).T  # (3^n, n)
        grid = levels[idx, np.arange(n)]
    else:
        grid = levels
    rng = np.random.default_rng(seed)
    qs = np.vstack([grid, lo + (hi - lo) * rng.random((n_random, n))])
    G = np.empty((len(qs), n, n))
    for k, q in enumerate(qs):
        G[k] = model.gravity_jacobian(q)
    G = 0.5 * (G + G.transpose(0, 2, 1))
    diag = np.diagonal(G, axis1=1, axis2=2)
    gersh = (np.abs(G).sum(axis=2) - np.abs(diag) - diag).max(axis=0)
    out = GravityGradientSamples(qs, G, gersh, float(np.linalg.norm(G, 2, axis=(1, 2)).max()))
    try:
        _SAMPLES[model] = out
    except TypeError:
        pass
    return out


def check_gain_values(gains: GainSet, joint_names: Sequence[str], *, label: str = "nominal",
                      allow_zero_K_PJ: bool = False, link_terms: bool = True) -> None:
    """Refuse non-finite gains, K_PM <= 0, K_PJ <= 0 (< 0 if ``allow_zero_K_PJ``), K_DM < 0,
    K_DJ < 0. With ``link_terms=False`` (motor_pd) K_PJ and K_DJ are unused and only need to be
    finite."""
    rules = [("K_PM", PM, 0.0, True), ("K_DM", DM, 0.0, False)]
    if link_terms:
        rules += [("K_PJ", PJ, 0.0, not allow_zero_K_PJ), ("K_DJ", DJ, 0.0, False)]
    a = gains.array
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        r, i = bad[0]
        raise GainError(f"{label} gains: {GAIN_NAMES[r]} of {joint_names[i]} = {a[r, i]} is not finite")
    for name, r, lo, strict in rules:
        row = a[r]
        badi = np.flatnonzero(row <= lo if strict else row < lo)
        if badi.size:
            i = int(badi[0])
            raise GainError(f"{label} gains: {name} of {joint_names[i]} = {row[i]:g}; must be "
                            f"{'>' if strict else '>='} {lo:g}")


def validate_gains(
    gains: Mapping[str, Sequence[float]] | GainSet,
    model,
    *,
    conversion: str = "simplified",
    label: str = "nominal",
    link_terms: bool = True,
    allow_zero_K_PJ: bool | None = None,
) -> GainReport:
    """Check a gain set (model order) for the given conversion; raise ``GainError`` if unsafe,
    else return the numbers and warnings (see the module docstring for which check is
    necessary and which is the paper's sufficient condition).

    conversion: "simplified" | "full_model" (hold-equilibrium check, band of T_M warned),
                "switching" (band of T_M warned), "linear_c0" (band of T_ML warned).
    link_terms: False for motor_pd (no K_PJ/K_DJ terms; hold stiffness uses K_PJ = 0).
    allow_zero_K_PJ: default True for label "contact", False otherwise.
    """
    names = tuple(model.joint_names)
    n = model.n
    gs = GainSet.from_mapping(gains, n, names)
    if allow_zero_K_PJ is None:
        allow_zero_K_PJ = label != "nominal"
    check_gain_values(gs, names, label=label, allow_zero_K_PJ=allow_zero_K_PJ, link_terms=link_terms)
    K = np.asarray(model.sea.K, float)
    K_PM = gs.K_PM
    K_PJ = gs.K_PJ if link_terms else np.zeros(n)
    rep = GainReport(label=label, conversion=conversion)

    # the paper's sufficient band (29) / (31), per joint: |K_PJ - K| < 2 sqrt(K * X)
    if link_terms and conversion in BAND_T_M_MODES + BAND_T_ML_MODES:
        X = K_PM if conversion in BAND_T_M_MODES else K_PM + K
        w = 2.0 * np.sqrt(K * X)
        rep.band = np.stack([K - w, K + w], axis=1)
        eq = "(29) T_M: 4 K K_PM > (K_PJ - K)^2" if conversion in BAND_T_M_MODES else \
            "(31) T_ML: 4 K (K_PM + K) > (K_PJ - K)^2"
        for i in range(n):
            if not (K[i] - w[i] < K_PJ[i] < K[i] + w[i]):
                rep.warnings.append(
                    f"{label} gains: K_PJ of {names[i]} = {K_PJ[i]:g} outside the paper's sufficient band "
                    f"{eq}: {K[i] - w[i]:.1f} < K_PJ < {K[i] + w[i]:.1f} (K = {K[i]:g}, K_PM = {K_PM[i]:g}); "
                    "sufficient, not necessary: accepted")

    samples = gravity_gradient_samples(model)
    c = (K_PM + K_PJ) / (1.0 + K_PM / K)
    rep.c = c
    rep.gershgorin = samples.gershgorin.copy()
    rep.G_norm_max = samples.G_norm_max
    if conversion in HOLD_EQUILIBRIUM_MODES or not link_terms:
        H = samples.G.copy()
        H[:, np.arange(n), np.arange(n)] += c
        lam, vec = np.linalg.eigh(H)
        k = int(np.argmin(lam[:, 0]))
        rep.lambda_min = float(lam[k, 0])
        rep.lambda_min_q = samples.q[k].copy()
        if rep.lambda_min <= 0.0:
            i = int(np.argmax(np.abs(vec[k][:, 0])))
            raise GainError(
                f"{label} gains: the hold equilibrium (I + K_PM K^-1)(g(q) - g(q_d)) = (K_PM + K_PJ) q_E is "
                f"unstable at q = {np.round(samples.q[k], 3).tolist()}: lambda_min(diag(c) + G(q)) = "
                f"{rep.lambda_min:.2f} Nm/rad <= 0, dominated by {names[i]} with c = (K_PM + K_PJ)/(1 + K_PM/K) "
                f"= ({K_PM[i]:g} + {K_PJ[i]:g})/(1 + {K_PM[i]:g}/{K[i]:g}) = {c[i]:.2f} Nm/rad against a gravity "
                f"gradient bound of {samples.gershgorin[i]:.2f} Nm/rad (max ||G|| = {samples.G_norm_max:.2f}); "
                f"raise K_PM or K_PJ of {names[i]}")
        for i in range(n):
            if c[i] <= samples.gershgorin[i]:
                rep.warnings.append(
                    f"{label} gains: {names[i]}: c = (K_PM + K_PJ)/(1 + K_PM/K) = {c[i]:.2f} Nm/rad <= its "
                    f"Gershgorin gravity-gradient bound {samples.gershgorin[i]:.2f} Nm/rad: uniqueness of the hold "
                    f"equilibrium rests on the sampled test (min eigenvalue {rep.lambda_min:.2f} Nm/rad)")
    return rep


def contact_gain_set(nominal: GainSet, joint_index: Sequence[int], K_PJ_contact: Sequence[float]) -> GainSet:
    """The nominal set with K_PJ replaced at the given (model) joint indices."""
    out = nominal.copy()
    out.K_PJ[np.asarray(joint_index, dtype=int)] = np.asarray(K_PJ_contact, float)
    return out


# ------------------------------------------------------------ config section
@dataclass(frozen=True)
class GainsConfig:
    """The validated ``gains`` section (arrays in model order)."""

    targets: GainSet
    ramp_time: float
    initial_scale: float
    rest_velocity: float
    rest_error: float

    def __getattr__(self, k):  # cfg.gains.K_PM etc.
        if k in GAIN_NAMES:
            return getattr(self.targets, k)
        raise AttributeError(k)

    def make_schedule(self, joint_names: Sequence[str]) -> GainSchedule:
        return GainSchedule(self.targets, self.ramp_time, joint_names=joint_names,
                            initial_scale=self.initial_scale, rest_velocity=self.rest_velocity,
                            rest_error=self.rest_error)


def _register_section() -> None:
    from umvic_ros.control.config import REQUIRED, Param, register_section

    def build(v, ctx) -> GainsConfig:
        targets = GainSet(np.stack([v[k] for k in GAIN_NAMES])).freeze()  # (GainSchedule copies it)
        return GainsConfig(targets, v.ramp_time, v.initial_scale, v.rest_velocity, v.rest_error)

    def check(cfg) -> list[str]:
        """The gain conditions of the configured controller and mode, nominal and contact sets."""
        ctrl = cfg.controller
        if ctrl not in ("umvic", "umvic_full_model", "motor_pd"):
            return []
        um = cfg.section("umvic")
        um_conv = um.get("conversion", "simplified") if isinstance(um, Mapping) else getattr(um, "conversion",
                                                                                           "simplified")
        conv = "full_model" if ctrl == "umvic_full_model" else str(um_conv)
        link = ctrl != "motor_pd"
        nominal = cfg.gains.targets
        reports = [validate_gains(nominal, cfg.model, conversion=conv, label="nominal", link_terms=link)]
        g = cfg.gains
        if g.initial_scale < 1.0:  # bring-up starts here (and ramps up): it must hold the arm too
            initial = GainSet(nominal.array * g.initial_scale)
            reports.append(validate_gains(initial, cfg.model, conversion=conv, label=f"initial (initial_scale = "
                                          f"{g.initial_scale:g} x nominal)", link_terms=link,
                                          allow_zero_K_PJ=False))
        trig = cfg.section("trigger")
        if link and getattr(trig, "enabled", False) and len(getattr(trig, "joints", ())):
            idx = [cfg.joint_names.index(j) for j in trig.joints]
            contact = contact_gain_set(nominal, idx, trig.K_PJ_contact)
            reports.append(validate_gains(contact, cfg.model, conversion=conv, label="contact", link_terms=link))
        cfg.reports["gains"] = reports
        return [w for r in reports for w in r.warnings]

    register_section(
        "gains",
        [
            Param("K_PM", "per_joint", REQUIRED, "motor position gain (eq. 5, K_PM th_E)", "Nm/rad",
                  lo=0.0, lo_open=True, hi=1e5),
            Param("K_DM", "per_joint", REQUIRED, "motor damping gain (K_DM th_E')", "Nms/rad", lo=0.0, hi=1e4),
            Param("K_PJ", "per_joint", REQUIRED, "link position gain (K_PJ q_ES)", "Nm/rad",
                  lo=0.0, lo_open=True, hi=1e5),
            Param("K_DJ", "per_joint", REQUIRED, "link damping gain (a_v1 K_DJ q_E')", "Nms/rad", lo=0.0, hi=1e4),
            Param("ramp_time", "float", 2.0, "duration of every gain increase ramp (bring-up and restores)", "s",
                  lo=0.0, lo_open=True, hi=600.0),
            Param("initial_scale", "float", 0.25, "gains start at initial_scale * targets at bring-up and ramp "
                  "in (the initial set is validated like the nominal one)", lo=0.0, lo_open=True, hi=1.0),
            Param("rest_velocity", "float", 0.01, "th_E' ~ 0 threshold (max over joints of |th_E'_i|) below "
                  "which K_PM/K_PJ ramps are suspended (Theorem 2)", "rad/s", lo=0.0, hi=10.0),
            Param("rest_error", "float", 2e-3, "a joint with |th_E_i|, |q_ES_i| <= rest_error may ramp at rest "
                  "(V.C)", "rad", lo=0.0, hi=1.0),
        ],
        build=build,
        check=check,
        owner="control/gains.py",
        description="UMVIC gains per joint and the gain rules (V.A-V.C)",
    )


_register_section()
