"""What stands between the law and the motors: the torque limiter and the safe-behaviour states.

States of the loop:

    START     no valid state yet (nothing is published)
    RUN       the law commands
    HOLD      invalid or stale state: command g(q_last) (the gravity torque of the last valid
              pose) for at most ``safety.hold_time`` s
    TERMINAL  after the hold: ``safety.terminal_action`` ``zero`` (publish zero torque) or
              ``stop`` (publish nothing; for drivers with their own command timeout)

Every published torque passes ``TorqueLimiter.limit``: clamped to the torque limit and changed by
at most ``torque_rate_max * dt`` from the previous command (Nm, Nm/s), then clamped again.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

RUN, HOLD, TERMINAL, START = "run", "hold", "terminal", "start"
#: the ~/timing ``mode_code`` of each state (3: shadow, 4: held by the ~/hold service)
MODE_CODE = {RUN: 0, HOLD: 1, TERMINAL: 2, START: 2}

#: the ufunc np.clip calls (np.clip adds ~1.5 us of argument handling per call)
_clip = getattr(getattr(np, "_core", None), "umath", np).clip


class TorqueLimiter:
    """Clamp and rate limit, per joint (model order). ``tau_prev`` is the last command (None
    before the first: the rate limit then starts from the first value it is given)."""

    def __init__(self, limit: np.ndarray, rate_max: float, nominal_dt: float):
        """Args: limit: (n,) Nm (> 0); rate_max: Nm/s; nominal_dt: s, the dt used when the given dt <= 0."""
        self.set_limits(limit, rate_max)
        self.nominal_dt = float(nominal_dt)
        self.tau_prev: np.ndarray | None = None
        self.saturations = 0
        self.rate_limited = 0

    def set_limits(self, limit: np.ndarray, rate_max: float) -> None:
        """New clamp ``limit`` (n,) Nm and rate ``rate_max`` Nm/s (a runtime update)."""
        self.lim = np.asarray(limit, dtype=float)
        self.neg_lim = -self.lim
        self.rate_max = float(rate_max)

    def limit(self, tau: np.ndarray, dt: float) -> np.ndarray:
        """Clamp ``tau`` to the limit, then its change from the previous command to
        ``rate_max * dt`` (dt <= 0 counts as ``nominal_dt``); counts clamps and rate limits."""
        lim, neg = self.lim, self.neg_lim
        c = _clip(tau, neg, lim)
        # equal bytes are equal values: the element-wise comparison only when the bytes differ
        if c.tobytes() != tau.tobytes() and (c != tau).any():
            self.saturations += 1
        tp = self.tau_prev
        if tp is not None:
            if dt <= 0.0:
                dt = self.nominal_dt
            step = self.rate_max * dt
            r = _clip(c, tp - step, tp + step)
            if r.tobytes() != c.tobytes() and (r != c).any():
                self.rate_limited += 1
            c = _clip(r, neg, lim)
        self.tau_prev = c
        return c


@dataclass(frozen=True)
class Transition:
    """One change of the safety state: ``old`` -> ``new`` at loop time ``t`` (s; None when not
    known), with the ``reason`` the loop gave ("" when none)."""

    old: str
    new: str
    t: float | None
    reason: str


class SafetyStates:
    """The RUN / HOLD / TERMINAL machine (module docstring). The hold time runs on the state
    stamps when driven by messages (deterministic in lockstep) and on the wall clock when driven
    by the watchdog or the timer. Every change of ``state`` is kept in ``transitions`` (the
    last ``TRANSITIONS_KEPT``) and counted in ``transition_count``, for the node's log."""

    TRANSITIONS_KEPT = 100

    def __init__(self, count):
        """Args: count: ``count(kind)`` of the loop's counters (safety.holds, safety.terminal)."""
        self.count = count
        self._state = START
        self.transitions: deque[Transition] = deque(maxlen=self.TRANSITIONS_KEPT)
        self.transition_count = 0
        self.hold_start_t: float | None = None
        self.hold_start_wall: int | None = None

    @property
    def state(self) -> str:
        """START, RUN, HOLD or TERMINAL; setting it records the transition (no reason)."""
        return self._state

    @state.setter
    def state(self, new: str) -> None:
        self._set(new, None, "")

    def _set(self, new: str, t: float | None, reason: str) -> None:
        if new != self._state:
            self.transitions.append(Transition(self._state, new, t, reason))
            self.transition_count += 1
            self._state = new

    def enter_hold(self, t: float, wall_ns: int | None, recv_ns: int | None, hold_time: float,
                   reason: str = "") -> str:
        """An invalid or stale step at time t (s): RUN -> HOLD, HOLD -> TERMINAL after
        ``hold_time``. ``wall_ns``: the wall time when driven by the watchdog or the timer (None
        when driven by a message, received at ``recv_ns``); ``reason``: why (for the
        transition record). Returns the state."""
        if self._state == RUN:
            self._set(HOLD, t, reason)
            self.hold_start_t = t
            self.hold_start_wall = wall_ns if wall_ns is not None else recv_ns
            self.count("safety.holds")
        if self._state == HOLD:
            if wall_ns is not None and self.hold_start_wall is not None:
                elapsed = (wall_ns - self.hold_start_wall) * 1e-9
            else:
                elapsed = t - self.hold_start_t if self.hold_start_t is not None else 0.0
            if elapsed >= hold_time - 1e-12:
                self._set(TERMINAL, t, f"{elapsed:.3f} s in HOLD (safety.hold_time {hold_time:g} s)"
                          + (f"; {reason}" if reason else ""))
                self.count("safety.terminal")
        return self._state

    def run(self, t: float | None = None) -> None:
        """The law (re)starts at loop time ``t`` (s): RUN, hold timers cleared."""
        self._set(RUN, t, "")
        self.hold_start_t = None
        self.hold_start_wall = None


def ramp_to_zero(limiter: TorqueLimiter, dt: float) -> list[np.ndarray]:
    """The commands (model order, Nm) that take the last command ``limiter.tau_prev`` to zero as
    fast as the rate limit allows, one per ``dt`` s (the last one all zero); [] before any
    command. Each goes through ``limiter.limit``, so ``tau_prev`` ends at zero."""
    if limiter.tau_prev is None:
        return []
    zero = np.zeros_like(limiter.tau_prev)
    out = []
    while True:
        tau = limiter.limit(zero, dt)
        out.append(tau.copy())
        if not tau.any():
            return out
