"""The loop's timing statistics and the ~/ signals of one step (layouts in ``runtime/topics.py``).

``Telemetry`` keeps, per step, the period (s since the previous step, wall), the compute time,
the age of the state used (wall now - its receive time) and the stamp age (ROS now - its stamp,
timer mode), and the last 4000 of each for the diagnostics' percentiles. ``pack_signals`` turns
a step's record into the arrays the node publishes as ``~/q_d``, ``~/theta_d``, ``~/tau_pss``,
``~/gains``, ``~/energy``, ``~/contact``, ``~/timing``, ``~/tau``.
"""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np

from umvic_ros.runtime import topics as T


class Telemetry:
    """Timing of the steps (module docstring); ``missed`` / ``cycles`` count timer-mode deadlines."""

    def __init__(self) -> None:
        """Empty statistics."""
        self.timing = {"period": 0.0, "compute": 0.0, "state_age": 0.0, "stamp_age": 0.0}
        self.missed = 0
        self.cycles = 0
        self.stats: dict[str, deque] = {k: deque(maxlen=4000) for k in ("period", "compute", "state_age")}
        self._prev: float | None = None

    def step(self, t0: float, recv_ns: int, stamp_ns: int, wall_now_ns: int, ros_now_ns: int | None) -> None:
        """Record one step that started at ``t0`` (perf_counter s) on the state received at
        ``recv_ns`` with stamp ``stamp_ns`` (ns)."""
        now = time.perf_counter()
        compute = now - t0
        prev = self._prev
        self._prev = t0
        period = (t0 - prev) if prev is not None else 0.0
        age = max(wall_now_ns - recv_ns, 0) * 1e-9
        self.timing = {"period": period, "compute": compute, "state_age": age,
                       "stamp_age": ((ros_now_ns - stamp_ns) * 1e-9) if ros_now_ns is not None else 0.0}
        if prev is not None:
            self.stats["period"].append(period)
        self.stats["compute"].append(compute)
        self.stats["state_age"].append(age)

    def vector(self, steps: int, mode_code: int) -> list[float]:
        """The ~/timing named vector (``T.TIMING_NAMES``)."""
        tm = self.timing
        return [tm["period"], tm["compute"], tm["state_age"], tm["stamp_age"], float(self.missed), float(steps),
                float(mode_code)]

    def percentiles_ms(self) -> dict[str, str]:
        """p50 / p99 of period, compute and state age (ms, text; "nan" when empty)."""
        out = {}
        for key, name in (("period", "period"), ("compute", "compute"), ("state_age", "state_age")):
            d = self.stats[key]
            for p in (50, 99):
                out[f"{name}_ms_p{p}"] = f"{np.percentile(np.asarray(d), p) * 1e3:.4f}" if len(d) else "nan"
        return out


def _nan0(x: float) -> float:
    return x if math.isfinite(x) else 0.0


def _vec(v, n: int) -> bool:
    return type(v) is np.ndarray and v.ndim == 1 and v.shape[0] == n


def pack_signals(record: dict, ref, tau_law: np.ndarray, tau: np.ndarray, gain_targets, p_d: np.ndarray | None,
                 trigger, timing: list[float], torque_scale: float, torque_limit: np.ndarray) -> dict:
    """The signals of one RUN step (model order; copies, the law reuses its buffers).

    The joint signals are views of ONE fresh row (24 n values: q_d triple, theta_d triple,
    tau_pss triple, the gains' 4 triples, the tau triple) filled slice by slice; the values are
    those of the element-wise construction (``_pack_signals_each``, taken when an entry is not
    an (n,) array).

    Args:
        record: the law's record; ref: the reference used; tau_law: the law's torque;
        tau: the command after scale, clamp and rate limit; gain_targets: the schedule's targets
        (a ``GainSet`` or None); p_d: the PSS bound (None: zeros); trigger: the ``ContactTrigger``;
        timing: ``Telemetry.vector``; torque_scale, torque_limit: to flag clamped joints.
    Returns:
        {signal: value}: (position, velocity, effort) triples for the joint signals, a list of
        triples for ``gains``, named vectors for ``energy``, ``contact``, ``timing``.
    """
    n = tau.shape[0]
    get = record.get
    cols = [ref.q, ref.dq, ref.ddq, get("theta_d"), get("dtheta_d"), get("ddtheta_d"),
            p_d if p_d is not None and np.shape(p_d) == (n,) else None, get("dtheta_E"), get("tau_pss")]
    for k in T.GAIN_NAMES:
        cols += (get(k), get("d" + k), getattr(gain_targets, k, None))
    for v in cols:
        if v is not None and not _vec(v, n):
            return _pack_signals_each(record, ref, tau_law, tau, gain_targets, p_d, trigger, timing, torque_scale,
                                      torque_limit)
    if not (_vec(tau, n) and _vec(tau_law, n)):
        return _pack_signals_each(record, ref, tau_law, tau, gain_targets, p_d, trigger, timing, torque_scale,
                                  torque_limit)
    row = np.zeros(24 * n)
    views = [row[i * n:(i + 1) * n] for i in range(24)]
    for v, out in zip(cols, views):
        if v is not None:
            out[:] = v
    if cols[7] is not None:
        np.negative(views[7], out=views[7])
    else:
        views[7][:] = -0.0  # -zeros, as the element-wise construction has it
    views[21][:] = tau
    views[22][:] = np.abs(tau_law * torque_scale) > torque_limit
    views[23][:] = tau_law
    return {
        "q_d": (views[0], views[1], views[2]),
        "theta_d": (views[3], views[4], views[5]),
        "tau_pss": (views[6], views[7], views[8]),
        "gains": [(views[9 + 3 * i], views[10 + 3 * i], views[11 + 3 * i]) for i in range(4)],
        **_named_vectors(record, trigger, timing),
        "tau": (views[21], views[22], views[23]),
    }


def _named_vectors(record: dict, trigger, timing: list[float]) -> dict:
    """The ``energy``, ``contact`` and ``timing`` named vectors of ``pack_signals``."""
    tc = trigger.cfg
    return {
        "energy": [_num(record, k, T.ENERGY_ABSENT.get(k, 0.0)) for k in T.ENERGY_NAMES],
        "contact": [float(trigger.active), trigger.force_norm, tc.force_threshold, trigger.restore_threshold,
                    float(tc.window), _nan0(trigger.window_seconds()), float(trigger.events)],
        "timing": timing,
    }


def _num(record: dict, key: str, absent: float = 0.0) -> float:
    """record[key] as a float: ``absent`` when missing or not a number, 0 when not finite."""
    v = record.get(key)
    try:
        f = float(v)
    except (TypeError, ValueError):
        return absent
    return f if math.isfinite(f) else 0.0


def _pack_signals_each(record: dict, ref, tau_law: np.ndarray, tau: np.ndarray, gain_targets, p_d, trigger,
                       timing: list[float], torque_scale: float, torque_limit: np.ndarray) -> dict:
    """``pack_signals`` entry by entry (any shapes the record holds)."""
    n = tau.shape[0]
    z = np.zeros(n)

    def arr(key, default=z):
        v = record.get(key)
        return default if v is None else np.array(v, dtype=float).reshape(-1)

    gains = []
    for k in T.GAIN_NAMES:
        tgt = getattr(gain_targets, k, None)
        gains.append((arr(k), arr("d" + k), z if tgt is None else np.asarray(tgt, dtype=float)))
    pd = z if p_d is None or np.shape(p_d) != (n,) else np.asarray(p_d, dtype=float)
    return {
        "q_d": (ref.q.copy(), ref.dq.copy(), ref.ddq.copy()),
        "theta_d": (arr("theta_d"), arr("dtheta_d"), arr("ddtheta_d")),
        "tau_pss": (pd, -arr("dtheta_E"), arr("tau_pss")),
        "gains": gains,
        **_named_vectors(record, trigger, timing),
        "tau": (tau, (np.abs(tau_law * torque_scale) > torque_limit).astype(float), tau_law.copy()),
    }
