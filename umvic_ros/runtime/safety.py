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
        if (c != tau).any():
            self.saturations += 1
        if self.tau_prev is not None:
            if dt <= 0.0:
                dt = self.nominal_dt
            step = self.rate_max * dt
            r = _clip(c, self.tau_prev - step, self.tau_prev + step)
            if (r != c).any():
                self.rate_limited += 1
            c = _clip(r, neg, lim)
        self.tau_prev = c
        return c


class SafetyStates:
    """The RUN / HOLD / TERMINAL machine (module docstring). The hold time runs on the state
    stamps when driven by messages (deterministic in lockstep) and on the wall clock when driven
    by the watchdog or the timer."""

    def __init__(self, count):
        """Args: count: ``count(kind)`` of the loop's counters (safety.holds, safety.terminal)."""
        self.count = count
        self.state = START
        self.hold_start_t: float | None = None
        self.hold_start_wall: int | None = None

    def enter_hold(self, t: float, wall_ns: int | None, recv_ns: int | None, hold_time: float) -> str:
        """An invalid or stale step at time t (s): RUN -> HOLD, HOLD -> TERMINAL after
        ``hold_time``. ``wall_ns``: the wall time when driven by the watchdog or the timer (None
        when driven by a message, received at ``recv_ns``). Returns the state."""
        if self.state == RUN:
            self.state = HOLD
            self.hold_start_t = t
            self.hold_start_wall = wall_ns if wall_ns is not None else recv_ns
            self.count("safety.holds")
        if self.state == HOLD:
            if wall_ns is not None and self.hold_start_wall is not None:
                elapsed = (wall_ns - self.hold_start_wall) * 1e-9
            else:
                elapsed = t - self.hold_start_t if self.hold_start_t is not None else 0.0
            if elapsed >= hold_time - 1e-12:
                self.state = TERMINAL
                self.count("safety.terminal")
        return self.state

    def run(self) -> None:
        """The law (re)starts: RUN, hold timers cleared."""
        self.state = RUN
        self.hold_start_t = None
        self.hold_start_wall = None
