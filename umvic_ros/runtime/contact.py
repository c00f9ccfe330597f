"""The contact trigger's force input: the wrench topic or the momentum observer.

    sensing = ContactSensing(model, cfg)                       # cfg: umvic_ros.params.Config
    changed = sensing.from_topic(trigger, samples, t_of)       # wrench samples (stamp ns, (6,))
    changed = sensing.from_state(trigger, t, state, tau_s)     # every valid state
    # changed: hand trigger.targets() to the controller

``trigger.wrench_source: topic``: the trigger takes every wrench sample (a wrist sensor, or the
robot's endpoint estimate from the joint torques; the simulator's ``sensors.wrench_source``).
``observer``: the wrench topic is still read (and synchronised, ``loop.require_wrench``) but the
trigger takes, on every valid state, the hand wrench of the generalised-momentum observer
(``control/observer.py``) fed with the measured q, q', th' and the joint_states effort
K (th - q). The observer starts at the first valid state; a gap of more than 1 / K_O between
valid states restarts it there (``MomentumObserver.restarts``). Its cost per update (perf_counter
s, the last 4000) is kept in ``cost`` for the diagnostics.
"""

from __future__ import annotations

import time
from collections import deque
from typing import Callable, Iterable

import numpy as np

from umvic_ros.control.interface import MeasuredState
from umvic_ros.control.observer import MomentumObserver
from umvic_ros.control.trigger import ContactTrigger


class ContactSensing:
    """Feeds the ``ContactTrigger`` from the configured source (module docstring)."""

    def __init__(self, model, cfg) -> None:
        """Args: model: ``ArmModel``; cfg: the loaded parameters (``trigger.wrench_source`` and
        the ``observer`` section). Raises ValueError when the observer cannot be built."""
        self.source = cfg.trigger.wrench_source
        obs = cfg.section("observer")
        self.observer = MomentumObserver(model, obs) if self.source == "observer" else None
        self.cost: deque = deque(maxlen=4000)
        self._t: float | None = None

    def from_topic(self, trigger: ContactTrigger, samples: Iterable[tuple[int, np.ndarray]],
                   t_of: Callable[[int], float]) -> bool:
        """The queued wrench samples (stamp ns, wrench (6,)): to the trigger with the topic as
        source, dropped with the observer. Returns whether the contact state changed."""
        changed = False
        for stamp, w in samples:
            if self.observer is None:
                changed |= trigger.update(t_of(stamp), w)
        return changed

    def from_state(self, trigger: ContactTrigger, t: float, state: MeasuredState, tau_s: np.ndarray) -> bool:
        """One observer update on a valid state at time t (s; tau_s the joint_states effort,
        Nm) and its hand wrench to the trigger; nothing with the topic as source. Returns
        whether the contact state changed."""
        obs = self.observer
        if obs is None:
            return False
        t0 = time.perf_counter()
        dt = 0.0 if self._t is None else max(t - self._t, 0.0)  # the first update starts the observer
        self._t = t
        _, w = obs.update(dt, state.q, state.dq, tau_s, state.dtheta)
        self.cost.append(time.perf_counter() - t0)
        return trigger.update(t, w)

    def diagnostics(self) -> dict[str, str]:
        """{"wrench_source", and with the observer "observer_us_p50", "observer_us_p99",
        "observer_restarts"} as text."""
        out = {"wrench_source": self.source}
        if self.observer is not None:
            c = np.asarray(self.cost) * 1e6
            for p in (50, 99):
                out[f"observer_us_p{p}"] = f"{np.percentile(c, p):.1f}" if c.size else "nan"
            out["observer_restarts"] = str(self.observer.restarts)
        return out
