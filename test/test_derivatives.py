"""umvic_ros.model.derivatives: ID rates along a trajectory, link acceleration/jerk, Tustin filter.

References: (1) a closed-form vertical 2-link arm evaluated in exact Taylor ("jet") arithmetic,
(2) an 8th-order finite difference in t of pinocchio's ID along analytic sinusoids (7 joints),
(3) the plant vector field of test/plant.py (link jerk), (4) the exact frequency response of the
Tustin recursion.
"""

import math

import numpy as np
import pytest

from plant import SpongPlant
from test_model import TWO_LINK
from umvic_ros.model import ArmModel, SeaParameters
from umvic_ros.model.derivatives import RigidBodyRates, TustinDifferentiator


class Jet:
    """Truncated Taylor arithmetic: (f, f', f'') of a scalar function of t."""

    def __init__(self, a0, a1=0.0, a2=0.0):
        self.c = (float(a0), float(a1), float(a2))

    @staticmethod
    def lift(x):
        return x if isinstance(x, Jet) else Jet(x)

    def __add__(self, o):
        o = Jet.lift(o)
        return Jet(*(a + b for a, b in zip(self.c, o.c)))

    __radd__ = __add__

    def __neg__(self):
        return Jet(*(-a for a in self.c))

    def __sub__(self, o):
        return self + (-Jet.lift(o))

    def __rsub__(self, o):
        return Jet.lift(o) - self

    def __mul__(self, o):
        o = Jet.lift(o)
        a, b = self.c, o.c
        return Jet(a[0] * b[0], a[1] * b[0] + a[0] * b[1], a[2] * b[0] + 2 * a[1] * b[1] + a[0] * b[2])

    __rmul__ = __mul__


def jsin(x):
    s, c = math.sin(x.c[0]), math.cos(x.c[0])
    return Jet(s, c * x.c[1], c * x.c[2] - s * x.c[1] ** 2)


def jcos(x):
    s, c = math.sin(x.c[0]), math.cos(x.c[0])
    return Jet(c, -s * x.c[1], -s * x.c[2] - c * x.c[1] ** 2)


P = dict(m1=2.0, m2=1.5, l1=0.5, lc1=0.25, lc2=0.2, I1=0.02, I2=0.01)
G0 = 9.81


@pytest.fixture(scope="module")
def two_link():
    urdf = TWO_LINK.format(**P)
    sea = SeaParameters(joint_names=("j1", "j2"), K=[200, 200], D=[0.5, 0.5], J=[0.1, 0.1], tau_max=[50, 50])
    return ArmModel(urdf_string=urdf, sea=sea, tip_frame="")


def closed_form(q, v, w, a):
    """F = M(q) a + C(q, v) w + g(q) of the 2-link arm (standard Christoffel C), any number type."""
    m1, m2, l1, lc1, lc2, I1, I2 = (P[k] for k in ("m1", "m2", "l1", "lc1", "lc2", "I1", "I2"))
    c2, s2 = jcos(q[1]), jsin(q[1])
    M11 = I1 + I2 + m1 * lc1**2 + m2 * (l1**2 + lc2**2) + 2 * m2 * l1 * lc2 * c2
    M12 = I2 + m2 * lc2**2 + m2 * l1 * lc2 * c2
    M22 = I2 + m2 * lc2**2
    h = -m2 * l1 * lc2 * s2
    g1 = (m1 * lc1 + m2 * l1) * G0 * jcos(q[0]) + m2 * lc2 * G0 * jcos(q[0] + q[1])
    g2 = m2 * lc2 * G0 * jcos(q[0] + q[1])
    F1 = M11 * a[0] + M12 * a[1] + h * v[1] * w[0] + h * (v[0] + v[1]) * w[1] + g1
    F2 = M12 * a[0] + M22 * a[1] - h * v[0] * w[0] + g2
    return [F1, F2]


def jets(x0, x1, x2):
    return [Jet(a, b, c) for a, b, c in zip(x0, x1, x2)]


def rates(F):
    return tuple(np.array([f.c[k] for f in F]) for k in range(3))


def test_closed_form_matches_pinocchio(two_link):
    rng = np.random.default_rng(0)
    for _ in range(10):
        q, v, a = rng.uniform(-2, 2, 2), rng.normal(size=2), rng.normal(size=2)
        F = rates(closed_form(jets(q, 0 * q, 0 * q), jets(v, 0 * v, 0 * v), jets(v, 0 * v, 0 * v), jets(a, 0 * a, 0 * a)))[0]
        np.testing.assert_allclose(two_link.inverse_dynamics(q, v, a), F, rtol=1e-12, atol=1e-12)
        w = rng.normal(size=2)
        Cw = two_link.coriolis_matrix(q, v) @ w
        # pinocchio's C is the Christoffel one: C(q, v) w = C(q, w) v (the mixed form relies on it)
        np.testing.assert_allclose(Cw, two_link.coriolis_matrix(q, w) @ v, atol=1e-13)
        F = rates(closed_form(jets(q, 0 * q, 0 * q), jets(v, 0 * v, 0 * v), jets(w, 0 * w, 0 * w), jets(a, 0 * a, 0 * a)))[0]
        np.testing.assert_allclose(two_link.mass_matrix(q) @ a + Cw + two_link.gravity(q), F, rtol=1e-12, atol=1e-12)


def test_inverse_dynamics_rates_against_closed_form_two_link(two_link):
    rb = RigidBodyRates(two_link)
    rng = np.random.default_rng(1)
    worst1 = worst2 = 0.0
    for _ in range(50):
        q, dq, ddq, d3q, d4q = rng.uniform(-2, 2, 2), *(rng.normal(scale=s, size=2) for s in (1.5, 5.0, 30.0, 200.0))
        ID, dID, ddID = rates(closed_form(jets(q, dq, ddq), jets(dq, ddq, d3q), jets(dq, ddq, d3q), jets(ddq, d3q, d4q)))
        tau, dtau, ddtau = rb.inverse_dynamics_rates(q, dq, ddq, d3q, d4q)
        np.testing.assert_allclose(tau, ID, rtol=1e-12, atol=1e-11)
        worst1 = max(worst1, np.abs(dtau - dID).max() / np.abs(dID).max())
        worst2 = max(worst2, np.abs(ddtau - ddID).max() / np.abs(ddID).max())
    assert worst1 < 1e-10  # measured 1.4e-11
    assert worst2 < 2e-9  # measured 2.3e-10


def test_mixed_dynamics_rates_against_closed_form_two_link(two_link):
    rb = RigidBodyRates(two_link)
    rng = np.random.default_rng(2)
    for _ in range(50):
        q, dq, ddq, d3q = rng.uniform(-2, 2, 2), *(rng.normal(scale=s, size=2) for s in (1.5, 5.0, 30.0))
        w, dw, ddw = (rng.normal(scale=s, size=2) for s in (1.0, 3.0, 10.0))
        a, da, dda = (rng.normal(scale=s, size=2) for s in (3.0, 10.0, 30.0))
        F, dF, ddF = rates(closed_form(jets(q, dq, ddq), jets(dq, ddq, d3q), jets(w, dw, ddw), jets(a, da, dda)))
        f, df, ddf = rb.mixed_dynamics_rates(q, dq, ddq, d3q, w, dw, ddw, a, da, dda)
        np.testing.assert_allclose(f, F, rtol=1e-12, atol=1e-11)
        np.testing.assert_allclose(df, dF, rtol=0, atol=1e-10 * np.abs(dF).max())
        np.testing.assert_allclose(ddf, ddF, rtol=0, atol=1e-8 * np.abs(ddF).max())


def fd_rates(F, t, H):
    """8th-order central differences (1st, 2nd derivative) of F at t."""
    c1 = np.array([1 / 280, -4 / 105, 1 / 5, -4 / 5, 0, 4 / 5, -1 / 5, 4 / 105, -1 / 280])
    c2 = np.array([-1 / 560, 8 / 315, -1 / 5, 8 / 5, -205 / 72, 8 / 5, -1 / 5, 8 / 315, -1 / 560])
    vals = np.array([F(t + k * H) for k in range(-4, 5)])
    return c1 @ vals / H, c2 @ vals / H**2


@pytest.fixture(scope="module")
def arm():
    return ArmModel()


def test_rates_against_finite_differences_along_trajectories_7_joints(arm):
    """ID and the ESP-style mixed form along analytic sinusoids; the reference's own error is ~1e-9."""
    rb = RigidBodyRates(arm)
    rng = np.random.default_rng(3)

    def sinus(q0):
        A, w, ph = rng.uniform(0.1, 0.8, 7), rng.uniform(0.5, 8.0, 7), rng.uniform(0, 6, 7)
        return lambda t, k: q0 * (k == 0) + A * w**k * np.sin(w * t + ph + k * np.pi / 2)

    for _ in range(10):
        q0 = rng.uniform(arm.q_min * 0.7, arm.q_max * 0.7)
        tr, td = sinus(q0), sinus(q0)
        t = 0.3
        d1, d2 = fd_rates(lambda s: arm.inverse_dynamics(tr(s, 0), tr(s, 1), tr(s, 2)), t, 2e-3)
        _, dtau, ddtau = rb.inverse_dynamics_rates(*(tr(t, k) for k in range(5)))
        assert np.abs(dtau - d1).max() <= 1e-9 * np.abs(d1).max()
        assert np.abs(ddtau - d2).max() <= 1e-8 * np.abs(d2).max()  # measured 1.3e-10

        def mixed(s):
            q = tr(s, 0)
            return arm.mass_matrix(q) @ td(s, 2) + arm.coriolis_matrix(q, tr(s, 1)) @ td(s, 1) + arm.gravity(q)

        m1, m2 = fd_rates(mixed, t, 2e-3)
        f, df, ddf = rb.mixed_dynamics_rates(*(tr(t, k) for k in range(4)), *(td(t, k) for k in (1, 2, 3)),
                                             *(td(t, k) for k in (2, 3, 4)))
        np.testing.assert_allclose(f, mixed(t), rtol=0, atol=1e-10 * np.abs(f).max())
        assert np.abs(df - m1).max() <= 1e-9 * np.abs(m1).max()
        assert np.abs(ddf - m2).max() <= 1e-8 * np.abs(m2).max()  # measured 7.6e-11


@pytest.mark.parametrize("D", [0.0, 1.0])
def test_link_acceleration_and_jerk_against_plant_vector_field(arm, D):
    """q'' from the state is the plant's; q''' = d/dt q'' along the plant's vector field
    (D = 0: static in the state; D > 0: needs the current motor torque)."""
    Dv = np.full(7, D)
    sea = arm.sea.with_values(D=np.where(Dv > 0, Dv, 1.0))  # SeaParameters wants D > 0
    model = ArmModel(sea=sea)
    plant = SpongPlant(model, D=Dv)
    rb = RigidBodyRates(model)
    rng = np.random.default_rng(4)
    for _ in range(5):
        q = rng.uniform(arm.q_min * 0.7, arm.q_max * 0.7)
        x = np.concatenate([q, rng.normal(size=7), q + rng.normal(scale=0.02, size=7), rng.normal(size=7)])
        tau_m = rng.normal(scale=10, size=7)
        n = 7
        qq, dq, th, dth = x[:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n:]
        ddq_true, _ = plant.accelerations(qq, dq, th, dth, tau_m, np.zeros(n))
        ddq = rb.link_acceleration(qq, dq, th, dth, damping=D > 0)
        np.testing.assert_allclose(ddq, ddq_true, rtol=0, atol=1e-10 * np.abs(ddq_true).max())
        # jerk by a central difference along the vector field
        h = 1e-6
        f = plant._f(x, tau_m, np.zeros(n))

        def acc(y):
            return plant.accelerations(y[:n], y[n:2 * n], y[2 * n:3 * n], y[3 * n:], tau_m, np.zeros(n))[0]

        jerk_true = (acc(x + h * f) - acc(x - h * f)) / (2 * h)
        jerk = rb.link_jerk(qq, dq, ddq, th, dth, tau_m=tau_m if D > 0 else None)
        np.testing.assert_allclose(jerk, jerk_true, rtol=0, atol=1e-6 * np.abs(jerk_true).max())
        if D > 0:  # the D = 0 design jerk misses D (th'' - q''): visibly different on this state
            assert np.abs(rb.link_jerk(qq, dq, ddq, th, dth) - jerk_true).max() > 1e-3 * np.abs(jerk_true).max()


def test_tustin_differentiator_exact_frequency_response_and_api():
    T, tau = 5e-4, 1.0 / (2 * np.pi * 100.0)
    w = np.array([2 * np.pi * 2.0, 2 * np.pi * 20.0])  # two channels
    f = TustinDifferentiator(2, tau)
    out = None
    N = 4000
    for k in range(N):
        out = f.update(np.sin(w * k * T), T)
    z = np.exp(1j * w * T)
    a = (2 * tau - T) / (2 * tau + T)
    H = (2 / (2 * tau + T)) * (1 - 1 / z) / (1 - a / z)  # transfer function of the recursion
    expect = np.imag(H * np.exp(1j * w * (N - 1) * T))
    np.testing.assert_allclose(out, expect, atol=1e-9 * w.max())
    # and it approximates s / (tau s + 1) (Tustin warping ~ (w T)^2 / 12)
    Hc = 1j * w / (1j * w * tau + 1)
    assert np.all(np.abs(H - Hc) <= 1e-3 * np.abs(Hc))
    # a repeated sample (dt = 0) keeps the output; first update initialises (no spike)
    before = out.copy()
    np.testing.assert_array_equal(f.update(np.zeros(2), 0.0), before)
    g = TustinDifferentiator.from_cutoff(3, [50.0, 100.0, 200.0])
    np.testing.assert_array_equal(g.update(np.ones(3), T), np.zeros(3))
    with pytest.raises(ValueError, match="tau"):
        TustinDifferentiator(2, [0.01, -1.0])
    with pytest.raises(ValueError, match="cutoff_hz"):
        TustinDifferentiator.from_cutoff(2, float("nan"))
