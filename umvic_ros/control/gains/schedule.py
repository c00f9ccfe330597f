"""UMVIC gain rules (paper V.A-V.C, eq. 38): the schedule of the gains and the ``gains`` section.

Schedule (``GainSchedule``):
* Increases ramp from the current value to the target along the quintic smoothstep
  ``K = K0 + (K1 - K0) h(s)``, ``h(s) = 10 s^3 - 15 s^4 + 6 s^5``, ``s' = 1 / ramp_time``: K is C2
  in time and ``K' = (K1 - K0) h'(s) s'`` is known exactly, as the law's eq. (38) needs,
  ``p_sse = p_ss - 0.5 th_E^T K_PM' th_E - 0.5 q_ES^T K_PJ' q_ES``.
* Ramps of the stiffness gains K_PM, K_PJ are *suspended* (s' = 0, K' = 0) while th_E' ~ 0
  (Theorem 2: the PSS can only deliver power through th_e'), i.e. while
  ``max_i |th_E'_i| <= rest_velocity``, except on a joint where also |th_E_i| <= rest_error and
  |q_ES_i| <= rest_error (V.C: "if th_E' = 0 and q_ES = th_E = 0, then even impedance increases
  are permitted": gains can be raised at rest after homing, a ramp then injecting at most
  0.5 dK rest_error^2 per joint; per joint as the residual terms of (37)/(40)). K_DM, K_DJ are
  not in V: their ramps are never suspended (ramped for a smooth torque only).
* Decreases are abrupt (the paper drops gains "abruptly" on contact), applied at the next
  ``update``, which returns the energy they remove from V (13), for the law's ledger (J, >= 0):
  ``released = 0.5 sum_i (K_PM_old - K_PM_new)_i th_E_i^2 + 0.5 sum_i (K_PJ_old - K_PJ_new)_i q_ES_i^2``.

Timing: ``update(t, ...)`` advances the ramps over [t_prev, t] with the suspension decided at
t_prev, applies pending decreases, decides the suspension for the coming interval from the state
at t and returns K(t), K'(t): K(t_next) - K(t) ~= K'(t) (t_next - t) under the zero-order hold.
With no active ramp and no pending target it returns the same preallocated objects at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from umvic_ros.control.gains.gainset import GAIN_NAMES, PJ, PM, GainError, GainSet, gain_vector

#: at most this many active ramps are advanced with plain floats, more with numpy arrays
FEW_RAMPS = 32


# ------------------------------------------------------------------ smoothstep ramp
def _h(s):
    """Quintic smoothstep h(s) = 10 s^3 - 15 s^4 + 6 s^5 (h(0)=0, h(1)=1, h', h'' = 0 at ends)."""
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def _abs_max(a: np.ndarray) -> float:
    """max_i |a_i| as ``float(np.abs(a).max())`` (NaN if any is NaN), with Python floats."""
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

        sched = GainSchedule(targets, 2.0, initial_scale=0.25, rest_velocity=0.01, rest_error=2e-3,
                             joint_names=model.joint_names)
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

    Attributes (read-only views): ``gains``, ``rates`` (K'), ``targets`` (GainSet),
    ``released_total`` (J), ``suspended`` ((4, n) bool: held in the last update), ``ramping``
    (any ramp unfinished), ``suspended_updates`` (updates in which some ramp was held).
    """

    def __init__(
        self,
        targets: Mapping[str, Sequence[float]] | GainSet,
        ramp_time: float,
        *,
        initial_scale: float,
        rest_velocity: float,
        rest_error: float,
        joint_names: Sequence[str] | None = None,
        n: int | None = None,
    ) -> None:
        """Arguments as in the class docstring; ``n`` (or ``joint_names``) gives the joint count.
        Raises ``GainError`` for a non-finite or out-of-range value."""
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
        the gain conditions are the caller's to check (``validate_gains``). ``t`` is unused
        (the interface's signature); timing comes from ``update``.
        """
        unknown = [k for k in targets if k not in GAIN_NAMES]
        if unknown:
            raise KeyError(f"unknown gain(s) {unknown}; known: {list(GAIN_NAMES)}")
        new = {k: gain_vector(v, self.n, f"gains.{k}", self.joint_names) for k, v in targets.items()}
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

    # Grouped mode: entries of ``_ent`` with the same progress s and hold decision form a group
    # (the bring-up ramp: one group until a hold splits it); h(s), h'(s) once per group, then
    # K = start + delta h, K' = 30 delta u u / ramp_time (u = s - s^2) as whole-array operations,
    # bit-identical to ``_advance_few`` / ``_decide_few`` (test/test_umvic_fast.py). Group 0: the
    # inactive entries (delta = 0, h = u = 0).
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
        delta = np.zeros_like(start)  # the entries (in _idx order): their group, start, delta at once
        gmap[self._idx] = [self._g_s.index(e[5], 1) for e in self._ent] if len(by_s) > 1 else 1
        start.reshape(-1)[self._idx] = self._start_a
        delta.reshape(-1)[self._idx] = self._delta_a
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
                ok[:] = [True] * len(ok)
                self.suspended[:] = False
                self._g_held = False
        else:
            re, ent = self.rest_error, self._ent
            at_rest = [abs(a) <= re and abs(b) <= re for a, b in zip(theta_E.tolist(), q_ES.tolist())]
            held = False
            for gi in range(1, len(gs)):
                for c in self._g_cols[gi]:
                    if not at_rest[c]:
                        break
                else:  # every entry of the group may ramp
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
            if self._ent:
                self._s.reshape(-1)[self._idx] = [e[5] for e in self._ent]  # _ent is in _idx order
        elif self._idx.size:
            self._s.flat[self._idx] = self._sa

    def _compact(self) -> None:
        """Rebuild the compact arrays of the active ramps (flat indices into the (4, n) arrays)."""
        idx = np.flatnonzero(self._active)
        self._idx = idx
        self._sa = self._s.reshape(-1)[idx]  # fancy indexing: copies
        self._start_a = self._start.reshape(-1)[idx]
        self._delta_a = self._delta.reshape(-1)[idx]
        self._col_a = idx % self.n
        self._stiff_a = (idx // self.n == PM) | (idx // self.n == PJ)
        self._allowed_a, self._allowed_bool = np.ones(idx.size), np.ones(idx.size, dtype=bool)
        self._any_held = True  # force a refresh of ``suspended`` at the next decision
        self._rates_flat[:] = 0.0
        self.suspended[:] = False
        self.ramping = bool(idx.size)
        self._any_stiff = bool(self._stiff_a.any())
        # e = [flat index, joint, stiffness gain?, start, delta, s, allowed], built from the
        # compact arrays as Python scalars (the same values as element-wise indexing)
        self._ent = ([list(e) + [True] for e in zip(idx.tolist(), self._col_a.tolist(), self._stiff_a.tolist(),
                                                    self._start_a.tolist(), self._delta_a.tolist(), self._sa.tolist())]
                     if idx.size <= FEW_RAMPS else None)
        self._group_init()

    def _apply_targets(self, theta_E: np.ndarray, q_ES: np.ndarray) -> float:
        self._sync_s()
        K, T = self.gains.array, self.targets.array
        down = K > T
        released = 0.0
        if down.any():
            dK = np.where(down, K - T, 0.0)
            released = 0.5 * float(dK[PM] @ (theta_E * theta_E) + dK[PJ] @ (q_ES * q_ES))
            K[down] = T[down]
            self.released_total += released
        # (re)start a ramp wherever the target is above the gain, unless one already heads there
        up = T > K
        # np.isclose(start + delta, T, rtol=0, atol=1e-12) for finite gains (the targets are validated finite)
        same = self._active & (np.abs(self._start + self._delta - T) <= 1e-12)
        retarget = up & ~same
        if retarget.any():
            self._start[retarget] = K[retarget]
            self._delta[retarget] = T[retarget] - K[retarget]
            self._s[retarget] = 0.0
        self._active = up  # a ramp is active only while its target is above the gain
        self._compact()
        return released


# ------------------------------------------------------------ config section
@dataclass(frozen=True)
class GainsConfig:
    """The validated ``gains`` section: ``targets`` (frozen GainSet, model order), ramp_time (s),
    initial_scale, rest_velocity (rad/s), rest_error (rad); see ``GainSchedule``."""

    targets: GainSet
    ramp_time: float
    initial_scale: float
    rest_velocity: float
    rest_error: float

    def __getattr__(self, k):
        """``cfg.gains.K_PM`` etc.: the target arrays."""
        if k in GAIN_NAMES:
            return getattr(self.targets, k)
        raise AttributeError(k)

    def make_schedule(self, joint_names: Sequence[str]) -> GainSchedule:
        """A new ``GainSchedule`` over these targets and rules."""
        return GainSchedule(self.targets, self.ramp_time, joint_names=joint_names,
                            initial_scale=self.initial_scale, rest_velocity=self.rest_velocity,
                            rest_error=self.rest_error)
