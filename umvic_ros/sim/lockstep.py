"""One control period of the simulator, as ``sea_arm_sim`` and the in-process harness run it.

    cycle = SimCycle(sim, faults=None, truth_decimation=1)
    st = cycle.state()            # the state at sim time S (sensors, applied torque, events, truth)
    ...                           # the controller computes a command from it
    cycle.apply(tau_model)        # one step with it (None or non-finite: zero torque, counted)

``state`` reads one sensor sample (a fresh one when faults may change it), applies the faults
to what is published, and says which state topics a dropout removes; ``events`` is the JSON of
``SeaArmSim.events()`` only when it changed; ``truth`` is the evaluation vector every
``truth_decimation``-th step (0: never). ``apply`` goes through the faults' command path
(dropped or delayed commands, the missing-command torque) before stepping the physics.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from umvic_ros.runtime.inputs import sec_to_ns
from umvic_ros.sim.truth import truth_vector


@dataclass
class CycleState:
    """The state of one period: sim time (s) and stamp (ns), the sensor sample, the motor torque
    applied in the last step, the topics a dropout removes, events JSON (None: unchanged)."""

    time: float
    stamp_ns: int
    sensors: object
    tau_applied: np.ndarray
    dropped: tuple = ()
    events: str | None = None


class SimCycle:
    """The lockstep cycle of a ``SeaArmSim`` (module docstring)."""

    def __init__(self, sim, faults=None, truth_decimation: int = 1):
        """Args: sim: ``SeaArmSim``; faults: ``faults.FaultInjector`` or None; truth_decimation: steps per truth vector."""
        self.sim = sim
        self.faults = faults
        self.truth_decimation = int(truth_decimation)
        self.steps = 0
        self.bad_commands = 0
        self._events_dict = None
        self._events_json = None
        self._zeros = np.zeros(sim.n)

    def state(self) -> CycleState:
        """Sensors, faults on what is published, events (module docstring)."""
        sim, faults = self.sim, self.faults
        s = sim.sensors(fresh=faults is not None)
        dropped = ()
        if faults is not None:  # the arrays of a fresh sample are ours to change
            dropped = faults.apply_state(sim.steps, {"q": s.q, "dq": s.dq, "theta": s.theta, "dtheta": s.dtheta,
                                                     "tau_s": s.tau_s, "wrench": s.wrench})
        t = sim.time
        return CycleState(t, sec_to_ns(t), s, getattr(sim, "tau_applied", self._zeros), tuple(dropped),
                          self.events())

    def events(self) -> str | None:
        """``{"time": t, **events}`` as JSON when the events changed since the last call, else None."""
        ev = self.sim.events()
        if ev == self._events_dict:  # equal events serialise equally: no JSON per unchanged step
            return None
        self._events_dict = ev
        ej = json.dumps(ev, sort_keys=True, default=float)
        if ej == self._events_json:
            return None
        self._events_json = ej
        return json.dumps({"time": self.sim.time, **ev}, sort_keys=True, default=float)

    def truth_due(self) -> bool:
        """Whether this step carries a truth vector."""
        return self.truth_decimation > 0 and self.steps % self.truth_decimation == 0

    def truth(self) -> np.ndarray:
        """The evaluation vector of the present state (``sim/truth.py``)."""
        return truth_vector(self.sim.truth())

    def truth_into(self, row: np.ndarray) -> np.ndarray:
        """``truth()`` written into ``row`` (``TRUTH_SIZE`` values; ``SeaArmSim.truth_into``)."""
        return self.sim.truth_into(row)

    def apply(self, tau_model: np.ndarray | None, missing: bool = False) -> None:
        """One physics step with the command (model order). A command that is None or not finite
        is not applied (zero torque, ``bad_commands``); ``missing``: none came (a dropout, or a
        command the faults dropped): the faults' missing-command torque."""
        if not missing and (tau_model is None or not np.isfinite(tau_model).all()):
            self.bad_commands += 1
            tau_model = self._zeros
        if self.faults is not None:
            tau_model = self.faults.apply_command(self.sim.steps, None if missing else tau_model)
        if tau_model is None:
            tau_model = self._zeros
        self.sim.step(tau_model)
        self.steps += 1
