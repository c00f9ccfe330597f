"""The loop's timing statistics and the ~/ signals of one step (layouts in ``runtime/topics.py``).

``Telemetry`` keeps, per step, the period (s since the previous step, wall), the compute time,
the age of the state used (wall now - its receive time) and the stamp age (ROS now - its stamp,
timer mode), and the last 4000 of each for the diagnostics' percentiles. ``pack_signals`` turns
a step's record into the arrays the node publishes as ``~/q_d``, ``~/theta_d``, ``~/tau_pss``,
``~/gains``, ``~/energy``, ``~/contact``, ``~/timing``, ``~/tau``. ``diagnostics`` gives a
loop's /diagnostics key-values.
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


def pack_signals(record: dict, ref, tau_law: np.ndarray, tau: np.ndarray, gain_targets, p_d: np.ndarray | None,
                 trigger, timing: list[float], torque_scale: float, torque_limit: np.ndarray) -> dict:
    """The signals of one RUN step (model order; copies, the law reuses its buffers).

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
    z = np.zeros(n)

    def arr(key, default=z):
        v = record.get(key)
        return default if v is None else np.array(v, dtype=float).reshape(-1)

    def num(key, absent=0.0):
        v = record.get(key)
        try:
            f = float(v)
        except (TypeError, ValueError):
            return absent
        return f if math.isfinite(f) else 0.0

    gains = []
    for k in T.GAIN_NAMES:
        tgt = getattr(gain_targets, k, None)
        gains.append((arr(k), arr("d" + k), z if tgt is None else np.asarray(tgt, dtype=float)))
    pd = z if p_d is None or np.shape(p_d) != (n,) else np.asarray(p_d, dtype=float)
    tc = trigger.cfg
    return {
        "q_d": (ref.q.copy(), ref.dq.copy(), ref.ddq.copy()),
        "theta_d": (arr("theta_d"), arr("dtheta_d"), arr("ddtheta_d")),
        "tau_pss": (pd, -arr("dtheta_E"), arr("tau_pss")),
        "gains": gains,
        "energy": [num(k, T.ENERGY_ABSENT.get(k, 0.0)) for k in T.ENERGY_NAMES],
        "contact": [float(trigger.active), trigger.force_norm, tc.force_threshold, trigger.restore_threshold,
                    float(tc.window), _nan0(trigger.window_seconds()), float(trigger.events)],
        "timing": timing,
        "tau": (tau, (np.abs(tau_law * torque_scale) > torque_limit).astype(float), tau_law.copy()),
    }


def diagnostics(lp) -> dict[str, dict[str, str]]:
    """{"loop", "trigger", "inputs"}: text key-values for /diagnostics of ``lp`` (a
    ``runtime.loop.ControlLoop``; the caller holds its lock)."""
    tel, lim = lp.telemetry, lp.limiter
    loop = {
        "mode": lp.cfg.loop.mode, "state": lp.state, "steps": str(lp.steps),
        "missed_deadlines": str(tel.missed), "cycles": str(tel.cycles),
        "missed_pct": f"{100.0 * tel.missed / max(tel.cycles + tel.missed, 1):.3f}",
        **tel.percentiles_ms(),
        "state_period_ms": f"{lp.inputs.state_period() * 1e3:.4f}",
        "stale_timeout_s": f"{lp.stale_timeout():.4f}",
        "saturated_steps": str(lim.saturations), "rate_limited_steps": str(lim.rate_limited),
        "shadow": str(lp.cfg.shadow), "torque_scale": str(lp.cfg.torque_scale),
    }
    wr_dt = lp.inputs.wrench_period()
    tr, tc = lp.trigger, lp.cfg.trigger
    trig = {
        "active": str(tr.active), "events": str(tr.events), "force_norm_N": f"{tr.force_norm:.4f}",
        "force_threshold_N": str(tc.force_threshold), "window_samples": str(tc.window),
        "window_s": f"{tr.window_seconds():.6f}",
        "wrench_rate_hz": f"{(1.0 / wr_dt) if wr_dt > 0 else float('nan'):.2f}",
        "rejected_samples": str(tr.rejected), **lp.sensing.diagnostics(),
    }
    inputs = {k: str(v) for k, v in sorted(lp.counts.items())}
    inputs["last_error"] = lp.last_error
    return {"loop": loop, "trigger": trig, "inputs": inputs}
