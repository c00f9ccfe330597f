"""The energy tank of the UMVIC law (control/umvic/tank.py) and the rest state it allows.

Closed loop on the exact reference plant (test/plant.py: RK4, 2 kHz zero-order hold), commands
clamped to Baxter's limits and handed back to the law with ``applied`` as runtime/loop.py does,
the SHIPPED gains and umvic options of config/umvic.yaml (budget E_psi0 = E_psi_max = 1 J). The
quantity checked is the ledger

    L_k = V_k + E_psi_k - W_k,     W_k = sum_j tau_e^T (q_j+1 - q_j)

(W exact for tau_e held over each step). With ``tank_ledger: held_command`` the tank integrates
the power of the command actually held over each interval (trapezoid, both ends), so
L_k+1 - L_k is the trapezoid's quadrature error, O(dt^3) per step, plus the dissipation not
credited (<= 0). Measured (6 s, 2 kHz): max rise 2.4e-9 J (slow), 1.9e-8 J (fast), 4.4e-8 J
(pulse); halving dt divides it by 8.0 (dt^3). The ``sampled`` rule leaves the ZOH error itself:
ratio 4.0 per halving (dt^2).

SAMPLING_TOL = 2e-7 J per step at 2 kHz: 4.5x the largest rise measured in these runs; it scales
as dt^3 (test_ledger_residual_is_the_sampling_error shows it is that error).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import yaml

from plant import SpongPlant
from test_umvic_closed_loop import reference  # s1/e1 sinusoids about Q0, w1 ramp

from umvic_ros.control.interface import Reference
from umvic_ros.control.umvic.tank import EnergyTank
from umvic_ros.model import ArmModel
from umvic_ros.params import build_controller
from umvic_ros.paths import config_path

DT = 5e-4
SAMPLING_TOL = 2e-7  # J per step at 2 kHz
Q0 = np.array([0.0, -0.9, 0.0, 1.8, 0.0, 0.6, 0.0])  # |g_s1| = 34 Nm
PULSE = (3.0, 3.5, np.array([0, 0, 0, 5.0, 0, 1.0, 0]))  # s, s, Nm: external torque on e1, w1


def shipped():
    return yaml.safe_load(config_path("umvic.yaml").read_text())["umvic_controller"]["ros__parameters"]


@pytest.fixture(scope="module")
def model():
    return ArmModel()


def params(gains=None, initial_scale=0.5, **umvic):
    """config/umvic.yaml's gains and umvic section (``gains``, ``umvic`` override keys); ramps of 1 s."""
    cfg = shipped()
    g = {k: list(cfg["gains"][k]) for k in ("K_PM", "K_DM", "K_PJ", "K_DJ")}
    g.update(gains or {})
    g.update(ramp_time=1.0, initial_scale=initial_scale, rest_error=1e-3)
    return {"gains": g, "umvic": {**cfg["umvic"], **umvic}}


def closed_loop(model, period, T_end, dt=DT, pulse=None, applied=True, tau_limit=None, gain_drop=None, **kw):
    """Returns (per-step rise of L, E_psi per step, steps with a clamp, the last record)."""
    plant = SpongPlant(model, dt=dt, substeps=2)
    traj = reference(model, period)
    law = build_controller("umvic", model, params(**kw))
    x = plant.at_rest(Q0)
    law.reset(0.0, x.measured())
    lim = model.sea.tau_max if tau_limit is None else tau_limit
    N = int(round(T_end / dt))
    L, E, n_sat, w, t = np.zeros(N), np.zeros(N), 0, 0.0, 0.0
    for k in range(N):
        if gain_drop is not None and k == int(round(gain_drop[0] / dt)):
            law.set_gain_targets(gain_drop[1], t)
        out = law.step(t, x.measured(), traj.sample(t))
        tau = np.clip(out.tau, -lim, lim)
        n_sat += bool(np.any(tau != out.tau))
        if applied:
            law.applied(tau)
        r = out.record
        L[k], E[k] = r["V"] + r["E_psi"] - w, r["E_psi"]
        tau_e = pulse[2] if pulse is not None and pulse[0] <= t < pulse[1] else np.zeros(7)
        xn = plant.step(x, tau, tau_e)
        w += float(tau_e @ (xn.q - x.q))
        x = xn
        t += dt
        law.prepare(t, traj.sample(t))
    return np.diff(L)[1:], E, n_sat, dict(out.record)  # the first interval has no held command yet


@pytest.mark.parametrize("case", ["slow", "fast", "pulse"])
def test_ledger_within_sampling_tolerance_and_no_floor(model, case):
    """The shipped options and budget: the ledger never rises by more than SAMPLING_TOL on a step,
    the floor never acts, the tank stays above 0 (measured E_psi min 0.80 / 0.24 / 0.67 J of 1 J),
    and the budget equation E = E0 + inflow - outflow + released - spilled closes."""
    period = 2.5 if case == "fast" else 8.0
    rise, E, n_sat, last = closed_loop(model, period, 6.0, pulse=PULSE if case == "pulse" else None)
    assert n_sat == 0
    assert rise.max() < SAMPLING_TOL, rise.max()
    assert last["floor_steps"] == 0 and last["floor_unmet_steps"] == 0 and last["store_empty_steps"] == 0
    assert E.min() > 0.1
    assert last["E_psi_min"] == pytest.approx(E.min())
    E0 = shipped()["umvic"]["E_psi0"]
    assert last["E_psi"] == pytest.approx(E0 + last["E_in_diss"] + last["E_in_shaping"] - last["E_out_shaping"]
                                          + last["E_released"] - last["E_spilled"], abs=1e-9)
    assert last["E_in_diss"] > 0.2 and last["E_out_shaping"] > 0.2  # the tank is used, not idle


def test_ledger_residual_is_the_sampling_error(model):
    """Halving dt divides the largest per-step rise by ~8 (dt^3: the trapezoid of the held command's
    power); the sampled rule leaves the zero-order-hold error (dt^2: ratio ~4), measured 57x larger."""
    r = {}
    for ledger in ("held_command", "sampled"):
        for dt in (DT, DT / 2):
            rise, *_ = closed_loop(model, 8.0, 2.0, dt=dt, initial_scale=1.0, tank_ledger=ledger)
            r[ledger, dt] = rise.max()
    assert 6.0 < r["held_command", DT] / r["held_command", DT / 2] < 10.0, r
    assert 3.0 < r["sampled", DT] / r["sampled", DT / 2] < 5.0, r
    assert r["sampled", DT] > 10 * r["held_command", DT], r


def test_abrupt_gain_decrease_is_credited(model):
    """K_PM and K_PJ of e1, w1 drop to the shipped contact set mid-motion under the pulse: V falls by
    the released energy, the tank gains it, and the tank's end value of the interval is P with
    the gains that held over it: the ledger (all damping credited: D_c = D) moves by less than 1e-10 J
    at the drop, 1e5 x less than an uncredited release."""
    cfg = shipped()
    con = {}
    for g, v in cfg["trigger"]["contact"].items():
        con[g] = np.array(cfg["gains"][g], float)
        con[g][3], con[g][5] = v
    assert {"K_PM", "K_PJ"} <= set(con)
    rise, E, n_sat, last = closed_loop(model, 8.0, 4.0, gain_drop=(3.0, con), pulse=(3.0, 4.0, PULSE[2]))
    k = int(round(3.0 / DT)) - 2  # rise[k]: the interval that ends at the step of the drop
    assert last["E_released"] > 1e-5
    # measured 9e-12 J; without the credit 1.2e-5 J, without the old-gain end value of P 5.2e-9 J
    assert abs(rise[k]) < 1e-10, rise[k]
    assert np.abs(rise[k - 2:k + 3]).max() < 1e-8
    assert rise.max() < SAMPLING_TOL
    assert last["floor_steps"] == 0


def test_clamp_is_charged_through_applied(model):
    """s1 limited to 37 Nm (the fast run asks up to ~40 Nm, the hold ~35 Nm): the arm saturates on
    most steps and sags. With ``applied`` (runtime/loop.py calls it after its clamp) the ledger
    rise stays at the quadrature error of a violent run (measured 1.9e-6 J while V reaches ~100 J)
    and the tank shows the damage (E_psi far below 0, counted); without it the clamp breaks the
    ledger unseen (measured +0.125 J in one step)."""
    lim = np.array(model.sea.tau_max, float)
    lim[1] = 37.0
    rise_a, E_a, n_sat, last = closed_loop(model, 2.5, 3.0, tau_limit=lim, applied=True)
    rise_b, E_b, _, last_b = closed_loop(model, 2.5, 3.0, tau_limit=lim, applied=False)
    assert n_sat > 1000
    assert last["applied_changed_steps"] >= n_sat - 2 and last_b["applied_changed_steps"] == 0
    assert rise_a.max() < 50 * SAMPLING_TOL, rise_a.max()
    assert E_a.min() < -1.0 and last["store_empty_steps"] > 0
    assert rise_b.max() > 1000 * SAMPLING_TOL, rise_b.max()


def test_floor_acts_and_is_counted_when_the_budget_is_short(model):
    """E_psi0 = 0 (below the slow task's 0.2 J reserve): the floor changes the law on the steps it
    counts, leaves the tank less negative than the unchanged law (measured min E_psi -0.18 against
    -0.20 J), every step below 0 is counted, and the ledger still holds to the quadrature error of
    the boosted (bang-bang) PSS (measured 2.5e-6 J)."""
    rise, E, _, last = closed_loop(model, 8.0, 4.0, E_psi0=0.0)
    rise_n, E_n, _, last_n = closed_loop(model, 8.0, 4.0, E_psi0=0.0, tank_floor="none")
    assert last["floor_steps"] > 1000 and last["floor_unmet_steps"] <= last["floor_steps"]
    assert last_n["floor_steps"] == 0
    assert E.min() > E_n.min() + 0.01
    assert last["store_empty_steps"] == int(np.count_nonzero(E < 0.0))
    assert rise.max() < 20 * SAMPLING_TOL and rise_n.max() < SAMPLING_TOL


def test_floor_scales_the_link_terms_exactly():
    """The floor's gamma: the largest in [0, 1] that adds ``need`` to P through -(1 - gamma) th_E'^T
    tau_L; the torque loses exactly (1 - gamma) tau_L; what gamma = 0 cannot add goes to the PSS."""
    n = 3
    tank = EnergyTank(0.0, 1.0, True, np.ones(n), "held_command", "gamma_pss", np.full(n, 2.0), 1e-9, np.zeros(n))
    dthE = np.array([0.5, -0.2, 0.1])
    tau_L = np.array([-4.0, 1.0, 0.0])
    c = float(dthE @ tau_L)  # -2.2 W
    tau = np.ones(n)
    pss_tau = np.zeros(n)
    a = tank.floor(1.1, 0.3, c, tau, tau_L, dthE, 0.0, pss_tau)
    assert tank.gamma == pytest.approx(0.5) and a == pytest.approx(0.3 + 1.1)
    np.testing.assert_allclose(tau, 1.0 - 0.5 * tau_L)
    assert tank.floor_steps == 1 and tank.floor_unmet_steps == 0
    tau = np.ones(n)
    a = tank.floor(3.0, 0.0, c, tau, tau_L, dthE, 0.0, pss_tau)  # gamma = 0 gives 2.2 W, the PSS 0.8 W
    assert tank.gamma == 0.0 and a == pytest.approx(3.0)
    assert float(-dthE @ pss_tau) == pytest.approx(-0.8)  # p_sl - need
    np.testing.assert_allclose(tau, 1.0 - tau_L + pss_tau)
    a = tank.floor(100.0, 0.0, c, np.ones(n), tau_L, dthE, 0.0, pss_tau)  # the PSS at its bound: unmet
    assert tank.floor_unmet_steps == 1 and a == pytest.approx(2.2 + 2.0 * float(np.abs(dthE).sum()))


# ------------------------------------------------------------------------------- rest test
HOME = np.array([0.0, 0.3, 0.0, 1.7, 0.0, 0.3, 0.0])
TAU_E = np.array([0, 0, 0, 5.0, 0, 1.0, 0])  # Nm on e1, w1 from t = 0


def static_solution(model, K_PM, K_PJ, q_d, tau_e):
    """Plant + law at rest (simplified conversion, constant q_d; p_ss = 0 at rest, so tau_PSS = 0):
    link K (th - q) = g(q) - tau_e; motor K (th - q) = K_PM (th_d - th) + K_PJ (q_d - q) + g(q_d),
    th_d = q_d + K^-1 g(q_d). Newton on q (central differences of g); residual < 1e-12 Nm."""
    pm, data = model.model, model.model.createData()
    K = np.asarray(model.sea.K, float)

    def g(q):
        return pin.computeGeneralizedGravity(pm, data, q).copy()

    gd = g(q_d)

    def F(q):
        return g(q) - tau_e - K_PM * (q_d + gd / K - q - (g(q) - tau_e) / K) - K_PJ * (q_d - q) - gd

    q = q_d.copy()
    for _ in range(30):
        Jm = np.column_stack([(F(q + e) - F(q - e)) / 2e-7 for e in np.eye(7) * 1e-7])
        step = np.linalg.solve(Jm, -F(q))
        q = q + step
        if np.abs(step).max() < 1e-15:
            break
    assert np.abs(F(q)).max() < 1e-12
    return q


def rest_gains(contact, gains=None):
    """config/umvic.yaml's gains (``gains`` overriding some), with the trigger's contact set on e1,
    w1 when ``contact``."""
    cfg = shipped()
    g = {k: np.array(cfg["gains"][k], float) for k in ("K_PM", "K_DM", "K_PJ", "K_DJ")}
    g.update({k: np.array(v, float) for k, v in (gains or {}).items()})
    if contact:
        for k, v in cfg["trigger"]["contact"].items():
            g[k][3], g[k][5] = v
    return g


@pytest.mark.parametrize("contact", [False, True])
def test_rest_under_constant_load(model, contact):
    """Hold HOME with 5 Nm on e1 and 1 Nm on w1 from t = 0, nominal and contact gains (the
    trigger's contact set on e1/w1): for t in [3, 5] s max |q'| <= 1e-4 rad/s and |q - q*| <= 1e-4
    rad, q* the static solution (e1 +11.95 / +150.33 mrad from home). Measured: max |q'| 2.8e-5 /
    1.1e-5 rad/s, |q - q*| 2.2e-6 / 3.9e-6 rad, settled (both criteria) from 2.55 / 2.19 s; with
    K_DM 10/2 the nominal case settles only at 3.24 s (1.7e-4 rad/s at 3 s), with the nominal K_DM
    in the contact set at 4.6 s; with the sign_l1 PSS (the former default) a limit cycle."""
    gains = rest_gains(contact)
    qs = static_solution(model, gains["K_PM"], gains["K_PJ"], HOME, TAU_E)
    law = build_controller("umvic", model, params(gains={k: v.tolist() for k, v in gains.items()}, initial_scale=1.0))
    plant = SpongPlant(model, dt=DT, substeps=2)
    x = plant.at_rest(HOME)
    z = np.zeros(7)
    ref = Reference(HOME.copy(), z, z.copy(), z.copy(), z.copy())
    law.reset(0.0, x.measured())
    dq_max = dev_max = step_max = 0.0
    prev = None
    for k in range(int(round(5.0 / DT))):
        t = k * DT
        out = law.step(t, x.measured(), ref)
        tau = np.clip(out.tau, -model.sea.tau_max, model.sea.tau_max)
        law.applied(tau)
        if t >= 3.0:
            dq_max = max(dq_max, float(np.abs(x.dq).max()))
            dev_max = max(dev_max, float(np.abs(x.q - qs).max()))
            step_max = max(step_max, float(np.abs(tau - prev).max()))
        prev = tau.copy()
        x = plant.step(x, tau, TAU_E)
    assert dq_max <= 1e-4, dq_max
    assert dev_max <= 1e-4, dev_max
    assert step_max < 1e-3  # the command is at rest too (no bang-bang)
    assert out.record["floor_steps"] == 0


def _rest_figures(model, contact, T=5.0, gains=None, **umvic):
    """The rest test's figures (for the decision notes): max |q'|, max |q - q*| over [3, T] s, the
    time from which both criteria hold, e1's range (mrad from home), the largest command step."""
    g = rest_gains(contact, gains)
    qs = static_solution(model, g["K_PM"], g["K_PJ"], HOME, TAU_E)
    law = build_controller("umvic", model, params(gains={k: v.tolist() for k, v in g.items()}, initial_scale=1.0,
                                                  **umvic))
    plant = SpongPlant(model, dt=DT, substeps=2)
    x = plant.at_rest(HOME)
    z = np.zeros(7)
    ref = Reference(HOME.copy(), z, z.copy(), z.copy(), z.copy())
    law.reset(0.0, x.measured())
    N = int(round(T / DT))
    dq, dev, e1, step = np.zeros(N), np.zeros(N), np.zeros(N), np.zeros(N)
    prev = None
    for k in range(N):
        out = law.step(k * DT, x.measured(), ref)
        tau = np.clip(out.tau, -model.sea.tau_max, model.sea.tau_max)
        law.applied(tau)
        dq[k], dev[k], e1[k] = np.abs(x.dq).max(), np.abs(x.q - qs).max(), x.q[3] - HOME[3]
        step[k] = 0.0 if prev is None else np.abs(tau - prev).max()
        prev = tau.copy()
        x = plant.step(x, tau, TAU_E)
    t = np.arange(N) * DT
    w = t >= 3.0
    bad = np.flatnonzero((dq > 1e-4) | (dev > 1e-4))
    settled = 0.0 if not bad.size else (float(t[bad[-1] + 1]) if bad[-1] + 1 < N else None)
    return {"gains": "contact" if contact else "nominal", "max_dq_rad_s": float(dq[w].max()),
            "max_dev_rad": float(dev[w].max()), "e1_mrad": [round(float(e1[w].min() * 1e3), 2),
                                                            round(float(e1[w].max() * 1e3), 2)],
            "settled_from_s": settled, "max_command_step_Nm": float(step[w].max()),
            "q_star_minus_home_mrad": np.round((qs - HOME) * 1e3, 2).tolist()}


def _slowest_mode(model, contact, gains=None):
    """The slowest eigenvalue (1/s) of the closed loop (plant + law, PSS included) linearised at the
    rest test's static solution by central differences, and its damping ratio."""
    from umvic_ros.control.interface import MeasuredState

    g = rest_gains(contact, gains)
    qs = static_solution(model, g["K_PM"], g["K_PJ"], HOME, TAU_E)
    plant = SpongPlant(model, dt=DT)
    ths = qs + (np.asarray(model.gravity(qs)) - TAU_E) / plant.K
    law = build_controller("umvic", model, params(gains={k: v.tolist() for k, v in g.items()}, initial_scale=1.0))
    z = np.zeros(7)
    ref = Reference(HOME.copy(), z, z.copy(), z.copy(), z.copy())
    law.reset(0.0, MeasuredState(qs, z, ths, z))

    def f(y):
        q, dq, th, dth = (y[7 * i:7 * i + 7].copy() for i in range(4))
        tau = np.array(law.step(0.0, MeasuredState(q, dq, th, dth), ref).tau)
        ddq, ddth = plant.accelerations(q, dq, th, dth, tau, TAU_E)
        return np.concatenate([dq, ddq, dth, ddth])

    y0 = np.concatenate([qs, z, ths, z])
    A = np.column_stack([(f(y0 + e) - f(y0 - e)) / 2e-7 for e in np.eye(28) * 1e-7])
    ev = np.linalg.eigvals(A)
    lam = ev[np.argmax(ev.real)]
    return complex(lam), float(-lam.real / abs(lam))


if __name__ == "__main__":  # figures of docs/decisions/energy-tank.md
    import json
    import sys

    arm = ArmModel()
    what = sys.argv[1] if len(sys.argv) > 1 else "ledger"
    over = json.loads(sys.argv[2]) if len(sys.argv) > 2 else {}
    if what == "ledger":  # python test/test_umvic_tank.py ledger '{"tank_ledger": "sampled"}'
        for case in ("slow", "fast", "pulse"):
            rows = []
            for dt in (DT, DT / 2, DT / 4):
                rise, E, n_sat, last = closed_loop(arm, 2.5 if case == "fast" else 8.0, 6.0, dt=dt,
                                                   pulse=PULSE if case == "pulse" else None, **over)
                rows.append((dt, rise.max(), rise[rise > 0].sum(), E.min(), last["floor_steps"]))
            print(case, " | ".join(f"dt {r[0]:.3g}: max {r[1]:.3g} J, sum {r[2]:.3g} J" for r in rows),
                  "| ratios", [round(rows[i][1] / rows[i + 1][1], 2) for i in range(2)],
                  f"| E_psi min {rows[0][3]:.3f} J, floor {rows[0][4]}", flush=True)
    elif what == "eig":  # python test/test_umvic_tank.py eig '{"gains": {"K_DM": [10, 10, 10, 10, 2, 2, 2]}}'
        for contact in (False, True):
            lam, zeta = _slowest_mode(arm, contact, over.get("gains"))
            print("contact" if contact else "nominal", f"slowest mode {lam.real:.2f} {lam.imag:+.2f}j, zeta {zeta:.3f}")
    else:  # python test/test_umvic_tank.py rest '{"pss_distribution": "sign_l1"}'
        g = over.pop("gains", None)
        for contact in (False, True):
            print(json.dumps(_rest_figures(arm, contact, gains=g, **over)), flush=True)


def test_held_ramp_correction_is_the_formula_through_holds(model):
    """The held-ramp correction of the ledger (``_held_rates_correction``), which skips its
    products when the same ramps are held as over the last interval, returns what its formula
    gives on every step of a bring-up ramp (slow reference, the gains ramping in over 1 s) in
    which the V.C suspension holds ramps and toggles."""
    plant = SpongPlant(model, dt=DT, substeps=2)
    traj = reference(model, 8.0)
    law = build_controller("umvic", model, params(initial_scale=0.25))
    real = law._held_rates_correction
    n = model.n
    prev = {"sus": np.zeros((4, n), dtype=bool), "dK": np.zeros((4, n)), "su": 0, "held": False}
    seen = {"held": 0, "toggles": 0, "nonzero": 0}

    def checked(dKg):
        g = law.gains
        su, sus, dKn = g.suspended_updates, g.suspended.copy(), dKg.array.copy()
        held_now = su != prev["su"]
        want = 0.0
        if held_now or prev["held"]:
            dd = dKn - np.where(prev["sus"], 0.0, np.where(sus, prev["dK"], dKn))
            th_E, q_ES = law.theta_E, law.q_ES
            want = 0.5 * (float(th_E @ (dd[0] * th_E)) + float(q_ES @ (dd[2] * q_ES)))
            seen["toggles"] += not np.array_equal(sus, prev["sus"])
            prev["sus"] = sus
        seen["held"] += bool(sus.any())
        seen["nonzero"] += want != 0.0
        prev.update(dK=dKn, su=su, held=held_now)
        got = real(dKg)
        assert got == want, (got, want)
        return got

    law._held_rates_correction = checked
    x = plant.at_rest(Q0)
    law.reset(0.0, x.measured())
    t = 0.0
    for _ in range(int(round(1.5 / DT))):
        out = law.step(t, x.measured(), traj.sample(t))
        tau = np.clip(out.tau, -model.sea.tau_max, model.sea.tau_max)
        law.applied(tau)
        x = plant.step(x, tau, np.zeros(n))
        t += DT
        law.prepare(t, traj.sample(t))
    # steps that take the shortcut (held, no toggle), and toggles where the correction is not 0
    assert seen["held"] - seen["toggles"] > 100 and seen["toggles"] >= 3 and seen["nonzero"] >= 3, seen
