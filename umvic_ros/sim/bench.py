"""Simulator benchmark: control steps per second, ROS-free, with and without contact.

    python -m umvic_ros.sim.bench [--seconds 4] [--json out.json]

Each case runs the same loop a harness runs (``sensors()`` -> a cheap fixed-gain motor PD,
``step()``), so the figure includes the Python side of the simulator (sensing with noise, the
joint-torque wrench estimate, events). Cases: ``free`` (no contact), ``bar_contact`` (the
probe drives the hand into the bar and holds it there: 2-4 active contacts every step),
``button_push`` (hand pressing the button), ``phri`` (the person pushing the forearm).
Real-time factor = simulated time / wall time at the 2 kHz control rate; the target for
ROS-free runs is >= 20x. CPU time is printed too (the machine is shared).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from umvic_ros.sim.arm import SeaArmSim
from umvic_ros.sim.probe import Probe


def _timed(sim: SeaArmSim, q_d: np.ndarray, n: int) -> dict:
    """n control steps of sensors() -> probe PD -> step(); figures."""
    probe = Probe(sim)
    contact_steps = 0
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(n):
        s = sim.sensors()
        sim.step(probe.torque(q_d, s.theta, s.dtheta))
        contact_steps += sim.d.ncon > 0
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    T = n * sim.control_dt
    return {"world": sim.world.name, "steps": n, "sim_time_s": T, "wall_s": round(wall, 3),
            "cpu_s": round(cpu, 3), "steps_per_s": round(n / wall), "steps_per_cpu_s": round(n / cpu),
            "realtime_factor": round(T / wall, 1), "realtime_factor_cpu": round(T / cpu, 1),
            "contact_fraction": round(contact_steps / n, 3), "us_per_step": round(1e6 * wall / n, 1)}


def case(name: str, seconds: float, substeps: int | None = None) -> dict:
    """Set a case up (untimed: reset, settle into contact), then time ``seconds`` of it."""
    world, start_f, hold_f, t_start = CASES[name]
    sim = SeaArmSim(world, overrides={"physics": {"substeps": substeps}} if substeps else None)
    w = sim.world
    if world == "phri":
        hold_f = start_f = float(w.data["person"]["contact_fraction"])
        t_start = float(w.data["person"]["pushes"][0]["start"])  # time the first push window
        seconds = min(seconds, float(w.data["person"]["pushes"][0]["duration"]))
    sim.reset(w.path(start_f) if start_f is not None else None)
    q_d = w.path(hold_f) if hold_f is not None else w.start_pose
    _timed(sim, q_d, int(round(t_start / sim.control_dt)))
    r = _timed(sim, q_d, int(round(seconds / sim.control_dt)))
    r["case"] = name
    return r


#: name: (world, start path fraction, held reference path fraction, untimed settle time s)
CASES = {
    "free": ("free", None, None, 0.2),
    "bar_contact": ("bar", 0.45, 0.6, 1.0),  # reference inside the bar: hand held against it
    "button_push": ("bar_button", 0.85, 1.05, 1.0),  # hand pressing the button
    "phri": ("phri", None, None, None),  # during the first push window
}


def run(seconds: float = 4.0, cases=None, substeps: int | None = None) -> list[dict]:
    return [case(name, seconds, substeps) for name in (cases or CASES)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m umvic_ros.sim.bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=4.0, help="simulated seconds per case")
    ap.add_argument("--case", action="append", choices=sorted(CASES), help="run only these cases")
    ap.add_argument("--substeps", type=int, help="override the worlds' physics substeps (default 2)")
    ap.add_argument("--json", help="also write the figures to this file")
    a = ap.parse_args(argv)
    res = run(a.seconds, a.case, a.substeps)
    print(f"{'case':12s} {'steps/s':>9s} {'x realtime':>10s} {'us/step':>8s} {'x rt (cpu)':>10s} {'contact':>8s}")
    for r in res:
        print(f"{r['case']:12s} {r['steps_per_s']:9d} {r['realtime_factor']:10.1f} {r['us_per_step']:8.1f} "
              f"{r['realtime_factor_cpu']:10.1f} {r['contact_fraction']:8.2f}")
    print("(2 kHz control steps incl. sensors() with noise + joint-torque wrench estimate; target >= 20x)")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
