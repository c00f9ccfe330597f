"""Contact trigger of the paper's section VI.C: drop the gains of some joints on contact.

The paper (VI.C, Figs. 9-13, 20-25): "the wrist and elbow position gains decrease abruptly"
once "the real-time value of the external contact force vector's norm", "smoothed using a
60-sample averaging filter", exceeds a predefined threshold; tracking recovers afterwards.
Here, per force sample (the wrench topic or the momentum observer's hand wrench,
``trigger.wrench_source``):

    f_bar = mean of the force part (components 0..2) of the last ``window`` samples,
            component-wise, minus the tare offset
    |f_bar| > force_threshold                         -> contact: the contact set
    |f_bar| < hysteresis * force_threshold for hold_time (s, sample times) -> restore nominal

for the configured ``joints`` (default left_e1, left_w1). The contact set states, per trigger
joint, any of the four gains K_PM, K_DM, K_PJ, K_DJ (``trigger.contact``); a gain it leaves out
keeps its nominal value. Lowering K_PJ alone cannot make a joint softer than the floor
K K_PM / (K + K_PM) that K_PM in series with the flexure sets: the static link stiffness of the
hold is k = K (K_PM + K_PJ) / (K + K_PM) (``gains.validation.link_stiffness``; design note
section 8), so a really soft contact set lowers K_PM too (eq. 38 carries K_PM').

The trigger only computes *targets*; the loop hands them to ``Controller.set_gain_targets``
which applies decreases at once and ramps increases (so the law's eq. 38 sees the rates). The
trigger does not fire before the window is full (a partly filled average is noisier than the
threshold was tuned for).

``window_s`` states the window in seconds at the measured sample rate (mean sample interval
over the window), for the diagnostics.

The ``trigger`` section of the parameters (``umvic_ros/params/schema.yaml``) gives the
configuration; ``umvic_ros.params`` validates it and builds ``TriggerConfig``.

Pure numpy, no rclpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np


@dataclass(frozen=True)
class TriggerConfig:
    """The validated ``trigger`` section.

    enabled: trigger on/off; joints: the trigger joints (model names); force_threshold: N (> 0);
    window: samples (>= 1); hold_time: s (>= 0); hysteresis: restore below hysteresis *
    force_threshold, in (0, 1]; contact: {gain name (``gains.gainset.GAIN_NAMES``): (len(joints),) read-only
    array in ``joints`` order} for the gains the contact set states (Nm/rad, Nms/rad; K_PM > 0,
    the others >= 0); wrench_source: "topic" | "observer".
    """

    enabled: bool
    joints: tuple[str, ...]
    force_threshold: float
    window: int
    hold_time: float
    hysteresis: float
    contact: Mapping[str, np.ndarray]
    wrench_source: str = "topic"


class ContactTrigger:
    """Windowed force-norm trigger. Gain arrays in model joint order."""

    def __init__(self, cfg: TriggerConfig, model_joints: Sequence[str], nominal: Mapping[str, np.ndarray]):
        """Args: cfg: the ``trigger`` section; model_joints: the model's joint names (order of
        the gain arrays); nominal: {gain name: (n,) array}, the nominal gains (the targets
        outside contact), at least every gain the contact set states (e.g. ``GainSet.as_dict()``).
        Raises ValueError for a trigger joint not in ``model_joints``, a stated gain without a
        nominal or a nominal of the wrong length."""
        self.cfg = cfg
        self.model_joints = tuple(model_joints)
        self.idx = np.array([self.model_joints.index(j) for j in cfg.joints], dtype=int)
        # the window as Python floats (per sample: a handful of float operations instead of ~15
        # small numpy calls; the same IEEE operations in the same order, so the same bits)
        self._forces: list[tuple[float, float, float]] = [(0.0, 0.0, 0.0)] * cfg.window
        self._times: list[float] = [0.0] * cfg.window
        self._m = np.zeros(3)  # f_bar, for the norm (numpy's own: sqrt(dot(f_bar, f_bar)))
        self.offset = np.zeros(3)
        self.set_nominal(nominal)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Clear the window and the contact state (targets back to nominal)."""
        self._count = 0  # samples seen since reset (window full when >= window)
        self._head = 0
        self._sum = [0.0, 0.0, 0.0]
        self.active = False
        self._below_since: float | None = None
        self.force_norm = 0.0
        self.events = getattr(self, "events", 0)
        self.rejected = getattr(self, "rejected", 0)
        self._t_last: float | None = None

    def set_nominal(self, nominal: Mapping[str, np.ndarray]) -> None:
        """New nominal gains {gain name: (n,) array, model order} (a runtime update of the
        ``gains`` section); the contact values stay on the trigger joints while in contact.
        Raises ValueError for a gain of the contact set missing from ``nominal`` or a wrong
        length."""
        n = len(self.model_joints)
        out = {}
        for g in self.cfg.contact:
            if g not in nominal:
                raise ValueError(f"trigger: the contact set states {g} but no nominal {g} was given")
        for g, v in nominal.items():
            k = np.array(v, dtype=float).reshape(-1)
            if k.shape != (n,):
                raise ValueError(f"{g} nominal: {k.size} values for {n} joints")
            out[g] = k
        self.nominal = out

    @property
    def offset(self) -> np.ndarray:
        """The tare offset (3,) N subtracted from the window mean (a copy; set it as a whole)."""
        return np.array(self._off)

    @offset.setter
    def offset(self, value) -> None:
        v = np.asarray(value, dtype=float).reshape(-1)
        if v.shape != (3,):
            raise ValueError(f"trigger offset needs 3 values, got {v.size}")
        self._off = tuple(v.tolist())

    def tare(self) -> np.ndarray:
        """Take the current window mean of the raw force (N) as the offset subtracted from then
        on; returns it (3,). Without samples the offset is unchanged."""
        n = min(self._count, self.cfg.window)
        if n:
            self.offset = np.array(self._sum) / n
        return self.offset

    @property
    def restore_threshold(self) -> float:
        """hysteresis * force_threshold (N): the contact ends below it (after hold_time)."""
        return self.cfg.hysteresis * self.cfg.force_threshold

    @property
    def window_full(self) -> bool:
        """Whether ``window`` samples were taken since ``reset`` (the trigger fires only then)."""
        return self._count >= self.cfg.window

    @property
    def mean_force(self) -> np.ndarray:
        """f_bar (3,) N: the component-wise mean force over the window minus the tare offset
        (zeros before the first sample)."""
        n = min(self._count, self.cfg.window)
        return (np.array(self._sum) / n - self.offset) if n else np.zeros(3)

    def window_seconds(self) -> float:
        """The window length in seconds at the measured wrench rate (NaN before 2 samples)."""
        n = min(self._count, self.cfg.window)
        if n < 2:
            return float("nan")
        newest = self._times[(self._head - 1) % self.cfg.window]
        oldest = self._times[(self._head - n) % self.cfg.window]
        return (newest - oldest) / (n - 1) * self.cfg.window

    def targets(self) -> dict[str, np.ndarray]:
        """{gain name: (n,) array, model order} for every gain the contact set states: the
        nominal values, with the contact values on the trigger joints while in contact. Fresh
        arrays (empty when the contact set states nothing)."""
        out = {}
        for g, vals in self.cfg.contact.items():
            k = self.nominal[g].copy()
            if self.active:
                k[self.idx] = vals
            out[g] = k
        return out

    # ------------------------------------------------------------------ update
    def update(self, t: float, wrench: np.ndarray) -> bool:
        """Add one force sample (>= 3 values: force N in base axes, then torque) at time t (s).
        Returns True when the contact state changed (then hand ``targets()`` to the
        controller). Non-finite samples or time going back are counted in ``rejected`` and
        ignored; ``events`` counts contact onsets."""
        w = wrench.tolist() if type(wrench) is np.ndarray and wrench.ndim == 1 and wrench.dtype == np.float64 \
            else np.asarray(wrench, dtype=float).reshape(-1).tolist()
        if len(w) < 3 or not math.isfinite(t) or (self._t_last is not None and t < self._t_last):
            self.rejected += 1
            return False
        fx, fy, fz = w[0], w[1], w[2]
        if not (math.isfinite(fx) and math.isfinite(fy) and math.isfinite(fz)):
            self.rejected += 1
            return False
        self._t_last = t
        W = self.cfg.window
        h = self._head
        s = self._sum
        sx, sy, sz = s
        if self._count >= W:
            ox, oy, oz = self._forces[h]
            sx -= ox
            sy -= oy
            sz -= oz
        self._forces[h] = (fx, fy, fz)
        self._times[h] = t
        sx += fx
        sy += fy
        sz += fz
        self._head = (h + 1) % W
        self._count = c = self._count + 1
        if c % (16 * W) == 0:  # bound round-off drift of the running sum (numpy's row-by-row sum)
            sx, sy, sz = np.array(self._forces).sum(axis=0).tolist()
        s[0], s[1], s[2] = sx, sy, sz
        n = c if c < W else W
        m = self._m
        ox, oy, oz = self._off
        m[0], m[1], m[2] = sx / n - ox, sy / n - oy, sz / n - oz
        self.force_norm = norm = math.sqrt(m.dot(m))  # = np.linalg.norm(f_bar), the same bits
        if not self.cfg.enabled or c < W:
            return False
        if not self.active:
            if norm > self.cfg.force_threshold:
                self.active = True
                self._below_since = None
                self.events += 1
                return True
            return False
        if norm < self.restore_threshold:
            if self._below_since is None:
                self._below_since = t
            if t - self._below_since >= self.cfg.hold_time:
                self.active = False
                self._below_since = None
                return True
        else:
            self._below_since = None
        return False

    def clear(self) -> bool:
        """Leave contact now (service ~/reset_trigger). Returns True if it was active."""
        was = self.active
        self.active = False
        self._below_since = None
        return was
