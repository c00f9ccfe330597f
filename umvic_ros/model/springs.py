"""Spring laws of a series-elastic joint: the torque tau_s = f(delta) of the deflection delta = th - q.

``LinearSpring`` is the SEA file's constant K. ``CubicSpring`` is a hardening spring
f(delta) = K0 delta + K3 delta^3 per joint. Both give the *secant* stiffness K(delta) = f(delta) / delta,
the K(t) of the paper's section V.B, so that K(t) (th - q) is the spring torque.
"""

from __future__ import annotations

import numpy as np


class LinearSpring:
    """tau_s = K delta with the constant per-joint K (Nm/rad)."""

    nonlinear = False

    def __init__(self, K: np.ndarray) -> None:
        """Args: K: (n,) stiffness, Nm/rad."""
        self.K = np.asarray(K, dtype=float)

    def secant(self, delta: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Write K into ``out`` (n,) and return it (the secant of a linear spring is K, for any
        deflection ``delta``)."""
        out[:] = self.K
        return out


class CubicSpring:
    """Hardening spring f(delta) = K0 delta + K3 delta^3 per joint (K0 = the SEA file's K).

    Secant K(delta) = K0 + K3 delta^2; tangent f'(delta) = K0 + 3 K3 delta^2; f'' = 6 K3 delta.
    Units: K0 Nm/rad, K3 Nm/rad^3, delta rad.
    """

    nonlinear = True

    def __init__(self, K0: np.ndarray, K3: np.ndarray) -> None:
        """Args: K0: (n,) linear stiffness; K3: (n,) cubic coefficient (>= 0 for a hardening spring)."""
        self.K0 = np.asarray(K0, dtype=float)
        self.K3 = np.asarray(K3, dtype=float)

    def torque(self, delta):
        """f(delta) (Nm) for the deflection delta = th - q (rad), element-wise."""
        return self.K0 * delta + self.K3 * delta**3

    def secant(self, delta, out=None):
        """K(delta) = f(delta) / delta, into ``out`` when given (Nm/rad)."""
        r = self.K0 + self.K3 * delta * delta
        if out is None:
            return r
        out[:] = r
        return out

    def tangent(self, delta):
        """f'(delta) (Nm/rad)."""
        return self.K0 + 3.0 * self.K3 * delta * delta

    def curvature(self, delta):
        """f''(delta) (Nm/rad^2)."""
        return 6.0 * self.K3 * delta

    def inverse(self, tau):
        """The deflection delta (rad) with f(delta) = tau (Nm), element-wise (Newton from
        tau / K0, at most 30 iterations; f is monotone for K0 > 0, K3 >= 0)."""
        d = tau / self.K0
        for _ in range(30):
            step = (self.torque(d) - tau) / self.tangent(d)
            d = d - step
            if np.max(np.abs(step)) <= 1e-15 * (1.0 + np.max(np.abs(d))):
                break
        return d
