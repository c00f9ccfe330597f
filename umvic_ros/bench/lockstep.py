"""``umvic_bench lockstep``: lockstep steps per second, through DDS and in process.

    umvic_bench lockstep [--duration S] --json FILE [--experiment smoke] [--domain 60]

* ``dds``: ``sea_arm_sim`` (``mode: lockstep``) and ``umvic_controller`` (state-triggered,
  ``use_sim_time``) as two processes, with the parameters ``umvic_experiment`` gives them for
  ``--experiment`` (default ``smoke``: world ``free``, config/umvic.yaml) and ``--duration`` s of
  sim time, without the recorder (``min_subscribers`` 1). ``steps_per_s`` = the simulator's own
  figure: steps / wall time from its first published state (after discovery) to its last step.
* ``--lean``: the DDS run without what only a recorder needs at every step: ``/clock`` every
  20th step, no ``sim/truth``, the controller's ``~/`` signals every 10th step. ``--cpu N``:
  both processes pinned to CPU N (a lockstep step is a ping-pong between them: on one CPU
  the hand-over needs no cross-CPU wake-up; figures: docs/decisions/lockstep.md).
  ``--sim-cpu A --controller-cpu B`` (instead of ``--cpu``): each process pinned to its own CPU,
  so that the controller's work after its command (sensing, signals, the next reference) runs
  while the simulator steps. ``--keep-warm`` (with pinning): a SCHED_IDLE busy loop on each
  pinned CPU (``loop.keep_warm``).
  ``--inputs spring_torque``: the controller reads joint_states alone (th, th' from the spring
  torque, no wrench required; the observer is the trigger's source), as on a robot that
  publishes spring torques (config/ros2_control.yaml); the in-process run is unchanged.
* ``in_process``: the ROS-free harness (``experiments.harness.run_harness``: the same
  ``ControlLoop`` and ``SeaArmSim``, same world and parameters, messages as plain objects),
  ``steps_per_s`` = steps / wall time of its stepping loop (set-up and metrics excluded).
* ``realtime_multiple`` = steps_per_s / 2000 (the 2 kHz control rate: 1.0 = real time).

Also ``cpu_pct`` of both DDS processes over their lifetime (``/proc/PID/stat``, 100 = one core)
and ``setup`` (experiment, durations, load averages at the start and the end).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

from umvic_ros.bench.loop import RtProc, cpu_ticks, keep_warm, loadavg, print_json
from umvic_ros.runtime import topics as T

RATE_HZ = 2000.0
#: --lean: /clock every 20th step (the controller's ROS time then lags the state stamps by up to
#: 10 ms, which its staleness check on sim time tolerates), no sim/truth, ~/ signals every 10th step
LEAN_CLOCK_DECIMATION = 20
LEAN_SIGNAL_DECIMATION = 10


def run_dds(exp, domain: int, out: Path, timeout: float, sim_cpu: int = -1, lean: bool = False,
            inputs: str = "motor_states", controller_cpu: int = -1) -> dict:
    """The ``dds`` figures: sim and controller as two processes in ROS domain ``domain``
    (parameter files and logs in ``out``), each pinned to its CPU when >= 0 (``sim_cpu``,
    ``controller_cpu``), ``lean`` and ``inputs`` as ``--lean`` and ``--inputs``.

    Returns:
        {steps, sim_time_s, steps_per_s (the simulator's own figure), realtime_multiple,
        cpu_pct {sim, controller}, process_wall_s}.

    Raises:
        RunError: a process exited early or ``timeout`` (wall s) passed; RuntimeError: the
        simulator failed or printed no final line.
    """
    from umvic_ros.experiments.config import CONTROLLER_NODE, controller_parameters
    from umvic_ros.experiments.runner import (
        SIM_DONE,
        SIM_NODE,
        Proc,
        ros_env,
        _sim_parameters,
        wait_for,
        _write_params,
        node_command,
    )

    ctl_params = controller_parameters(exp)
    sim_params = _sim_parameters(exp, list(ctl_params["joints"]))
    sim_params["min_subscribers"] = 1  # no recorder here, and so no pacing on it
    sim_params["pace_topic"] = ""
    if lean:  # the law reads none of these (staleness on sim time tolerates a lagging /clock)
        sim_params.update(truth_decimation=0, clock_decimation=LEAN_CLOCK_DECIMATION)
        ctl_params.setdefault("loop", {})["signal_decimation"] = LEAN_SIGNAL_DECIMATION
    if inputs == "spring_torque":  # joint_states alone (runtime/status.py inputs_used)
        ctl_params["motor_state_source"] = "spring_torque"
        ctl_params.setdefault("loop", {})["require_wrench"] = False
        ctl_params.setdefault("trigger", {})["wrench_source"] = "observer"
        sim_params["start_topics"] = ["joint_states"]
    ctl_file = _write_params(out / f"{CONTROLLER_NODE}.yaml", CONTROLLER_NODE, ctl_params)
    sim_file = _write_params(out / f"{SIM_NODE}.yaml", SIM_NODE, sim_params)
    env = ros_env(domain)
    procs = []
    def mk(cpu, *a):
        return RtProc(*a, 0, cpu) if cpu >= 0 else Proc(*a)

    try:
        ctl = mk(controller_cpu, CONTROLLER_NODE, node_command("umvic_controller", "umvic_ros.nodes.controller_node")
                 + ["--ros-args", "--params-file", str(ctl_file), "-p", "use_sim_time:=true"],
                 out / f"{CONTROLLER_NODE}.log", env)
        procs.append(ctl)
        sim = mk(sim_cpu, SIM_NODE, node_command("sea_arm_sim", "umvic_ros.nodes.sim_node")
                 + ["--ros-args", "--params-file", str(sim_file)], out / f"{SIM_NODE}.log", env)
        procs.append(sim)
        t0 = {p.name: cpu_ticks(p.pid) for p in procs}
        w0 = time.monotonic()
        ticks = dict(t0)

        def done():
            for p in procs:  # the last reading before the sim exits
                c = cpu_ticks(p.pid)
                if c is not None:
                    ticks[p.name] = c
            return sim.poll() is not None

        wait_for(done, timeout, [ctl], f"{exp.duration:g} s of lockstep sim time")
        wall = time.monotonic() - w0
        if sim.poll() != 0:
            raise RuntimeError(f"{SIM_NODE} exited with {sim.poll()}:\n{sim.tail()}")
        m = SIM_DONE.search(sim.log.read_text(errors="replace"))
        if m is None:
            raise RuntimeError(f"{SIM_NODE} printed no final line:\n{sim.tail()}")
    finally:
        for p in reversed(procs):
            p.stop(timeout=5.0)
    steps, sim_time, rate = int(m.group(1)), float(m.group(2)), float(m.group(3))
    hz = os.sysconf("SC_CLK_TCK")
    cpu = {("sim" if k == SIM_NODE else "controller"): round(100.0 * (ticks[k] - (t0[k] or 0)) / hz / wall, 1)
           for k in (SIM_NODE, CONTROLLER_NODE) if ticks.get(k) is not None}
    return {"steps": steps, "sim_time_s": sim_time, "steps_per_s": rate,
            "realtime_multiple": round(rate / RATE_HZ, 3), "cpu_pct": cpu,
            "process_wall_s": round(wall, 2)}


def run_in_process(exp) -> dict:
    """The ``in_process`` figures (``run_harness`` of ``exp``) over the stepping loop alone:
    {steps, steps_per_s, realtime_multiple, loop_wall_s, us_per_step, cpu_us_per_step,
    physics_cpu_us_per_step, harness_over_physics}. ``harness_over_physics`` = harness CPU per step /
    the CPU per step of the physics alone (``sim.bench.physics_cpu_per_step``, the same world and
    number of steps, in this process right after): a ratio that means the same on any machine."""
    from umvic_ros.experiments.harness import run_harness
    from umvic_ros.model import ArmModel
    from umvic_ros.sim.bench import physics_cpu_per_step

    model = ArmModel()
    res = run_harness(exp, model=model)
    steps = int(res.metrics["sim_steps"])
    rate = steps / res.loop_wall_s
    cpu = res.loop_cpu_s / steps
    phys = physics_cpu_per_step(exp.world, steps, seed=exp.seed)
    return {"steps": steps, "steps_per_s": round(rate, 1), "realtime_multiple": round(rate / RATE_HZ, 3),
            "loop_wall_s": round(res.loop_wall_s, 3), "us_per_step": round(1e6 / rate, 1),
            "cpu_us_per_step": round(1e6 * cpu, 1), "physics_cpu_us_per_step": round(1e6 * phys, 1),
            "harness_over_physics": round(cpu / phys, 2)}


def run(args) -> dict:
    """``umvic_bench lockstep``: both runs of ``args.experiment`` in lockstep for
    ``args.duration`` s of sim time; returns {dds, in_process, setup}."""
    from umvic_ros.experiments.config import load_experiment

    exp = load_experiment(args.experiment).with_options(duration=args.duration, mode=T.LOCKSTEP)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="umvic_bench_lockstep_"))
    out.mkdir(parents=True, exist_ok=True)
    load0 = loadavg()
    if args.cpu >= 0 and (args.sim_cpu is not None or args.controller_cpu is not None):
        raise SystemExit("umvic_bench lockstep: --cpu pins both processes; not with --sim-cpu / --controller-cpu")
    if args.cpu >= 0:
        sim_cpu = ctl_cpu = args.cpu
    else:
        sim_cpu = -1 if args.sim_cpu is None else args.sim_cpu
        ctl_cpu = -1 if args.controller_cpu is None else args.controller_cpu
    warm = [keep_warm(c) for c in sorted({sim_cpu, ctl_cpu}) if c >= 0] if args.keep_warm else []
    try:
        dds = run_dds(exp, args.domain, out, args.timeout, sim_cpu, args.lean, args.inputs, ctl_cpu)
    finally:
        for w in warm:
            w.kill()
            w.wait()
    inproc = run_in_process(exp)
    return {"dds": dds, "in_process": inproc,
            "setup": {"experiment": exp.name, "world": exp.world, "duration_s": exp.duration,
                      "domain": args.domain, "cpu": args.cpu, "sim_cpu": sim_cpu,
                      "controller_cpu": ctl_cpu, "lean": args.lean,
                      "inputs": args.inputs, "keep_warm": args.keep_warm, "loadavg_start": load0,
                      "loadavg_end": loadavg(), "out": str(out)}}


def add_parser(sub) -> None:
    """Add the ``lockstep`` subcommand to the ``umvic_bench`` subparsers ``sub``."""
    p = sub.add_parser("lockstep", help="lockstep steps per second through DDS and in process (bench/lockstep.py)")
    p.add_argument("--duration", type=float, default=2.0, help="sim seconds (steps = duration x 2000)")
    p.add_argument("--experiment", default="smoke", help="experiment whose world and parameters are used")
    p.add_argument("--json", help="also write the figures to this file")
    p.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", 60)),
                   help="ROS_DOMAIN_ID (LOCALHOST discovery); default $ROS_DOMAIN_ID or 60")
    p.add_argument("--timeout", type=float, default=300.0, help="wall s allowed for the DDS run")
    p.add_argument("--lean", action="store_true",
                   help="DDS run without what only a recorder needs per step (module docstring)")
    p.add_argument("--keep-warm", action="store_true",
                   help="with pinning: a SCHED_IDLE busy loop on each pinned CPU during the DDS run (bench/loop.py keep_warm)")
    p.add_argument("--cpu", type=int, default=-1,
                   help="pin both DDS processes to this CPU (lockstep is a ping-pong: no cross-CPU wake-ups)")
    p.add_argument("--sim-cpu", type=int, default=None, help="pin the simulator to this CPU (not with --cpu)")
    p.add_argument("--controller-cpu", type=int, default=None, help="pin the controller to this CPU (not with --cpu)")
    p.add_argument("--inputs", choices=("motor_states", "spring_torque"), default="motor_states",
                   help="DDS run: spring_torque makes the controller read joint_states alone (module docstring)")
    p.add_argument("--out", help="directory for parameters and logs (default: a new temp dir)")

    p.set_defaults(func=lambda a: print_json(run(a), a.json))


if __name__ == "__main__":
    from umvic_ros.bench.cli import main as _main

    sys.exit(_main(["lockstep"] + sys.argv[1:]))
