"""Distribution of the shaping power p over the joints: tau_PSS with th_e'^T tau_PSS = p.

Paper eqs. (16)-(18): tau_PSS = diag(th_e')^+ 1 rank(diag(th_e'))^+ p. Three distributions, all
satisfying th_e'^T tau_PSS = p exactly while unbounded (``p_d = inf``):

``paper``     tau_i = p / (r th_e'_i) for the r joints with |th_e'_i| > ``eps_dtheta``, else 0
              (eq. 16). Unbounded as any th_e'_i -> eps.
``min_norm``  tau = th_e' p / |th_e'|^2: the same power with the smallest Euclidean norm.
``sign_l1``   tau = sign(th_e') w p / (w^T |th_e'|), w = p_d: the max-norm-optimal form of the
              design note, generalised to per-joint bounds (for uniform p_d it is exactly
              sign(th_e') p / |th_e'|_1). It minimises max_i |tau_i| / p_d_i, so under the bound
              |tau_i| <= p_d_i it delivers up to p_d^T |th_e'|, more than either form above.

A fourth, not from the paper: ``min_norm_reg`` tau = th_e' p / (|th_e'|^2 + reg^2), the
minimum-norm form made Lipschitz in th_e' (``reg`` rad/s, default ``PSS_REG`` = 1.0). It delivers
only the fraction |th_e'|^2 / (|th_e'|^2 + reg^2) of p; the rest is the energy tank's to pay
(``tank.py``). The three exact forms are discontinuous where th_e' crosses zero, so under the
bound they become bang-bang (a +-p_d square wave on the command, a limit cycle instead of a rest
state under a constant load); ``min_norm_reg`` goes to 0 with th_e', so the loop has a rest state.

Default ``min_norm_reg`` with reg = 1.0 rad/s; the exact forms are options. The measurements
behind the choice: docs/decisions/pss-distribution.md.

Saturation prevention (section V.D): every |tau_PSS_i| <= p_d_i. ``paper`` and ``min_norm`` are
clipped per joint; ``sign_l1`` is scaled as a whole (|s| <= 1), which keeps it optimal. The power
actually delivered, p_sl = th_e'^T tau_PSS, is returned; the shortfall p - p_sl is the caller's
to account for (the energy tank E_psi, ``tank.py``). p_sl always has the sign of p and
|p_sl| <= |p|. Clamps are counted per joint (``n_clamp``) and per call (``clamped_last``).

Numerical-zero thresholds (documented, per instance):
* ``eps_dtheta`` (rad/s, default 1e-9): |th_e'_i| at or below it counts as zero. ``paper``
  excludes such joints (and r counts only the others); ``min_norm`` and ``sign_l1`` include
  every joint (their formulas are finite) and return tau = 0, p_sl = 0 only when all joints are
  at or below it. 1e-9 rad/s is far below any sensor's velocity resolution, so it only guards
  exact zeros (e.g. a noise-free simulation at rest) and overflow.
"""

from __future__ import annotations

import math

import numpy as np

DISTRIBUTIONS = ("paper", "min_norm", "sign_l1", "min_norm_reg")

#: default regularisation of ``min_norm_reg`` (rad/s; docs/decisions/pss-distribution.md)
PSS_REG = 1.0

#: default numerical zero of a motor velocity error (rad/s), see module doc
EPS_DTHETA = 1e-9


class PssDistribution:
    """Preallocated distribution of p over n joints with per-joint bounds ``p_d`` (Nm; inf = none).

    ``__call__(dtheta_e, p)`` writes tau_PSS into ``self.tau`` (returned, overwritten next call)
    and returns p_sl = dtheta_e . tau. ``dtheta_e`` is th_e' = th' - th_d' (the paper's sign).
    ``out``: an (n,) float array to use as ``self.tau`` (e.g. a row of the caller's block).
    """

    def __init__(self, kind: str, p_d, eps_dtheta: float = EPS_DTHETA, reg: float = PSS_REG,
                 out: np.ndarray | None = None) -> None:
        """Args: kind: one of ``DISTRIBUTIONS``; p_d: (n,) bounds (Nm, > 0; inf = unbounded;
        ``sign_l1``: all finite or all inf); eps_dtheta: rad/s (>= 0); reg: rad/s (>= 0,
        ``min_norm_reg`` only); out: see the class docstring. Raises ValueError for any other."""
        if kind not in DISTRIBUTIONS:
            raise ValueError(f"pss_distribution must be one of {DISTRIBUTIONS}, got {kind!r}")
        p_d = np.array(p_d, dtype=float).reshape(-1)
        if p_d.size == 0 or np.any(np.isnan(p_d)) or np.any(p_d <= 0.0):
            raise ValueError(f"p_d must be > 0 per joint (inf = unbounded), got {p_d.tolist()}")
        if not (math.isfinite(eps_dtheta) and eps_dtheta >= 0.0):
            raise ValueError(f"eps_dtheta must be finite and >= 0, got {eps_dtheta}")
        self.kind = kind
        self.n = p_d.size
        self.p_d = p_d
        self.bounded = bool(np.all(np.isfinite(p_d)))
        if not self.bounded and kind == "sign_l1" and np.any(np.isfinite(p_d)):
            raise ValueError("sign_l1: p_d must be all finite (bounded) or all inf (unbounded)")
        self._neg_p_d = -p_d
        self._p_d_min = float(p_d.min())
        self._w = p_d if (kind == "sign_l1" and self.bounded) else np.ones(self.n)
        self.eps = float(eps_dtheta)
        self._eps_wsum = self.eps * float(self._w.sum())  # sign_l1's zero threshold on w^T |th_e'|
        if not (math.isfinite(reg) and reg >= 0.0):
            raise ValueError(f"pss_reg must be finite and >= 0, got {reg}")
        self.reg2 = float(reg) ** 2 if kind == "min_norm_reg" else 0.0
        if out is None:
            out = np.zeros(self.n)
        elif out.shape != (self.n,) or out.dtype != np.float64:
            raise ValueError(f"out: expected a ({self.n},) float64 array, got {out.shape} {out.dtype}")
        out[:] = 0.0
        self.tau = out
        self._a = np.zeros(self.n)
        self._m = np.zeros(self.n, dtype=bool)
        self.clamped = np.zeros(self.n, dtype=bool)  # joints clamped in the last call
        self.clamped_last = False
        self.n_clamp = np.zeros(self.n, dtype=np.int64)  # per joint, since reset
        self.n_clamp_calls = 0  # calls with any clamp, since reset
        self._call = {"paper": self._paper, "min_norm": self._min_norm, "sign_l1": self._sign_l1,
                      "min_norm_reg": self._min_norm}[kind]

    def reset(self) -> None:
        """Clear the clamp counters and flags and set tau_PSS to zero."""
        self.n_clamp[:] = 0
        self.n_clamp_calls = 0
        self.clamped[:] = False
        self.clamped_last = False
        self.tau[:] = 0.0

    def __call__(self, dtheta_e: np.ndarray, p: float) -> float:
        """tau_PSS for th_e' (n,) rad/s and the power p (W) into ``self.tau`` (Nm); returns
        p_sl = th_e'^T tau_PSS (W), with the sign of p and |p_sl| <= |p|."""
        return self._call(dtheta_e, p)

    # ----------------------------------------------------------------- per kind
    def _clip_count(self, dtheta_e) -> float:
        tau = self.tau
        if self.bounded:
            np.abs(tau, out=self._a)
            np.greater(self._a, self.p_d, out=self.clamped)
            if self.clamped.any():
                np.minimum(tau, self.p_d, out=tau)
                np.maximum(tau, self._neg_p_d, out=tau)
                self.n_clamp += self.clamped
                self.n_clamp_calls += 1
                self.clamped_last = True
                return float(dtheta_e @ tau)
        self.clamped_last = False
        return float(dtheta_e @ tau)

    def _zero(self) -> float:
        self.tau[:] = 0.0
        self.clamped[:] = False
        self.clamped_last = False
        return 0.0

    def _paper(self, dtheta_e, p) -> float:
        a = np.abs(dtheta_e, out=self._a)
        active = np.greater(a, self.eps, out=self._m)
        r = int(np.count_nonzero(active))
        if r == 0 or p == 0.0:
            return self._zero()
        tau = self.tau
        tau[:] = 0.0
        np.divide(p / r, dtheta_e, out=tau, where=active)
        if not self.bounded:
            self.clamped_last = False
            return p if r == self.n else float(dtheta_e @ tau)
        return self._clip_count(dtheta_e)

    def _min_norm(self, dtheta_e, p) -> float:
        s2 = float(dtheta_e @ dtheta_e)
        if s2 <= self.eps * self.eps * self.n or p == 0.0:
            return self._zero()
        c = p / (s2 + self.reg2)
        np.multiply(dtheta_e, c, out=self.tau)
        # max_i |tau_i| <= |c| |th_e'|: below the smallest bound no element can be clipped
        if self.bounded and abs(c) * math.sqrt(s2) > self._p_d_min:
            return self._clip_count(dtheta_e)
        if self.clamped_last:
            self.clamped_last = False
            self.clamped[:] = False
        return c * s2  # th_e'^T tau

    def _sign_l1(self, dtheta_e, p) -> float:
        tau = self.tau
        np.sign(dtheta_e, out=tau)
        tau *= self._w  # sign(th_e') w
        S = float(dtheta_e @ tau)  # = w^T |th_e'| (the same products, exactly)
        if S <= self._eps_wsum or p == 0.0:
            return self._zero()
        s = p / S
        if self.bounded and abs(s) > 1.0:
            s = 1.0 if s > 0.0 else -1.0
            np.not_equal(tau, 0.0, out=self.clamped)  # |th_e'_i| > 0
            self.n_clamp += self.clamped
            self.n_clamp_calls += 1
            self.clamped_last = True
            tau *= s
            return s * S
        if self.clamped_last:
            self.clamped_last = False
            self.clamped[:] = False
        tau *= s
        return p
