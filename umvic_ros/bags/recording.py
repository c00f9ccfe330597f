"""What the recorder writes and at which log time, decided on the CDR bytes (no rclpy).

Recording profiles (``PROFILES``, the recorder's ``--profile`` and ``umvic_experiment
--record-profile``):

* ``full``: every topic of :mod:`umvic_ros.runtime.topics`, every message (a lockstep run's
  every control step);
* ``lean`` (long experiments): the state (``joint_states``, ``motor_states``, ``wrench``), the
  stamped command (``torque_command_stamped``: the same torques as ``torque_command``, with the
  stamp of the state used), ``~/q_d`` (for the tracking error), ``~/gains``, ``~/energy`` and
  ``~/contact`` at ``LEAN_PERIOD_S`` (200 Hz: every 10th step at 2 kHz), ``/clock`` at
  ``LEAN_CLOCK_PERIOD_S``, and ``/diagnostics``, ``sim/events``, ``reference`` whole. Not
  recorded: ``torque_command``, ``~/theta_d``, ``~/tau_pss``, ``~/tau``, ``~/timing``,
  ``sim/truth``. Peaks between the kept samples are lost (the cumulative counters in ``~/energy``
  and ``~/contact`` are not).

Decimation (:class:`Decimator`) keeps the first message of each topic in each bin of its
period, binned by the message's stamp where it has one (JointState, WrenchStamped, Clock), else
by its log time: the controller stamps its signals with the stamp of the state it used, so every
decimated topic keeps the same control steps and q and q_d still pair by stamp.

Log time (:class:`LogTime`): ``receive``, the DDS receive time (wall clock; the default in
realtime); ``sim`` (the default in lockstep), the message's sim time, so that the bag's time
axis in PlotJuggler or Foxglove is sim time (a lockstep run is slower than real time; the bag
starts at t = 0, which Foxglove shows as 1970-01-01):

* JointState, WrenchStamped, Clock: the header stamp (``clock``), read from the CDR bytes;
* ``sim/truth``: its ``time`` element (the first one: ``TRUTH_TIME_INDEX``);
* ``torque_command`` (no header): the stamp of its stamped twin, the ``torque_command_stamped``
  with the same torques (the controller publishes the pair once per step; a command that comes
  before its twin is held until the twin comes). A command without a twin (a watchdog output
  of a stale state) is written at the latest sim time and counted (``unstamped_commands``);
* every other topic (diagnostics, events, reference): the latest sim time written so far.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass
from typing import Mapping, Sequence

from umvic_ros.runtime import topics as T

LOG_TIMES = ("sim", "receive")
#: period (s of sim time) of the lean profile's per-step topics: 200 Hz
LEAN_PERIOD_S = 0.005
#: period (s) of /clock in the lean profile: 10 Hz
LEAN_CLOCK_PERIOD_S = 0.1
#: the index of ``time`` in the sim/truth vector (umvic_ros/sim/truth.py TRUTH_LAYOUT, checked
#: by the tests; not imported: the simulator package needs MuJoCo, a robot PC's recorder not)
TRUTH_TIME_INDEX = 0
#: a message stamp this close below a bin edge counts into the next bin (ns): stamps are integer
#: ns of a float sim time, the bins must not depend on its last digit
BIN_TOLERANCE_NS = 1000
#: message types whose first field is a builtin_interfaces/Time (header.stamp or clock)
STAMP_FIRST = (T.JOINT_STATE, "geometry_msgs/msg/WrenchStamped", "rosgraph_msgs/msg/Clock")


@dataclass(frozen=True)
class RecordProfile:
    """A recording profile: ``periods`` maps each recorded topic to its decimation period (s;
    0: every message); None: every topic of ``topics.ALL_TOPICS``, every message."""

    name: str
    periods: Mapping[T.TopicSpec, float] | None
    doc: str

    def topics(self, specs: Sequence[T.TopicSpec] = T.ALL_TOPICS) -> tuple[T.TopicSpec, ...]:
        """The topics of ``specs`` this profile records, in ``specs`` order."""
        return tuple(specs) if self.periods is None else tuple(s for s in specs if s in self.periods)

    def period_s(self, spec: T.TopicSpec) -> float:
        """Decimation period (s) of ``spec`` (0: every message).

        Raises:
            KeyError: the profile does not record ``spec``.
        """
        return 0.0 if self.periods is None else float(self.periods[spec])


_LEAN = {spec: LEAN_PERIOD_S for spec in (T.JOINT_STATES, T.MOTOR_STATES, T.WRENCH, T.TORQUE_COMMAND_STAMPED,
                                           T.SIG_Q_D, T.SIG_GAINS, T.SIG_ENERGY, T.SIG_CONTACT)}
_LEAN.update({T.CLOCK: LEAN_CLOCK_PERIOD_S, T.DIAGNOSTICS: 0.0, T.SIM_EVENTS: 0.0, T.REFERENCE: 0.0})

PROFILES: dict[str, RecordProfile] = {
    "full": RecordProfile("full", None, "every topic, every message"),
    "lean": RecordProfile("lean", _LEAN, f"state, stamped command, q_d, gains, energy, contact at "
                                         f"{1 / LEAN_PERIOD_S:g} Hz; /clock at {1 / LEAN_CLOCK_PERIOD_S:g} Hz; "
                                         f"diagnostics, events, reference whole"),
}


def profile(name: str) -> RecordProfile:
    """The profile called ``name``.

    Raises:
        ValueError: no such profile (the message lists them).
    """
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"recording profile {name!r}: must be one of {sorted(PROFILES)}") from None


def cdr_stamp_ns(data: bytes | memoryview) -> int | None:
    """The builtin_interfaces/Time at the start of a little-endian CDR message (ns), else None."""
    if len(data) < 12 or data[0] != 0 or data[1] != 1:
        return None
    sec = int.from_bytes(data[4:8], "little", signed=True)
    return sec * 1_000_000_000 + int.from_bytes(data[8:12], "little")


def f64_array_block(data: bytes | memoryview) -> tuple[int, int] | None:
    """(byte offset, count) of the ``data`` doubles of a little-endian CDR
    std_msgs/Float64MultiArray (its layout's dims skipped), None if the bytes are not one."""
    if len(data) < 16 or data[0] != 0 or data[1] != 1:
        return None
    base, n = 4, len(data)

    def u32(p: int) -> int:
        return int.from_bytes(data[p:p + 4], "little")

    pos = base + 4
    for _ in range(u32(base)):
        if pos + 4 > n:
            return None
        pos += 4 + u32(pos)                       # label (length with its NUL, then the bytes)
        pos = base + ((pos - base + 3) & ~3) + 8  # align 4; size, stride
    pos += 4                                      # data_offset
    if pos + 4 > n:
        return None
    count = u32(pos)
    pos += 4
    if count:
        pos = base + ((pos - base + 7) & ~7)
    return (pos, count) if pos + 8 * count <= n else None


class Decimator:
    """Keeps the first message of each topic in each bin of its period (see the module
    docstring). ``periods_ns``: resolved topic name -> period (ns); a topic not in it, or with
    period 0, keeps every message."""

    def __init__(self, periods_ns: Mapping[str, int]):
        self.periods = {k: int(v) for k, v in periods_ns.items() if v > 0}
        self._last: dict[str, int] = {}

    def keep(self, topic: str, t_ns: int) -> bool:
        """Whether the message of ``topic`` at ``t_ns`` (its stamp, else its log time) is kept."""
        p = self.periods.get(topic)
        if p is None:
            return True
        b = (t_ns + BIN_TOLERANCE_NS) // p
        if self._last.get(topic) == b:
            return False
        self._last[topic] = b
        return True


class LogTime:
    """Log time and decimation time of each message (module docstring), in the order the
    messages were received per topic (the recorder's writer thread).

    Args:
        specs: the recorded topics.
        controller_node: the controller's node name (resolves ``~/`` names).
        log_time: ``sim`` or ``receive``.

    Raises:
        ValueError: another ``log_time``.
    """

    def __init__(self, specs: Sequence[T.TopicSpec], controller_node: str, log_time: str):
        if log_time not in LOG_TIMES:
            raise ValueError(f"log_time {log_time!r}: must be one of {LOG_TIMES}")
        self.sim = log_time == "sim"
        self.rule: dict[str, str] = {}
        for spec in specs:
            name = spec.resolved(controller_node)
            if spec.type_name in STAMP_FIRST:
                self.rule[name] = "stamp"
            elif spec == T.SIM_TRUTH:
                self.rule[name] = "truth"
            elif spec == T.TORQUE_COMMAND:
                self.rule[name] = "command"
            else:
                self.rule[name] = "latest"
        self.twin = T.TORQUE_COMMAND_STAMPED.resolved(controller_node)
        self.pair = self.sim and "command" in self.rule.values() and self.twin in self.rule
        self.latest = 0
        self.unstamped = 0
        self._twins: collections.deque = collections.deque()     # (stamp, effort bytes) not yet paired
        self._pending: collections.deque = collections.deque()   # commands waiting for their twin

    def take(self, topic: str, rx_ns: int, data) -> list[tuple[str, int, int, object]]:
        """``(topic, log time ns, decimation time ns, data)`` to write now: this message and any
        command it releases (none, when this is a command still waiting for its twin)."""
        rule = self.rule.get(topic, "latest")
        stamp = cdr_stamp_ns(data) if rule == "stamp" else None
        if not self.sim:
            return [(topic, rx_ns, rx_ns if stamp is None else stamp, data)]
        if rule == "command" and self.pair:
            self._pending.append((topic, data))
            return self._release()
        if rule == "truth":
            blk = f64_array_block(data)
            if blk is not None and blk[1] > TRUTH_TIME_INDEX:
                off = blk[0] + 8 * TRUTH_TIME_INDEX
                stamp = round(memoryview(data)[off:off + 8].cast("d")[0] * 1e9)
        t = self.latest if stamp is None else stamp
        self.latest = max(self.latest, t)
        out = [(topic, t, t, data)]
        if topic == self.twin and self.pair and stamp is not None:
            self._twins.append((stamp, bytes(data)))
            out += self._release()
        return out

    def _release(self) -> list[tuple[str, int, int, object]]:
        """Pair the held commands, oldest first, with the stamped twins (module docstring)."""
        out = []
        while self._pending and self._twins:
            topic, data = self._pending[0]
            blk = f64_array_block(data)
            stamp, twin = self._twins[0]
            if blk is not None and blk[1] and twin[-8 * blk[1]:] == bytes(data[blk[0]:blk[0] + 8 * blk[1]]):
                self._twins.popleft()
                t = stamp
            else:                         # not the next twin's torques: a command without a twin
                self.unstamped += 1
                t = self.latest
            self._pending.popleft()
            out.append((topic, t, t, data))
        return out

    def flush(self) -> list[tuple[str, int, int, object]]:
        """The commands still held (their twin never came), at the latest sim time; counted in
        ``unstamped``. Call once, after the last :meth:`take`."""
        out = [(topic, self.latest, self.latest, data) for topic, data in self._pending]
        self.unstamped += len(out)
        self._pending.clear()
        return out
