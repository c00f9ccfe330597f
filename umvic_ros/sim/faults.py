"""Fault injection between the simulator and a controller, ROS-free.

The physics is never touched: faults change what the controller is SENT (state messages) and
what the plant is GIVEN (motor commands). The sim node applies a ``FaultInjector`` to every
published state and every received command (``umvic_ros.nodes.sim_node``, parameter
``faults`` = YAML text or ``faults_file`` = path); in-process loops call the same two methods.

Everything is in steps of ``control_dt``: a state and a command belong to step
``k = round(t / control_dt)``. A fault is active in the steps ``k`` with
``start <= k * dt < start + duration`` (at least one step). Deterministic: the same spec and
seed give the same faults, noise and spikes, step by step.

YAML (every key optional; unknown keys, kinds, signals, joints, topics or bad numbers are
refused with ``FaultSpecError`` naming the key)::

    seed: 3                  # RNG of random events, noise, spike directions (default: the sim seed)
    command_timeout: 0.2     # s: with no command for a step (its state was dropped, or the
                             # command dropped) the plant keeps the last applied command this
                             # long, then gets zero torque (as Baxter's driver, 0.2 s)
    events:                  # fixed windows, sim time in s
      - {kind: dropout, start: 1.0, duration: 0.02}          # topics: default all three
      - {kind: dropout, start: 1.5, duration: 0.01, topics: [wrench]}
      - {kind: wrench_spike, start: 2.0, duration: 0.002, force: [0, 0, 300]}   # N (torque: Nm)
      - {kind: command_drop, start: 2.5, duration: 0.005}
      - {kind: command_delay, start: 3.0, duration: 0.1, steps: 4}
      - {kind: noise_burst, start: 3.5, duration: 0.05, std: {q: 0.01, dq: 0.5, force: 5.0}}
      - {kind: nan, start: 4.0, duration: 0.0005, signal: q, joint: left_e1, value: nan}
    random:                  # Poisson events: rate (per s of sim time), duration [lo, hi] s
      start: 1.0             # not before this sim time (default 0)
      end: .inf              # nor after (default: never ends)
      dropout: {rate: 0.5, duration: [0.001, 0.05]}
      wrench_spike: {rate: 1.0, duration: [0.0005, 0.005], force: 300.0}   # |F|, random direction
      command_drop: {rate: 0.5, duration: [0.0005, 0.01]}
      command_delay: {rate: 0.2, duration: [0.01, 0.1], steps: [1, 5]}
      noise_burst: {rate: 0.5, duration: [0.01, 0.1], std: {q: 0.005, dq: 0.2}}
      nan: {rate: 0.5, duration: [0.0005, 0.002]}           # signal/joint random unless given

Kinds:

* ``dropout``: the listed state topics (``joint_states``, ``motor_states``, ``wrench``) are not
  published in the window. A controller that needs them sends no command for those steps.
* ``wrench_spike``: ``force`` (3 values, N, base axes; or a number = magnitude in a random
  direction per event) and ``torque`` (Nm, same forms) are added to the published wrench.
* ``command_drop``: the command of the step is discarded (the plant gets the missing-command
  torque, see ``command_timeout``).
* ``command_delay``: the plant gets the command received ``steps`` steps earlier (random: an
  integer in [lo, hi] per event); missing-command torque when there is none.
* ``noise_burst``: white Gaussian noise of standard deviation ``std[signal]`` added to the
  published signals (``q dq theta dtheta tau_s`` per joint: a number or 7 values; ``force``,
  ``torque``: a number).
* ``nan``: ``value`` (default NaN; ``inf``, ``-inf`` or any number) replaces one entry:
  ``signal`` in ``q dq tau_s`` (joint_states), ``theta dtheta`` (motor_states), ``force
  torque`` (wrench; ``joint`` is then the axis 0-2), ``joint`` a name or index.

``FaultInjector.counts`` counts affected steps per kind (and ``missing_command`` steps,
``zero_command`` steps after the timeout); the sim node reports them in ``/diagnostics``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import yaml

KINDS = ("dropout", "wrench_spike", "command_drop", "command_delay", "noise_burst", "nan")
STATE_TOPICS = ("joint_states", "motor_states", "wrench")
#: per-joint signals of the state messages and the topic that carries each
JOINT_SIGNALS = {"q": "joint_states", "dq": "joint_states", "tau_s": "joint_states",
                 "theta": "motor_states", "dtheta": "motor_states"}
WRENCH_SIGNALS = {"force": slice(0, 3), "torque": slice(3, 6)}
SIGNALS = tuple(JOINT_SIGNALS) + tuple(WRENCH_SIGNALS)
_TOP_KEYS = ("seed", "command_timeout", "events", "random")
_KIND_KEYS = {
    "dropout": ("topics",),
    "wrench_spike": ("force", "torque"),
    "command_drop": (),
    "command_delay": ("steps",),
    "noise_burst": ("std",),
    "nan": ("signal", "joint", "value"),
}


class FaultSpecError(ValueError):
    """An invalid fault specification; the message names the key and the reason."""


@dataclass
class Fault:
    """One fault in steps: active for ``first <= k < first + steps_n``."""

    kind: str
    first: int
    steps_n: int
    topics: frozenset = frozenset(STATE_TOPICS)
    force: np.ndarray = field(default_factory=lambda: np.zeros(3))
    torque: np.ndarray = field(default_factory=lambda: np.zeros(3))
    delay: int = 1
    std: dict = field(default_factory=dict)  # signal -> std array
    signal: str = "q"
    index: int = 0
    value: float = math.nan

    @property
    def last(self) -> int:
        """The last step in which the fault is active."""
        return self.first + self.steps_n - 1

    def active(self, k: int) -> bool:
        """Whether the fault is active in step k."""
        return self.first <= k < self.first + self.steps_n


def _num(v: Any, key: str, lo: float | None = None, hi: float | None = None, finite: bool = True) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise FaultSpecError(f"faults: {key} must be a number, got {v!r}")
    x = float(v)
    if finite and not math.isfinite(x):
        raise FaultSpecError(f"faults: {key} must be finite, got {v!r}")
    if (lo is not None and x < lo) or (hi is not None and x > hi):
        raise FaultSpecError(f"faults: {key} = {x:g} outside [{lo}, {hi}]")
    return x


def _mapping(v: Any, key: str) -> Mapping:
    if not isinstance(v, Mapping):
        raise FaultSpecError(f"faults: {key} must be a mapping, got {v!r}")
    return v


def _unknown(m: Mapping, allowed: Sequence[str], key: str) -> None:
    bad = sorted(set(m) - set(allowed))
    if bad:
        raise FaultSpecError(f"faults: {key}: unknown keys {bad} (known: {sorted(allowed)})")


def load_fault_spec(text_or_path: str | Path | Mapping | None) -> dict:
    """YAML text, a path to a YAML file (a ``Path``, or a one-line string ending in .yaml/.yml),
    or a mapping -> the mapping (``{}`` for None or empty). A file may hold the spec itself or
    ``{faults: spec}``. Raises ``FaultSpecError`` for a missing file, invalid YAML or a
    non-mapping (the keys are checked by ``FaultInjector``)."""
    if text_or_path is None or text_or_path == "":
        return {}
    if isinstance(text_or_path, Mapping):
        data = dict(text_or_path)
    else:
        s = str(text_or_path)
        p = Path(s)
        if isinstance(text_or_path, Path) or (("\n" not in s) and s.endswith((".yaml", ".yml"))):
            if not p.is_file():
                raise FaultSpecError(f"faults: no file {p}")
            s = p.read_text()
        try:
            data = yaml.safe_load(s) or {}
        except yaml.YAMLError as e:
            raise FaultSpecError(f"faults: not valid YAML: {e}") from None
    if not isinstance(data, Mapping):
        raise FaultSpecError(f"faults: must be a mapping of {list(_TOP_KEYS)}, got {data!r}")
    if set(data) == {"faults"}:
        data = dict(data["faults"] or {})
    return data


class FaultInjector:
    """Applies a fault spec (module docstring) step by step.

    Args:
        spec: mapping, YAML text or path (``load_fault_spec``); None or empty = no faults.
        joint_names: model joint order of the per-joint signals.
        dt: control period (s).
        seed: default seed when the spec has none.
    Raises:
        FaultSpecError: an invalid spec (the message names the key).
    """

    def __init__(self, spec: Mapping | str | Path | None, joint_names: Sequence[str], dt: float, seed: int = 0):
        data = load_fault_spec(spec)
        _unknown(data, _TOP_KEYS, "top level")
        self.joint_names = tuple(joint_names)
        self.n = len(self.joint_names)
        if not (dt > 0 and math.isfinite(dt)):
            raise FaultSpecError(f"faults: control period {dt!r} must be > 0")
        self.dt = float(dt)
        s = data.get("seed", seed)
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise FaultSpecError(f"faults: seed must be an integer >= 0, got {s!r}")
        self.seed = int(s)
        self.command_timeout = _num(data.get("command_timeout", 0.2), "command_timeout", 0.0, 3600.0)
        self._timeout_steps = int(round(self.command_timeout / self.dt))
        self._rng_event = np.random.default_rng([self.seed, 1])  # random directions of fixed events
        self.noise_rng = np.random.default_rng([self.seed, 2])
        ev = data.get("events") or []
        if not isinstance(ev, list):
            raise FaultSpecError(f"faults: events must be a list, got {ev!r}")
        self.fixed = sorted((self._fault(e, f"events[{i}]", self._rng_event) for i, e in enumerate(ev)),
                            key=lambda f: f.first)
        self._random = self._random_spec(data.get("random") or {})
        self._next: dict[str, Fault | None] = {kind: None for kind in self._random}
        self._pending: list[Fault] = []  # faults started, not yet over
        self._gen_rng = {kind: np.random.default_rng([self.seed, 10 + KINDS.index(kind)]) for kind in self._random}
        self._gen_t = {kind: self._random_start for kind in self._random}
        self._fixed_i = 0
        self._active: list[Fault] = []
        self._k = -1
        self.counts: dict[str, int] = {}
        self._max_delay = max([f.delay for f in self.fixed if f.kind == "command_delay"]
                              + [int(self._random["command_delay"][2]["steps"][1])
                                 if "command_delay" in self._random else 0])
        #: (step, command received) of the last max_delay + 1 steps (for delays)
        self.history: deque = deque(maxlen=self._max_delay + 1)
        self.last_applied: np.ndarray | None = None
        self.last_command_step: int | None = None

    @property
    def enabled(self) -> bool:
        """Whether the spec has any fixed event or random kind with a rate > 0."""
        return bool(self.fixed or self._random)

    # ------------------------------------------------------------------ parsing
    def _per_joint(self, v: Any, key: str) -> np.ndarray:
        if isinstance(v, (list, tuple)):
            if len(v) != self.n:
                raise FaultSpecError(f"faults: {key} has {len(v)} values for {self.n} joints")
            return np.array([_num(x, f"{key}[{i}]", 0.0) for i, x in enumerate(v)])
        return np.full(self.n, _num(v, key, 0.0))

    def _vec3(self, v: Any, key: str, rng: np.random.Generator) -> np.ndarray:
        if isinstance(v, (list, tuple)):
            if len(v) != 3:
                raise FaultSpecError(f"faults: {key} must be 3 values or a magnitude, got {v!r}")
            return np.array([_num(x, f"{key}[{i}]") for i, x in enumerate(v)])
        mag = _num(v, key, 0.0)
        if mag == 0.0:
            return np.zeros(3)
        d = rng.standard_normal(3)
        return mag * d / max(np.linalg.norm(d), 1e-12)

    def _joint_index(self, signal: str, j: Any, key: str) -> int:
        size = 3 if signal in WRENCH_SIGNALS else self.n
        if isinstance(j, str) and signal in JOINT_SIGNALS:
            if j not in self.joint_names:
                raise FaultSpecError(f"faults: {key}: unknown joint {j!r} (joints: {list(self.joint_names)})")
            return self.joint_names.index(j)
        if isinstance(j, bool) or not isinstance(j, int) or not 0 <= j < size:
            raise FaultSpecError(f"faults: {key}: {j!r} must be a joint name or an index in [0, {size})")
        return int(j)

    def _params(self, f: Fault, e: Mapping, key: str, rng: np.random.Generator, random: bool) -> Fault:
        kind = f.kind
        if kind == "dropout":
            topics = e.get("topics", list(STATE_TOPICS))
            if isinstance(topics, str):
                topics = [topics]
            bad = [t for t in topics if t not in STATE_TOPICS]
            if bad or not topics:
                raise FaultSpecError(f"faults: {key}.topics: {topics!r}: each one of {list(STATE_TOPICS)}")
            f.topics = frozenset(topics)
        elif kind == "wrench_spike":
            if "force" not in e and "torque" not in e:
                raise FaultSpecError(f"faults: {key}: wrench_spike needs force and/or torque")
            f.force = self._vec3(e.get("force", 0.0), f"{key}.force", rng)
            f.torque = self._vec3(e.get("torque", 0.0), f"{key}.torque", rng)
        elif kind == "command_delay":
            st = e.get("steps", 1)
            if random and isinstance(st, (list, tuple)):
                f.delay = int(rng.integers(int(st[0]), int(st[1]) + 1))
            else:
                f.delay = int(_num(st, f"{key}.steps", 1, 10000))
        elif kind == "noise_burst":
            std = _mapping(e.get("std", {}), f"{key}.std")
            _unknown(std, SIGNALS, f"{key}.std")
            if not std:
                raise FaultSpecError(f"faults: {key}.std: give a standard deviation for at least one of {list(SIGNALS)}")
            f.std = {s: (np.full(3, _num(v, f"{key}.std.{s}", 0.0)) if s in WRENCH_SIGNALS
                         else self._per_joint(v, f"{key}.std.{s}")) for s, v in std.items()}
        elif kind == "nan":
            sig = e.get("signal")
            if sig is None:
                sig = SIGNALS[int(rng.integers(len(SIGNALS)))] if random else "q"
            if sig not in SIGNALS:
                raise FaultSpecError(f"faults: {key}.signal {sig!r}: one of {list(SIGNALS)}")
            f.signal = sig
            j = e.get("joint")
            if j is None:
                j = int(rng.integers(3 if sig in WRENCH_SIGNALS else self.n)) if random else 0
            f.index = self._joint_index(sig, j, f"{key}.joint")
            v = e.get("value", "nan")
            if isinstance(v, str):
                try:
                    v = float(v)
                except ValueError:
                    raise FaultSpecError(f"faults: {key}.value {v!r}: a number, nan, inf or -inf") from None
            f.value = _num(v, f"{key}.value", finite=False)
        return f

    def _steps(self, start: float, duration: float) -> tuple[int, int]:
        first = int(math.ceil(start / self.dt - 1e-6))
        n = max(1, int(math.ceil(duration / self.dt - 1e-6)))
        return first, n

    def _fault(self, e: Any, key: str, rng: np.random.Generator) -> Fault:
        e = _mapping(e, key)
        kind = e.get("kind")
        if kind not in KINDS:
            raise FaultSpecError(f"faults: {key}.kind {kind!r}: one of {list(KINDS)}")
        _unknown(e, ("kind", "start", "duration") + _KIND_KEYS[kind], key)
        if "start" not in e:
            raise FaultSpecError(f"faults: {key}: missing start (s)")
        start = _num(e["start"], f"{key}.start", 0.0)
        duration = _num(e.get("duration", self.dt), f"{key}.duration", 0.0, 1e6)
        first, n = self._steps(start, duration)
        return self._params(Fault(kind, first, n), e, key, rng, random=False)

    def _random_spec(self, r: Any) -> dict:
        r = _mapping(r, "random")
        _unknown(r, ("start", "end") + KINDS, "random")
        self._random_start = _num(r.get("start", 0.0), "random.start", 0.0)
        self._random_end = _num(r.get("end", math.inf), "random.end", 0.0, finite=False)
        out = {}
        for kind in KINDS:
            if kind not in r:
                continue
            key = f"random.{kind}"
            e = _mapping(r[kind], key)
            _unknown(e, ("rate", "duration") + _KIND_KEYS[kind], key)
            rate = _num(e.get("rate", 0.0), f"{key}.rate", 0.0, 1e4)
            d = e.get("duration", [self.dt, self.dt])
            if not isinstance(d, (list, tuple)):
                d = [d, d]
            if len(d) != 2:
                raise FaultSpecError(f"faults: {key}.duration must be [lo, hi] (s), got {d!r}")
            lo, hi = _num(d[0], f"{key}.duration[0]", 0.0, 1e6), _num(d[1], f"{key}.duration[1]", 0.0, 1e6)
            if hi < lo:
                raise FaultSpecError(f"faults: {key}.duration: {hi} < {lo}")
            e = dict(e)
            if kind == "command_delay":
                st = e.get("steps", [1, 1])
                st = list(st) if isinstance(st, (list, tuple)) else [st, st]
                if len(st) != 2:
                    raise FaultSpecError(f"faults: {key}.steps must be [lo, hi], got {st!r}")
                st = [int(_num(x, f"{key}.steps", 1, 10000)) for x in st]
                if st[1] < st[0]:
                    raise FaultSpecError(f"faults: {key}.steps: {st[1]} < {st[0]}")
                e["steps"] = st
            # validate the kind's parameters once (a dry draw)
            self._params(Fault(kind, 0, 1), e, key, np.random.default_rng(0), random=True)
            if rate > 0:
                out[kind] = (rate, (lo, hi), e)
        return out

    # ------------------------------------------------------------------ schedule
    def _draw(self, kind: str) -> Fault | None:
        rate, (lo, hi), e = self._random[kind]
        rng = self._gen_rng[kind]
        t = self._gen_t[kind] + rng.exponential(1.0 / rate)
        self._gen_t[kind] = t
        duration = rng.uniform(lo, hi)
        f = self._params(Fault(kind, *self._steps(t, duration)), e, f"random.{kind}", rng, random=True)
        if t > self._random_end:
            return None
        return f

    def advance(self, k: int) -> list[Fault]:
        """The faults active in step k; draws the random events up to it. Raises ValueError
        when k is before the last step asked for."""
        if k == self._k:
            return self._active
        if k < self._k:
            raise ValueError(f"faults: step {k} before step {self._k}")
        self._k = k
        while self._fixed_i < len(self.fixed) and self.fixed[self._fixed_i].first <= k:
            self._pending.append(self.fixed[self._fixed_i])
            self._fixed_i += 1
        for kind in self._random:
            while True:
                f = self._next.get(kind)
                if f is None:
                    if self._gen_t[kind] > self._random_end:
                        break
                    f = self._draw(kind)
                    self._next[kind] = f
                    if f is None:
                        break
                if f.first > k:
                    break
                self._pending.append(f)
                self._next[kind] = None
        self._pending = [f for f in self._pending if f.last >= k]
        self._active = [f for f in self._pending if f.active(k)]
        return self._active

    def step_of(self, t: float) -> int:
        """The step k = round(t / control_dt) of sim time t (s)."""
        return int(round(t / self.dt))

    def _count(self, kind: str) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1

    # ------------------------------------------------------------------ application
    def apply_state(self, k: int, sample: dict[str, np.ndarray]) -> set[str]:
        """Modify ``sample`` in place for step k and return the topics NOT to publish.

        ``sample``: ``q dq theta dtheta tau_s`` (n,) and ``wrench`` (6,) arrays owned by the
        caller (copies of the simulator's)."""
        dropped: set[str] = set()
        for f in self.advance(k):
            if f.kind == "dropout":
                dropped |= f.topics
            elif f.kind == "wrench_spike":
                sample["wrench"][:3] += f.force
                sample["wrench"][3:] += f.torque
            elif f.kind == "noise_burst":
                for sig, std in f.std.items():
                    z = self.noise_rng.standard_normal(std.size) * std
                    if sig in WRENCH_SIGNALS:
                        sample["wrench"][WRENCH_SIGNALS[sig]] += z
                    else:
                        sample[sig] += z
            elif f.kind == "nan":
                if f.signal in WRENCH_SIGNALS:
                    sample["wrench"][WRENCH_SIGNALS[f.signal].start + f.index] = f.value
                else:
                    sample[f.signal][f.index] = f.value
            else:
                continue
            self._count(f.kind)
        if dropped:
            self.counts["dropped_states"] = self.counts.get("dropped_states", 0) + 1
        return dropped

    def apply_command(self, k: int, tau: np.ndarray | None) -> np.ndarray | None:
        """The motor command the plant gets in step k, given the command received for step k
        (``None``: none came). ``None`` back: no command and the hold timed out or nothing was
        ever applied -> the caller applies its own default (zero torque)."""
        active = self.advance(k)
        if tau is not None and self._max_delay:
            self.history.append((k, np.array(tau, dtype=float)))
        out = tau
        for f in active:
            if f.kind == "command_drop":
                out = None
                self._count("command_drop")
            elif f.kind == "command_delay":
                out = next((c for s, c in self.history if s == k - f.delay), None)
                self._count("command_delay")
        if out is not None:
            self.last_applied = np.array(out, dtype=float)
            self.last_command_step = k
            return out
        self._count("missing_command")
        if self.last_applied is not None and self.last_command_step is not None \
                and k - self.last_command_step <= self._timeout_steps:
            return self.last_applied.copy()
        self._count("zero_command")
        return None


def describe(faults: Sequence[Fault], dt: float) -> list[dict]:
    """Faults as plain dicts (kind, start and duration in s for the control period ``dt``, and
    the kind's parameters)."""
    out = []
    for f in faults:
        d = {"kind": f.kind, "start": f.first * dt, "duration": f.steps_n * dt}
        if f.kind == "dropout":
            d["topics"] = sorted(f.topics)
        elif f.kind == "wrench_spike":
            d["force"], d["torque"] = f.force.tolist(), f.torque.tolist()
        elif f.kind == "command_delay":
            d["steps"] = f.delay
        elif f.kind == "noise_burst":
            d["std"] = {k: v.tolist() for k, v in f.std.items()}
        elif f.kind == "nan":
            d.update(signal=f.signal, index=f.index, value=f.value)
        out.append(d)
    return out
