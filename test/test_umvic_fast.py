"""The fast step of umvic.py / gains.py / pss.py against the plain formulas (issue 3, step time).

The step computes the scalar products of p_ss (17), (38), the held PSS power and V (13) as
entries of one matrix product, V with pinocchio's O(n) kinetic energy, and the bring-up gain
ramp with whole-array updates. These tests recompute the same quantities the plain way (V with
M(q) from the CRBA, every product separately, the per-entry ramp path) at random states of the
7-joint arm and require agreement to 1e-12 relative to the size of the terms (the ramp: bit for
bit). ``test_outputs_match_stored_expectation`` compares torques and record signals over a fixed
sequence of states with those of the code before the fast paths (test/data/umvic_step_expected.npz,
written by ``python test/test_umvic_fast.py OUT.npz`` with that code on the path).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from umvic_ros.control.gains import schedule as G
from umvic_ros.control.gains.gainset import PJ, PM
from umvic_ros.control.gains.schedule import GainSchedule
from umvic_ros.control.interface import MeasuredState, Reference
from umvic_ros.params import build_controller
from umvic_ros.model import ArmModel

K_PM = np.array([200.0, 200.0, 200.0, 200.0, 40.0, 40.0, 40.0])
K_DM = np.array([12.0, 12.0, 12.0, 12.0, 2.4, 2.4, 2.4])
K_PJ = np.array([150.0, 150.0, 150.0, 150.0, 30.0, 30.0, 30.0])
K_DJ = np.array([15.0, 15.0, 15.0, 15.0, 0.75, 0.75, 0.75])
Q0 = np.array([0.0, -0.9, 0.0, 1.8, 0.0, 0.6, 0.0])
N_STATES = 150
DT = 5e-4


@pytest.fixture(scope="module")
def model():
    return ArmModel()


def _params(initial_scale=1.0):
    return {"gains": {"K_PM": K_PM.tolist(), "K_DM": K_DM.tolist(), "K_PJ": K_PJ.tolist(), "K_DJ": K_DJ.tolist(),
                      "ramp_time": 0.05, "initial_scale": initial_scale}}


def _random_samples(model, rng, n):
    """(state, ref) pairs about Q0: errors up to 0.05 rad, velocities up to 1 rad/s."""
    out = []
    for _ in range(n):
        qd = Q0 + rng.uniform(-0.3, 0.3, 7)
        ref = Reference(qd, rng.uniform(-0.5, 0.5, 7), rng.uniform(-1, 1, 7), rng.uniform(-2, 2, 7),
                        rng.uniform(-4, 4, 7))
        q = qd + rng.uniform(-0.05, 0.05, 7)
        th = q + np.asarray(model.gravity(q)) / model.sea.K + rng.uniform(-0.02, 0.02, 7)
        out.append((MeasuredState(q, rng.uniform(-1, 1, 7), th, rng.uniform(-1, 1, 7)), ref))
    return out


@pytest.mark.parametrize("name", ["umvic", "motor_pd", "umvic_full_model"])
@pytest.mark.parametrize("initial_scale", [1.0, 0.25])  # constant gains / gains ramping (38)
def test_record_matches_plain_formulas(model, name, initial_scale):
    """V (13) with M(q), p_ss (17), p_sse (38), the held power and psi, recomputed term by term."""
    rng = np.random.default_rng(7)
    ctrl = build_controller(name, model, _params(initial_scale))
    J, D, K = (np.asarray(a, float) for a in (model.sea.J, model.sea.D, model.sea.K))
    samples = _random_samples(model, rng, N_STATES)
    ctrl.reset(0.0, samples[0][0])
    link = name != "motor_pd"
    n_ramp = 0
    for k, (s, ref) in enumerate(samples):
        t = (k + 1) * DT
        out = ctrl.step(t, s, ref)
        r = out.record
        thE, dthE, qES, dqE = (np.array(r[k_]) for k_ in ("theta_E", "dtheta_E", "q_ES", "dq_E"))
        Kpm, Kpj, Kdj = np.array(r["K_PM"]), np.array(r["K_PJ"]), np.array(r["K_DJ"])
        M = model.mass_matrix(s.q)
        V = 0.5 * (s.dq @ M @ s.dq + dthE @ (J * dthE) + thE @ (Kpm * thE) + (qES @ (Kpj * qES) if link else 0.0))
        scale_V = 0.5 * (abs(s.dq) @ np.abs(M) @ abs(s.dq) + dthE @ (J * dthE) + thE @ (Kpm * thE)
                         + qES @ (Kpj * qES))
        assert abs(r["V"] - V) <= 1e-12 * scale_V, (k, r["V"], V)
        assert r["V"] == pytest.approx(ctrl.lyapunov(s), rel=1e-12, abs=1e-15)
        v2 = s.dq @ s.dq + dthE @ dthE
        assert r["psi"] == pytest.approx(np.sqrt(2.0 * r["E_psi"] / v2), rel=1e-12, abs=0.0)
        if not link:
            assert r["p_ss"] == 0.0 and r["p_sse"] == 0.0
            continue
        g = model.gravity(s.q)
        terms = [s.dq * (g - K * (s.theta - s.q) - D * s.dtheta),
                 dthE * (K * thE - K * qES + Kpj * qES + (Kdj - D) * dqE), -dqE * (Kpj * qES)]
        p_ss = sum(float(x.sum()) for x in terms)
        scale = sum(float(np.abs(x).sum()) for x in terms) + sum(
            float(np.abs(s.dq * y).sum()) for y in (g, K * (s.theta - s.q), D * s.dtheta))
        assert abs(r["p_ss"] - p_ss) <= 1e-12 * scale, (k, r["p_ss"], p_ss)
        dK = (np.array(r["dK_PM"]), np.array(r["dK_PJ"]))
        p38 = 0.5 * (thE @ (dK[0] * thE) + qES @ (dK[1] * qES))
        n_ramp += p38 != 0.0
        assert abs(r["p_sse"] - (r["p_ss"] - p38)) <= 1e-12 * (scale + abs(p38))
        # p_sl is the power of the PSS torque (th_e' = -th_E')
        assert r["p_sl"] == pytest.approx(-dthE @ np.array(r["tau_pss"]), rel=1e-12, abs=1e-15)
    if initial_scale < 1.0 and link:
        assert n_ramp > 10  # the ramp (38) term was exercised


class _PerEntryOnly(GainSchedule):
    """The per-entry ramp path only (grouped mode never entered)."""

    def _group_init(self):
        self._grouped = False


class _CheckedTables(GainSchedule):
    """After every rebuild, the compact tables equal their element-by-element construction."""

    rebuilds = 0

    def _compact(self):
        super()._compact()
        if self._ent is None:
            return
        f = lambda a, i: float(a.flat[i])  # noqa: E731
        want = [[int(i), int(i % self.n), bool(i // self.n in (PM, PJ)), f(self._start, i), f(self._delta, i),
                 f(self._s, i), True] for i in np.flatnonzero(self._active)]
        assert self._ent == want
        if self._grouped:
            gmap, start, delta = np.zeros(self._K_flat.size, np.intp), self.gains.array.copy(), np.zeros((4, self.n))
            for gi in range(1, len(self._g_s)):
                for m in self._g_members[gi]:
                    e = self._ent[m]
                    gmap[e[0]], start.flat[e[0]], delta.flat[e[0]] = gi, e[3], e[4]
            assert np.array_equal(self._gmap.reshape(-1), gmap)
            assert self._gstart.tobytes() == start.tobytes() and self._gdelta.tobytes() == delta.tobytes()
        type(self).rebuilds += 1


@pytest.mark.parametrize("ramp_time", [0.2, 0.25])  # 1 / 0.25 = 4: the power-of-two rate form
def test_grouped_ramp_bit_identical(model, ramp_time):
    """The grouped whole-array ramp equals the per-entry path bit for bit, through holds
    (th_E' ~ 0 with joints away from rest: groups split), a trigger-like decrease and a restore."""
    targets = {"K_PM": K_PM, "K_DM": K_DM, "K_PJ": K_PJ, "K_DJ": K_DJ}
    kw = dict(ramp_time=ramp_time, joint_names=model.joint_names, initial_scale=0.25, rest_velocity=0.01,
              rest_error=2e-3)
    a, b = _CheckedTables(targets, **kw), _PerEntryOnly(targets, **kw)
    rng = np.random.default_rng(3)
    a.reset(0.0)
    b.reset(0.0)
    n_grouped = n_held = max_groups = 0
    for k in range(1800):
        t = (k + 1) * DT
        thE = rng.uniform(-4e-3, 4e-3, 7)
        qES = rng.uniform(-4e-3, 4e-3, 7)
        # |th_E'| > rest_velocity (moving) except every third 40-step window (th_E' ~ 0: holds)
        dthE = rng.choice([-1.0, 1.0], 7) * rng.uniform(0.011, 0.05, 7) * (0.1 if (k // 40) % 3 == 2 else 1.0)
        if k == 500:
            for s in (a, b):
                s.set_targets({"K_PJ": K_PJ * 0.1})
        if k == 700:
            for s in (a, b):
                s.set_targets({"K_PJ": K_PJ})
        n_grouped += a._grouped and a.ramping
        Ka, dKa, ra = a.update(t, thE, dthE, qES)
        Kb, dKb, rb = b.update(t, thE, dthE, qES)
        n_held += bool(b.suspended.any())
        max_groups = max(max_groups, len(a._g_s) - 1 if a._grouped else 0)
        assert np.array_equal(Ka.array, Kb.array) and np.array_equal(dKa.array, dKb.array), k
        assert ra == rb and a.ramping == b.ramping and np.array_equal(a.suspended, b.suspended), k
    assert a.suspended_updates == b.suspended_updates
    assert n_grouped > 600 and n_held > 10 and max_groups >= 3  # holds split the groups
    assert np.array_equal(a.gains.array, a.targets.array)  # every ramp finished
    assert G.FEW_RAMPS >= 28 and _CheckedTables.rebuilds >= 4  # reset, decrease, restore, ends


def test_gravity_rates_preallocated_bit_identical(model):
    """model.arm.GravityRates (used by the simplified conversion) = ArmModel.gravity_rates."""
    from umvic_ros.model.arm import GravityRates

    gr = GravityRates(model)
    rng = np.random.default_rng(11)
    out = np.zeros((3, 7))
    for k in range(100):
        q = rng.uniform(model.q_min, model.q_max)
        dq = np.zeros(7) if k == 0 else rng.uniform(-1.0, 1.0, 7)
        ddq = rng.uniform(-2.0, 2.0, 7)
        gr(q, dq, ddq, *out)
        ref = model.gravity_rates(q, dq, ddq)
        for a, b in zip(out, ref):
            assert np.array_equal(a, b), k


def test_fast_rigid_body_rates_bit_identical(model):
    """model.derivatives.FastRigidBodyRates (umvic_full_model, esp) = RigidBodyRates."""
    from umvic_ros.model.derivatives import FastRigidBodyRates, RigidBodyRates

    slow, fast = RigidBodyRates(model), FastRigidBodyRates(model)
    rng = np.random.default_rng(5)
    for k in range(100):
        q = rng.uniform(model.q_min, model.q_max)
        x = [rng.uniform(-s, s, 7) * (k % 4 != 0) for s in (1.0, 3.0, 10.0, 30.0)]  # every 4th at rest
        a = slow.inverse_dynamics_rates(q, *x)
        b = fast.inverse_dynamics_rates(q, *x)
        assert all(np.array_equal(u, v) for u, v in zip(a, b)), k
        y = [rng.uniform(-s, s, 7) for s in (1.0, 2.0, 5.0, 1.0, 2.0, 5.0)]
        a = slow.mixed_dynamics_rates(q, x[0], x[1], x[2], y[0], y[1], y[2], y[3], y[4], y[5])
        b = fast.mixed_dynamics_rates(q, x[0], x[1], x[2], y[0], y[1], y[2], y[3], y[4], y[5])
        assert all(np.array_equal(u, v) for u, v in zip(a, b)), k


EXPECTED = Path(__file__).parent / "data" / "umvic_step_expected.npz"
_EXP_KEYS = ("V", "p_ss", "p_sse", "p_sl", "E_psi", "E_deficit", "tau_pss")


#: the umvic options the stored expectation was written with (the defaults of that code): the
#: sign_l1 PSS (reg unused) and the pre-tank store (``tank_ledger: legacy``, from 0 J; its bound
#: was inf, which the loader now refuses: 1e9 J is never reached, the same outputs)
EXPECTATION_OPTIONS = {"pss_distribution": "sign_l1", "tank_ledger": "legacy", "E_psi0": 0.0, "E_psi_max": 1e9}


def _expectation_run(model) -> dict:
    """tau and record signals of umvic, motor_pd, umvic_full_model over 120 seeded states (gains
    ramping for the first 60), prepare() before every second step; the options pinned to
    ``EXPECTATION_OPTIONS``."""
    rng = np.random.default_rng(2026)
    samples = _random_samples(model, rng, 120)
    out = {}
    for name in ("umvic", "motor_pd", "umvic_full_model"):
        p = _params(0.25)
        p["gains"]["ramp_time"] = 0.03
        p["umvic"] = dict(EXPECTATION_OPTIONS)
        ctrl = build_controller(name, model, p)
        ctrl.reset(0.0, samples[0][0])
        rows = {k: [] for k in ("tau",) + _EXP_KEYS}
        for k, (s, ref) in enumerate(samples):
            t = (k + 1) * DT
            if k % 2:
                ctrl.prepare(t, ref)
            o = ctrl.step(t, s, ref)
            rows["tau"].append(np.array(o.tau))
            for key in _EXP_KEYS:
                rows[key].append(np.array(o.record.get(key, 0.0), float))
        out.update({f"{name}/{k}": np.array(v) for k, v in rows.items()})
    return out


def test_outputs_match_stored_expectation(model):
    """The fast step against the pre-optimisation code's outputs, with the options they were made
    with (``EXPECTATION_OPTIONS``): 1e-12 relative per signal (other BLAS builds; the code before
    the energy tank gives the same bits as this one with these options)."""
    expected = np.load(EXPECTED)
    got = _expectation_run(model)
    assert set(got) == set(expected.files)
    for key in expected.files:
        e, g = expected[key], got[key]
        scale = max(float(np.max(np.abs(e))), 1e-300)
        assert float(np.max(np.abs(g - e))) <= 1e-12 * scale, key


if __name__ == "__main__":  # regenerate: python test/test_umvic_fast.py OUT.npz
    import sys

    np.savez_compressed(sys.argv[1], **_expectation_run(ArmModel()))
