"""The fixed-gain probe used by the world rules (NOT a controller under test).

Motor PD with gravity compensation at the reference (a textbook flexible-joint regulator):

    th_d  = q_d + K^-1 g(q_d)                (static deflection that holds q_d, cf. paper eq. 9)
    tau_m = g(q_d) + K_P (th_d - th) - K_D th'

with fixed gains ``PROBE_KP``/``PROBE_KD``, moving q_d along a world's nominal path with a
quintic time law. Used to (a) measure, before any controller is run, how the true contact force
relates to the *sensed* (60-sample averaged) wrench norm when the hand pushes into the button,
which fixes the button's press force by the rule in config/worlds/bar_button.yaml, and (b) the
sanity runs in test/test_sim_worlds.py. ``python -m umvic_ros.sim.probe bar_button`` prints
the figures.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from umvic_ros.sim.arm import SeaArmSim

PROBE_KP = np.array([400.0, 400.0, 400.0, 400.0, 150.0, 150.0, 150.0])  # Nm/rad, on th_d - th
PROBE_KD = np.array([15.0, 15.0, 15.0, 15.0, 3.0, 3.0, 3.0])  # Nms/rad, on th'
IMPACT_WINDOW = 0.3  # s after first touch reported as the impact transient
AVERAGE_WINDOW = 60  # samples: the trigger's signal is the norm of the 60-sample averaged force (VI.C)


def quintic(s: float) -> float:
    """Quintic smoothstep 10 s^3 - 15 s^4 + 6 s^5 of s clamped to [0, 1]."""
    s = min(max(s, 0.0), 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


class Probe:
    """The fixed-gain motor PD of the module docstring on one ``SeaArmSim``."""

    def __init__(self, sim: SeaArmSim):
        """Args: sim: the simulator (its nominal model gives g and K)."""
        self.sim = sim
        self.K = sim.model.sea.K

    def torque(self, q_d: np.ndarray, theta: np.ndarray, dtheta: np.ndarray) -> np.ndarray:
        """tau_m = g(q_d) + K_P (th_d - th) - K_D th' (Nm) for q_d (rad) and the measured th, th'
        (n,), model order."""
        g = self.sim.model.gravity(q_d)
        th_d = q_d + g / self.K
        return g + PROBE_KP * (th_d - theta) - PROBE_KD * dtheta

    def run(self, q_of_t, duration: float, record_every: int = 1) -> dict:
        """Drive along q_of_t(t) (rad) for ``duration`` s; every ``record_every`` steps record
        t, the true q, the norms of the sensed and of the true 60-sample averaged force, the true
        force norm (N) and the events. Returns {name: array (events: list)}."""
        sim = self.sim
        n = int(round(duration / sim.control_dt))
        buf = np.zeros((AVERAGE_WINDOW, 3))
        tbuf = np.zeros((AVERAGE_WINDOW, 3))
        rec = {k: [] for k in ("t", "q", "sensed_force_avg", "true_force", "true_force_avg", "events")}
        for k in range(n):
            s = sim.sensors()
            buf[k % AVERAGE_WINDOW] = s.wrench[:3]
            tbuf[k % AVERAGE_WINDOW] = sim.contact_force()
            tau = self.torque(q_of_t(s.time), s.theta, s.dtheta)
            sim.step(tau)
            if k % record_every == 0:
                rec["t"].append(sim.time)
                rec["q"].append(sim.d.qpos[sim.ix.q_adr].copy())
                m = min(k + 1, AVERAGE_WINDOW)
                rec["sensed_force_avg"].append(float(np.linalg.norm(buf[:m].mean(axis=0))))  # norm of the average
                rec["true_force_avg"].append(float(np.linalg.norm(tbuf[:m].mean(axis=0))))  # same filter
                rec["true_force"].append(float(np.linalg.norm(tbuf[k % AVERAGE_WINDOW])))
                rec["events"].append(sim.events())
        for key in ("t", "q", "sensed_force_avg", "true_force", "true_force_avg"):
            rec[key] = np.array(rec[key])
        return rec


def button_probe(world="bar_button", seed=0, rigid=True) -> dict:
    """The press-force rule's probe run.

    Quasi-static push along the nominal path's joint line from ``approach_fraction`` to
    ``push_fraction`` (> 1: beyond button.pose, so the force keeps rising) in ``duration`` s
    (quintic), then ``hold`` s. With ``rigid`` the cap cannot be pressed (press force x 1000)
    so the contact force rises through both thresholds. Returns, for each trigger threshold,
    the true contact force (through the same 60-sample average, so both see the same window)
    where the sensed 60-sample average crosses it for good (the quasi-static push: after that
    instant it stays above), and, separately, the impact transient at first touch.
    """
    import yaml

    from umvic_ros.sim.worlds import world_path

    with open(world_path(world)) as f:
        press = float(yaml.safe_load(f)["button"]["press_force"])
    overrides = {"button": {"press_force": 1000.0 * press, "preload_fraction": 0.0}} if rigid else None
    sim = SeaArmSim(world, seed=seed, overrides=overrides)
    rules = sim.world.data["button"]["probe"]
    w = sim.world
    f0, f1 = float(rules["approach_fraction"]), float(rules["push_fraction"])
    T, hold = float(rules["duration"]), float(rules["hold"])
    sim.reset(w.path(f0))
    sim.tare_wrench()
    every = 10
    rec = Probe(sim).run(lambda t: w.path(f0 + quintic(t / T) * (f1 - f0)), T + hold, record_every=every)
    out = {"thresholds_N": [float(x) for x in rules["trigger_thresholds_N"]],
           "true_force_at_threshold_N": [],
           "max_true_force_N": round(float(rec["true_force"].max()), 3),
           "final_true_force_N": round(float(rec["true_force"][-1]), 3),
           "final_sensed_avg_N": round(float(rec["sensed_force_avg"][-1]), 3),
           "button_pressed": bool(rec["events"][-1].get("button_pressed"))}
    sens, true = rec["sensed_force_avg"], rec["true_force_avg"]
    on = np.flatnonzero(rec["true_force"] > 0.0)
    out["first_contact_time_s"] = round(float(rec["t"][on[0]]), 4) if on.size else None
    # the impact transient at first touch (joint-torque estimate: link deceleration M q'' and
    # the excited wrist modes look like force): what a trigger sees at the instant of contact
    first = slice(on[0], on[0] + int(round(IMPACT_WINDOW / (every * sim.control_dt)))) if on.size else slice(0, 0)
    out["impact_sensed_peak_N"] = round(float(sens[first].max()), 3) if on.size else None
    out["impact_true_avg_peak_N"] = round(float(true[first].max()), 3) if on.size else None
    out["sustained_crossing_time_s"] = []
    for thr in out["thresholds_N"]:
        below = np.flatnonzero(sens <= thr)
        i = int(below[-1]) + 1 if below.size else 0  # from here on the sensed average stays above thr
        ok = i < len(sens)
        out["true_force_at_threshold_N"].append(round(float(true[i]), 3) if ok else None)
        out["sustained_crossing_time_s"].append(round(float(rec["t"][i]), 4) if ok else None)
    lo, hi = out["true_force_at_threshold_N"]
    out["press_force_rule_N"] = (round(0.5 * (lo + hi) * 2.0) / 2.0) if lo is not None and hi is not None else None
    return out


def main(argv=None) -> int:
    """``python -m umvic_ros.sim.probe [WORLD] [--seed N] [--compliant]``: print the
    ``button_probe`` figures as JSON; returns 0."""
    ap = argparse.ArgumentParser(prog="python -m umvic_ros.sim.probe", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("world", nargs="?", default="bar_button")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--compliant", action="store_true", help="keep the real button (default: rigid cap)")
    a = ap.parse_args(argv)
    print(json.dumps(button_probe(a.world, a.seed, rigid=not a.compliant), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
