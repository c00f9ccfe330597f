"""Progress lines of long runs: how far, how fast, when done (``umvic_experiment``, ``make demo``,
``umvic_report``).

:class:`Progress` turns "done so far" (sim time, or jobs) into a line every ``every_s`` wall
seconds: the amount done of the total, the rate (for sim time: the real-time factor, sim s per
wall s) and the time left at that rate (ETA). The clock is injectable (``now``) so that the
numbers are tested without waiting.
"""

from __future__ import annotations

import time
from typing import Callable

#: seconds between two progress lines of a run
PROGRESS_EVERY_S = 5.0


def duration_text(seconds: float | None) -> str:
    """``seconds`` as ``"42 s"``, ``"3 min 05 s"`` or ``"1 h 02 min"``; ``"?"`` for None."""
    if seconds is None:
        return "?"
    s = max(0, int(round(seconds)))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


class Progress:
    """Rate and time left of something that advances to ``total`` (module docstring).

    Args:
        total: the amount at the end (sim s, jobs).
        every_s: wall seconds between two lines of :meth:`line` (0: every call).
        now: the wall clock (s), ``time.monotonic`` by default.
    """

    def __init__(self, total: float, every_s: float = PROGRESS_EVERY_S, now: Callable[[], float] = time.monotonic):
        self.total = float(total)
        self.every_s = float(every_s)
        self.now = now
        self.t0 = now()
        self._first: tuple[float, float] | None = None   # (wall, done) of the first advance seen
        self._last_line = self.t0

    def observe(self, done: float) -> None:
        """Note the amount done now (the rate is measured from the first advance above 0)."""
        if self._first is None and done > 0:
            self._first = (self.now(), float(done))

    def rate(self, done: float) -> float | None:
        """Amount per wall second from the first advance seen to ``done`` now (None before)."""
        self.observe(done)
        if self._first is None:
            return None
        dt = self.now() - self._first[0]
        return (done - self._first[1]) / dt if dt > 0 and done > self._first[1] else None

    def eta_s(self, done: float) -> float | None:
        """Wall seconds left at :meth:`rate` (None while the rate is unknown)."""
        r = self.rate(done)
        return None if r is None or r <= 0 else max(0.0, self.total - done) / r

    def due(self) -> bool:
        """Whether ``every_s`` has passed since the last line (then the next line is due)."""
        t = self.now()
        if t - self._last_line >= self.every_s:
            self._last_line = t
            return True
        return False

    def sim_line(self, sim_s: float) -> str:
        """``"sim 3.2 / 11.5 s, 0.31x real time, ETA 27 s"`` for ``sim_s`` of sim time done."""
        r = self.rate(sim_s)
        rtf = "?" if r is None else f"{r:.2g}"
        return f"sim {sim_s:.1f} / {self.total:g} s, {rtf}x real time, ETA {duration_text(self.eta_s(sim_s))}"

    def jobs_eta_s(self, done: int) -> float | None:
        """Wall seconds left for ``total - done`` jobs at the mean wall time per job so far
        (elapsed / done; with parallel workers that mean already divides by them)."""
        if done <= 0:
            return None
        return (self.now() - self.t0) / done * max(0.0, self.total - done)
