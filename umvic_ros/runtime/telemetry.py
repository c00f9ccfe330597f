"""The loop's timing statistics and the ~/ signals of one step (layouts in ``runtime/topics.py``).

``Telemetry`` keeps, per step, the period (s since the previous step, wall), the compute time,
the age of the state used (wall now - its receive time) and the stamp age (ROS now - its stamp,
timer mode), and the last 4000 of each for the diagnostics' percentiles. ``SignalPacker`` turns
a step's record into the arrays the node publishes as ``~/q_d``, ``~/theta_d``, ``~/tau_pss``,
``~/gains``, ``~/energy``, ``~/contact``, ``~/timing``, ``~/tau``. ``diagnostics`` gives a
loop's /diagnostics key-values.
"""

from __future__ import annotations

import functools
import math
import time
from collections import deque
from collections.abc import Mapping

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


#: the joint signals, (position, velocity, effort) of every joint each, in the flat vector's order
JOINT_SIGNALS = ("q_d", "theta_d", "tau_pss", "tau")
#: the named vectors, after the joint signals and ``gains``
VECTOR_SIGNALS = (("energy", T.ENERGY_NAMES), ("contact", T.CONTACT_NAMES), ("timing", T.TIMING_NAMES))


@functools.lru_cache(maxsize=8)
def signal_layout(n: int) -> dict[str, slice]:
    """Where each signal of a RUN step sits in its flat vector (``Signals.flat``) for n joints
    (model order): each joint signal 3 n (positions, velocities, efforts), then ``gains``
    3 G n, gain-major (K_PM positions, velocities, efforts, then K_DM ...; G =
    ``len(T.GAIN_NAMES)``), then the named vectors (``VECTOR_SIGNALS``). Returns
    {signal: slice}, and ``"width"``: slice(0, total)."""
    out, o = {}, 0
    for key, w in ([(k, 3 * n) for k in JOINT_SIGNALS] + [("gains", 3 * len(T.GAIN_NAMES) * n)]
                   + [(k, len(labels)) for k, labels in VECTOR_SIGNALS]):
        out[key] = slice(o, o + w)
        o += w
    out["width"] = slice(0, o)
    return out


class Signals(Mapping):
    """One RUN step's signals, read-only {signal: value}: (position, velocity, effort) triples
    for the joint signals, a list of triples for ``gains``, named vectors for ``energy``,
    ``contact``, ``timing``; every value a view of ``flat``, the step's own vector
    (``signal_layout``), made when first read."""

    __slots__ = ("flat", "_n", "_lay", "_views")
    KEYS = JOINT_SIGNALS[:3] + ("gains",) + tuple(k for k, _ in VECTOR_SIGNALS) + JOINT_SIGNALS[3:]

    def __init__(self, flat: np.ndarray, n: int):
        """Args: flat: the step's vector (``signal_layout(n)``); n: joints."""
        self.flat, self._n, self._lay, self._views = flat, n, signal_layout(n), {}

    def __getitem__(self, key: str):
        v = self._views.get(key)
        if v is None:
            if key not in self._lay or key == "width":
                raise KeyError(key)
            n, a = self._n, self.flat[self._lay[key]]
            if key in JOINT_SIGNALS:
                v = (a[:n], a[n:2 * n], a[2 * n:])
            elif key == "gains":
                v = [(a[i * n:(i + 1) * n], a[(i + 1) * n:(i + 2) * n], a[(i + 2) * n:(i + 3) * n])
                     for i in range(0, 3 * len(T.GAIN_NAMES), 3)]
            else:
                v = a
            self._views[key] = v
        return v

    def __contains__(self, key) -> bool:
        return key in self.KEYS

    def __iter__(self):
        return iter(self.KEYS)

    def __len__(self) -> int:
        return len(self.KEYS)


class SignalPacker:
    """Packs the signals of one RUN step for n joints (model order) into a new flat vector
    (``signal_layout(n)``), through a staging vector whose rows it keeps (one per loop: the
    loop's lock serialises the calls)."""

    def __init__(self, n: int):
        """Args: n: joints."""
        self.n = n
        lay = signal_layout(n)
        self._f = f = np.zeros(lay["width"].stop)
        J = f[lay["q_d"].start:lay["gains"].start].reshape(3 * len(JOINT_SIGNALS), n)  # q_d p, v, e, theta_d p, ...
        G = f[lay["gains"]].reshape(3 * len(T.GAIN_NAMES), n)  # K_PM p, v, e, K_DM p, ...
        self._J, self._G = list(J), list(G)
        self._gains = [(k, "d" + k, G[3 * g], G[3 * g + 1], G[3 * g + 2]) for g, k in enumerate(T.GAIN_NAMES)]
        self._e, self._c, self._t = f[lay["energy"]], f[lay["contact"]], f[lay["timing"]]
        self._energy = [(k, T.ENERGY_ABSENT.get(k, 0.0)) for k in T.ENERGY_NAMES]

    def pack(self, record: dict, ref, tau_law: np.ndarray, tau: np.ndarray, gain_targets, p_d: np.ndarray | None,
             trigger, timing: list[float], torque_scale: float, torque_limit: np.ndarray) -> Signals:
        """The signals of one RUN step.

        Args:
            record: the law's record; ref: the reference used; tau_law: the law's torque;
            tau: the command after scale, clamp and rate limit; gain_targets: the schedule's
            targets (a ``GainSet`` or None); p_d: the PSS bound (None: zeros); trigger: the
            ``ContactTrigger``; timing: ``Telemetry.vector``; torque_scale, torque_limit: to
            flag clamped joints.
        Returns:
            :class:`Signals` over a new vector: a record entry that is absent reads zeros
            (``-0.0`` for the negated th_E'), every value a copy of what the law reuses.
        """
        n, get = self.n, record.get
        J = self._J  # a[:] = v: ndarray assignment, the same conversion as np.array(v, float)
        J[0][:], J[1][:], J[2][:] = ref.q, ref.dq, ref.ddq
        for i, key in ((3, "theta_d"), (4, "dtheta_d"), (5, "ddtheta_d"), (8, "tau_pss")):
            v = get(key)
            J[i][:] = 0.0 if v is None else v
        J[6][:] = 0.0 if p_d is None or np.shape(p_d) != (n,) else p_d
        v = get("dtheta_E")
        if v is None:
            J[7][:] = -0.0
        else:
            np.negative(v, out=J[7])
        J[9][:] = tau
        np.greater(np.abs(tau_law * torque_scale), torque_limit, out=J[10])
        J[11][:] = tau_law
        for k, dk, gp, gv, ge in self._gains:
            v = get(k)
            gp[:] = 0.0 if v is None else v
            v = get(dk)
            gv[:] = 0.0 if v is None else v
            tgt = getattr(gain_targets, k, None)
            ge[:] = 0.0 if tgt is None else tgt

        def num(key, absent):
            v = get(key)
            try:
                x = float(v)
            except (TypeError, ValueError):
                return absent
            return x if math.isfinite(x) else 0.0

        self._e[:] = [num(k, absent) for k, absent in self._energy]
        tc = trigger.cfg
        self._c[:] = (float(trigger.active), trigger.force_norm, tc.force_threshold, trigger.restore_threshold,
                      float(tc.window), _nan0(trigger.window_seconds()), float(trigger.events))
        self._t[:] = timing
        return Signals(self._f.copy(), n)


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
