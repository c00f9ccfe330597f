"""Link-to-motor references of the UMVIC law: th_d, th_d', th_d'' and tau_MD's reference part.

A conversion turns the link reference q_d (and its derivatives, ``Reference``) into the motor
reference th_d that eq. (5) tracks, and the reference part of tau_MD (8),
``tau_md_ref = J th_d'' + D (th_d' - q_d') (+ K (th_d - q_d) for a linear spring)``.

``simplified``  eqs. (9), (32), (33): th_d = q_d + K^-1 g(q_d) and its time derivatives
                (nonlinear spring: th_d - q_d = f^-1(g(q_d)), the static deflection).
``full_model``  th_d = q_d + phi with the filter K phi + D phi' = ID(q_d) = M(q_d) q_d'' + C q_d' + g(q_d)
                (the full link equation at q = q_d; the paper's Fig. 7 comparator).
``switching`` / ``linear_c0``  the state-dependent conversion of ``switching.SwitchingConversion``.

The reference-only conversions cache their result per (t, reference), so ``prepare(t, ref)``
ahead of ``step(t, ..., ref)`` moves their cost off the state-to-torque path. Arrays are (n,)
float64 in the model's joint order; rad, rad/s, rad/s^2, Nm.
"""

from __future__ import annotations

import numpy as np

from umvic_ros.control.interface import Reference

CONVERSIONS = ("simplified", "full_model", "switching", "linear_c0")


class ConversionError(ValueError):
    """A conversion cannot be built with the given spring or options."""


class _ReferenceConversion:
    """Base of the reference-only conversions: th_d, th_d', th_d'' and tau_MD's reference part
    ``tau_md_ref`` = J th_d'' + D (th_d' - q_d') (+ K (th_d - q_d) for a linear spring), cached
    per (t, reference) so that ``prepare`` and ``step`` share one evaluation."""

    state_dependent = False

    def __init__(self, model, spring) -> None:
        n = model.n
        self.model = model
        self.spring = spring
        self.J = np.asarray(model.sea.J, dtype=float)
        self.D = np.asarray(model.sea.D, dtype=float)
        self.K = np.asarray(model.sea.K, dtype=float)
        # rows th_d, th_d', q_d, q_d' (the law subtracts the measured [th, th', q, q'] in one call)
        self.Dref = np.full((4, n), np.nan)
        self.theta_d, self.dtheta_d = self.Dref[0], self.Dref[1]
        self.ddtheta_d = np.zeros(n)
        self.tau_md_ref = np.zeros(n)
        self._w_md = np.zeros(n)
        self._t: float | None = None
        self._ref: Reference | None = None
        self._q, self._dq = self.Dref[2], self.Dref[3]
        self._ddq = np.full(n, np.nan)
        self.n_prepared_hits = 0
        self.n_computed = 0

    def reset(self) -> None:
        """Forget the cached evaluation and clear the counters ``n_prepared_hits`` (cache hits)
        and ``n_computed``."""
        self._t = None
        self._ref = None
        self.n_prepared_hits = 0
        self.n_computed = 0

    def evaluate(self, t: float, ref: Reference) -> None:
        """Make theta_d, dtheta_d, ddtheta_d (rad, rad/s, rad/s^2) and tau_md_ref (Nm) those of
        (t, ref). Cached: the same t with the same reference object, or equal q_d, q_d', q_d'',
        reuses the last evaluation."""
        if t == self._t and (ref is self._ref or (
                np.array_equal(ref.q, self._q) and np.array_equal(ref.dq, self._dq)
                and np.array_equal(ref.ddq, self._ddq))):
            self.n_prepared_hits += 1
            return
        self._compute(t, ref)
        self.n_computed += 1
        self._t = t
        self._ref = ref
        self._q[:] = ref.q
        self._dq[:] = ref.dq
        self._ddq[:] = ref.ddq

    def _finish(self, ref: Reference) -> None:
        # tau_MD (8), reference part; the K (th_d - q_d) term for a nonlinear spring uses the
        # measured secant and is added by the law
        T, w = self.tau_md_ref, self._w_md
        np.subtract(self.dtheta_d, ref.dq, out=T)
        T *= self.D
        T += np.multiply(self.J, self.ddtheta_d, out=w)
        if not self.spring.nonlinear:
            w = np.subtract(self.theta_d, ref.q, out=w)
            w *= self.K
            T += w


class SimplifiedConversion(_ReferenceConversion):
    """Eqs. (9), (32), (33): th_d = q_d + K^-1 g(q_d), th_d' = q_d' + K^-1 d/dt g(q_d),
    th_d'' = q_d'' + K^-1 d2/dt2 g(q_d) (ArmModel.gravity_rates). Nonlinear spring: the static
    deflection delta_d = f^-1(g_d), delta_d' = g_d'/f'(delta_d),
    delta_d'' = (g_d'' - f''(delta_d) delta_d'^2)/f'(delta_d) (= (52)-(53) with a_v1 = 1 and the
    secant at delta_d)."""

    name = "simplified"

    def __init__(self, model, spring) -> None:
        """Args: model: ``ArmModel``; spring: ``LinearSpring`` or ``CubicSpring``."""
        super().__init__(model, spring)
        from umvic_ros.model.arm import GravityRates

        self._gravity_rates = GravityRates(model)  # = model.gravity_rates, preallocated
        self._g3 = np.zeros((3, model.n))  # g, d/dt g, d2/dt2 g at q_d
        self._d3 = np.zeros((3, model.n))  # K^-1 of those (linear spring)

    def _compute(self, t, ref) -> None:
        g3 = self._g3
        g, gd, gdd = g3
        self._gravity_rates(ref.q, ref.dq, ref.ddq, g, gd, gdd)
        if self.spring.nonlinear:
            sp = self.spring
            d = sp.inverse(g)
            ft = sp.tangent(d)
            dd = gd / ft
            ddd = (gdd - sp.curvature(d) * dd * dd) / ft
        else:
            d, dd, ddd = np.divide(g3, self.K, out=self._d3)
        np.add(ref.q, d, out=self.theta_d)
        np.add(ref.dq, dd, out=self.dtheta_d)
        np.add(ref.ddq, ddd, out=self.ddtheta_d)
        self._finish(ref)


class FullModelConversion(_ReferenceConversion):
    """th_d = q_d + phi, K phi + D phi' = ID(q_d)(t) (link equation at q = q_d), see module doc.

    Exact discretisation for ID linear over the interval [t0, t1] (u = ID/K, a = K/D):
    phi1 = u1 - c/a + (phi0 - u0 + c/a) exp(-a h), c = (u1 - u0)/h. Re-evaluating the same t
    with a different reference restarts from the previous sample (no double advance).
    """

    name = "full_model"

    def __init__(self, model, spring) -> None:
        """Args: model: ``ArmModel`` (its D must be > 0: a = K / D); spring: ``LinearSpring``.
        Raises ``ConversionError`` for a nonlinear spring."""
        if spring.nonlinear:
            raise ConversionError("umvic_full_model: conversion full_model supports the linear spring only")
        super().__init__(model, spring)
        from umvic_ros.model.derivatives import FastRigidBodyRates

        self.rb = FastRigidBodyRates(model)  # = RigidBodyRates, preallocated
        n = model.n
        self.a = self.K / self.D
        self.phi = np.zeros(n)
        self.dphi = np.zeros(n)
        self._u = np.zeros(n)
        # the previous sample (t0, phi0, u0), from which the current one was advanced
        self._t0: float | None = None
        self._phi0 = np.zeros(n)
        self._u0 = np.zeros(n)
        self._tc: float | None = None  # time of phi

    def reset(self) -> None:
        """Forget the cache and the filter state: the next evaluation starts phi at ID/K."""
        super().reset()
        self._t0 = None
        self._tc = None

    def _compute(self, t, ref) -> None:
        ID, dID, _ = self.rb.inverse_dynamics_rates(ref.q, ref.dq, ref.ddq, ref.d3q, ref.d4q)
        u1 = ID / self.K
        if self._tc is None:
            self.phi[:] = u1
            self._t0, self._phi0[:], self._u0[:] = t, u1, u1
        else:
            if t != self._tc:  # advance from the current sample
                self._t0 = self._tc
                self._phi0[:] = self.phi
                self._u0[:] = self._u
            h = t - self._t0
            if h > 0.0:
                c = (u1 - self._u0) / h
                ca = c / self.a
                self.phi[:] = u1 - ca + (self._phi0 - self._u0 + ca) * np.exp(-self.a * h)
            else:
                self.phi[:] = self._phi0
        self._tc = t
        self._u[:] = u1
        np.subtract(ID, self.K * self.phi, out=self.dphi)
        self.dphi /= self.D
        ddphi = (dID - self.K * self.dphi) / self.D
        np.add(ref.q, self.phi, out=self.theta_d)
        np.add(ref.dq, self.dphi, out=self.dtheta_d)
        np.add(ref.ddq, ddphi, out=self.ddtheta_d)
        self._finish(ref)
