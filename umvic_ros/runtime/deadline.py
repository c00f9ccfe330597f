"""A loop on absolute deadlines (the controller's timer mode), without ROS.

    run_on_deadlines(period_ns, running, step, telemetry)

Each cycle waits for its deadline (sleeps until 0.1 ms before it when more than 0.15 ms are
left, then busy-waits), calls ``step()``, and moves the deadline on by one period. A step that
ends after the next deadline misses it: the missed slots are counted in ``telemetry.missed``
and skipped (not caught up); ``telemetry.cycles`` counts the steps.
"""

from __future__ import annotations

import time
from typing import Callable

#: ns: sleep until this long before a deadline (then busy-wait), when more than SLEEP_ABOVE_NS are left
WAKE_EARLY_NS = 100_000
SLEEP_ABOVE_NS = 150_000


def run_on_deadlines(period_ns: int, running: Callable[[], bool], step: Callable[[], None], telemetry) -> None:
    """Call ``step()`` once per ``period_ns`` on absolute deadlines while ``running()`` (module
    docstring); ``telemetry``: a ``runtime.telemetry.Telemetry`` (cycles, missed). Exceptions
    of ``step`` propagate (the caller decides)."""
    deadline = time.monotonic_ns() + period_ns
    while running():
        now = time.monotonic_ns()
        if now < deadline:
            rem = deadline - now
            if rem > SLEEP_ABOVE_NS:
                time.sleep((rem - WAKE_EARLY_NS) * 1e-9)
            while time.monotonic_ns() < deadline:
                pass
        telemetry.cycles += 1
        step()
        deadline += period_ns
        late = time.monotonic_ns() - deadline
        if late > 0:  # this step ended after the next deadline: missed
            missed = late // period_ns + 1
            telemetry.missed += int(missed)
            deadline += missed * period_ns


__all__ = ["run_on_deadlines"]
