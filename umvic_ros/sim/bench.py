"""Simulator benchmark: control steps per second, ROS-free, with and without contact.

    python -m umvic_ros.sim.bench [--seconds 4] [--repeat 3] [--case NAME ...] [--preallocated] [--json out.json]
    umvic_bench sim [--seconds S] [--json FILE] [--case NAME ...] [--repeat N]

Each case runs the same loop a harness runs (``sensors()`` -> a cheap fixed-gain motor PD,
``step()``), so the figure includes the Python side of the simulator (sensing with noise, the
joint-torque wrench estimate, events). Cases: ``free`` (no contact, holding the start pose),
``free_track`` (no contact, every joint moving: 0.2-0.4 rad sines at 0.5-1.1 Hz, |q'| up to
3.6 rad/s, so the measured q changes every sample and the wrench estimate's q-dependent part
is recomputed each time; the reference is tabulated before timing), ``bar_contact`` (the probe
drives the hand into the bar and holds it there: 1-4 active contacts every step),
``button_push`` (hand pressing the button), ``phri`` (the person pushing the forearm).
Real-time factor = simulated time / wall time at the 2 kHz control rate; the target for
ROS-free runs is >= 20x. CPU time (``time.process_time``) is printed too, and the 1-minute
load average at the start of each case: the machine is shared, so wall figures vary with load
(``--repeat`` runs the cases several times and prints the median).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import numpy as np

from umvic_ros.sim.arm import SeaArmSim
from umvic_ros.sim.probe import Probe


def _timed(sim: SeaArmSim, q_d: np.ndarray, n: int, fresh: bool = True) -> dict:
    """n control steps of sensors(fresh) -> probe PD -> step(); figures. q_d: (n_joints,) held,
    or (n, n_joints) one row per step."""
    probe = Probe(sim)
    table = q_d.ndim == 2
    sense = sim.sensors if fresh else (lambda: sim.sensors(fresh=False))
    contact_steps = 0
    load = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(n):
        s = sense()
        sim.step(probe.torque(q_d[k] if table else q_d, s.theta, s.dtheta))
        contact_steps += sim.d.ncon > 0
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    T = n * sim.control_dt
    return {"world": sim.world.name, "steps": n, "sim_time_s": T, "wall_s": round(wall, 3),
            "cpu_s": round(cpu, 3), "steps_per_s": round(n / wall), "steps_per_cpu_s": round(n / cpu),
            "realtime_factor": round(T / wall, 1), "realtime_factor_cpu": round(T / cpu, 1),
            "contact_fraction": round(contact_steps / n, 3), "us_per_step": round(1e6 * wall / n, 1),
            "us_per_step_cpu": round(1e6 * cpu / n, 1), "loadavg_1min": round(load, 2)}


#: free_track: per-joint sine amplitudes (rad) and frequencies (Hz) about the start pose
TRACK_AMP = np.array([0.3, 0.2, 0.3, 0.3, 0.4, 0.4, 0.4])
TRACK_HZ = np.array([0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1])


def case(name: str, seconds: float, substeps: int | None = None, fresh: bool = True) -> dict:
    """Set case ``name`` (a key of ``CASES``) up (untimed: reset, settle into contact), then time
    ``seconds`` of simulated time of it; ``substeps`` overrides the world's, ``fresh`` selects
    ``sensors(fresh)``. Returns the figures of ``_timed`` plus ``case``."""
    world, start_f, hold_f, t_start = CASES[name]
    sim = SeaArmSim(world, overrides={"physics": {"substeps": substeps}} if substeps else None)
    w = sim.world
    if world == "phri":
        hold_f = start_f = float(w.data["person"]["contact_fraction"])
        t_start = float(w.data["person"]["pushes"][0]["start"])  # time the first push window
        seconds = min(seconds, float(w.data["person"]["pushes"][0]["duration"]))
    sim.reset(w.path(start_f) if start_f is not None else None)
    q_d = w.path(hold_f) if hold_f is not None else w.start_pose
    n_settle, n = int(round(t_start / sim.control_dt)), int(round(seconds / sim.control_dt))
    if name == "free_track":  # tabulated: the reference costs nothing inside the timed loop
        t = sim.control_dt * np.arange(n_settle + n)[:, None]
        q_d = w.start_pose + TRACK_AMP * np.sin(2 * np.pi * TRACK_HZ * t)
        _timed(sim, q_d[:n_settle], n_settle)
        r = _timed(sim, q_d[n_settle:], n, fresh)
    else:
        _timed(sim, q_d, n_settle)
        r = _timed(sim, q_d, n, fresh)
    r["case"] = name
    return r


#: name: (world, start path fraction, held reference path fraction, untimed settle time s)
CASES = {
    "free": ("free", None, None, 0.2),
    "free_track": ("free", None, None, 0.5),  # moving reference (see module docstring)
    "bar_contact": ("bar", 0.45, 0.6, 1.0),  # reference inside the bar: hand held against it
    "button_push": ("bar_button", 0.85, 1.05, 1.0),  # hand pressing the button
    "phri": ("phri", None, None, None),  # during the first push window
}


def run(seconds: float = 4.0, cases=None, substeps: int | None = None, repeat: int = 1,
        fresh: bool = True) -> list[dict]:
    """``case`` for each of ``cases`` (default all of ``CASES``), ``repeat`` times; one dict of
    figures per run, its pass number under ``repeat``."""
    out = []
    for k in range(repeat):
        for name in (cases or CASES):
            r = case(name, seconds, substeps, fresh)
            r["repeat"] = k
            out.append(r)
    return out


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The bench's options (shared by ``python -m umvic_ros.sim.bench`` and ``umvic_bench sim``)."""
    ap.add_argument("--seconds", type=float, default=4.0, help="simulated seconds per case")
    ap.add_argument("--case", action="append", choices=sorted(CASES), help="run only these cases")
    ap.add_argument("--substeps", type=int, help="override the worlds' physics substeps (default 2)")
    ap.add_argument("--repeat", type=int, default=1, help="run the cases this many times (median printed)")
    ap.add_argument("--preallocated", action="store_true",
                    help="use sensors(fresh=False) (one reused Sensors) instead of fresh arrays")
    ap.add_argument("--json", help="also write the figures to this file")


def run_and_print(a: argparse.Namespace) -> int:
    """Run with the parsed options of ``add_arguments``, print the table (and the medians with
    ``--repeat``), write ``--json``; returns 0. Raises SystemExit for ``--repeat`` < 1."""
    if a.repeat < 1:
        raise SystemExit("--repeat must be >= 1")
    res = run(a.seconds, a.case, a.substeps, a.repeat, fresh=not a.preallocated)
    print(f"{'case':12s} {'steps/s':>9s} {'x realtime':>10s} {'us/step':>8s} {'x rt (cpu)':>10s} "
          f"{'us/step cpu':>11s} {'contact':>8s} {'load':>5s}")
    for r in res:
        print(f"{r['case']:12s} {r['steps_per_s']:9d} {r['realtime_factor']:10.1f} {r['us_per_step']:8.1f} "
              f"{r['realtime_factor_cpu']:10.1f} {r['us_per_step_cpu']:11.1f} {r['contact_fraction']:8.2f} "
              f"{r['loadavg_1min']:5.2f}")
    if a.repeat > 1:
        print(f"median of {a.repeat} repeats:")
        for name in dict.fromkeys(r["case"] for r in res):
            rows = [r for r in res if r["case"] == name]
            med = {k: statistics.median(r[k] for r in rows) for k in ("realtime_factor", "realtime_factor_cpu")}
            print(f"{name:12s} x realtime {med['realtime_factor']:.1f} (wall), {med['realtime_factor_cpu']:.1f} (cpu)")
    print(f"(2 kHz control steps incl. sensors() with noise + joint-torque wrench estimate; target >= 20x; "
          f"{os.cpu_count()} cpus, load average now {os.getloadavg()[0]:.2f})")
    if a.json:
        os.makedirs(os.path.dirname(os.path.abspath(a.json)), exist_ok=True)
        with open(a.json, "w") as f:
            json.dump(res, f, indent=2)
    return 0


def main(argv=None) -> int:
    """``python -m umvic_ros.sim.bench [options]`` (module docstring); returns the exit code."""
    ap = argparse.ArgumentParser(prog="python -m umvic_ros.sim.bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(ap)
    return run_and_print(ap.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())


def physics_cpu_per_step(world: str, n: int, seed: int = 0) -> float:
    """CPU seconds (``time.process_time``) per control step of the physics alone: ``mj_step`` with
    the world's substeps from its start pose, torques held at the start's static equilibrium (the
    denominator of ``harness_over_physics``)."""
    import mujoco

    sim = SeaArmSim(world, seed=seed)
    sim.reset()
    sim.step(np.asarray(sim.sensors().tau_s, dtype=float))  # the motor torques of the equilibrium
    m, d, k = sim.m, sim.d, sim.substeps
    c0 = time.process_time()
    for _ in range(n):
        mujoco.mj_step(m, d, k)
    return (time.process_time() - c0) / n
