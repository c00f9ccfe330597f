"""Per-step records of the simulator's realtime loop (for ``umvic_bench loop``), ROS-free."""

from __future__ import annotations

import numpy as np


class StepTelemetry:
    """Per-step records of the realtime loop in preallocated arrays (``capacity`` steps; later
    steps are counted in ``overflow``, not recorded). Index k = sim step number: state k is the
    state after k steps, step k applies a torque to state k and yields state k+1. Times are
    ``time.monotonic_ns()`` (CLOCK_MONOTONIC: one clock for every process of the machine);
    -1 = none.

    ``deadline[k]`` the slot deadline step k waited for; ``start[k]`` when it began (after the
    wait); ``end[k]`` when its physics and the publication of state k+1 were done; ``cmd[k]``
    the state index (stamp) the torque applied in step k was computed from (-1: no stamped
    command yet, or an unstamped one); ``pub[k]`` when state k was handed to the
    ``joint_states`` publisher (the last of the state topics); ``rx[k]`` when the first stamped
    command computed from state k arrived.
    """

    FIELDS = ("deadline", "start", "end", "cmd", "pub", "rx")

    def __init__(self, capacity: int, dt_ns: int):
        """Args: capacity: steps recorded; dt_ns: the control period (ns)."""
        self.capacity = int(capacity)
        self.dt_ns = int(dt_ns)
        for f in self.FIELDS:
            setattr(self, f, np.full(self.capacity, -1, dtype=np.int64))
        self.overflow = 0
        self.loop_cpu_ns = 0  # CPU time of the loop thread (time.thread_time_ns), kept up to date

    def index(self, stamp_ns: int) -> int:
        """State index of a stamp (sim time k * control_dt, rounded to ns)."""
        return (stamp_ns + self.dt_ns // 2) // self.dt_ns

    def save(self, path: str, **extra) -> None:
        """Write the recorded steps (and ``extra`` arrays) to ``path`` (.npz)."""
        n = int(np.max(np.flatnonzero(self.start >= 0), initial=-1)) + 2  # steps + the last state
        n = min(n, self.capacity)
        np.savez(path, dt_ns=self.dt_ns, overflow=self.overflow,
                 **{f: getattr(self, f)[:n] for f in self.FIELDS}, **extra)
