"""``umvic_bench step``: time one control step of every registered controller.

What is timed is the law's call the control loop makes per state (runtime/loop.py
``ControlLoop._step``): ``out = controller.step(t, state, ref)``, whose record (every
intermediate signal) is part of the step. Controllers that offer ``prepare(t, ref)`` (the
reference-only part, computable ahead of the state) are timed twice: ``step_us`` with ``prepare`` already done
outside the timed region (the state-to-torque latency) and ``step_incl_prepare_us`` with
``prepare`` + ``step`` timed together (the compute per cycle). ``trajectory_sample_us`` times
``Trajectory.sample``, which the loop calls before ``step``. ``observer_us`` times one update of
the momentum observer (``control/observer.py``, the ``observer`` section; the loop runs it on
every valid state with ``trigger.wrench_source: observer``) on the same states, tau_s = K (th - q),
and ``observer_over_umvic_step`` is its p50 over umvic's settled ``step`` p50, both timed in
this run.

States: replayed from a closed-loop run of the ``umvic`` controller (default parameters
config/umvic.yaml) on the MuJoCo simulator (``umvic_ros.sim.SeaArmSim``, world ``free``, its
sensor noise), recorded from ``record_from`` (default: the start of the trajectory's pattern,
after homing and settling, i.e. during tracking) for ``n_steps`` steps at 2 kHz. Every
controller sees the same states and references. ``--save-states`` / ``--states`` write/read
them as .npz so a machine without MuJoCo (a robot PC) can replay a recording.

Timing: ``time.perf_counter_ns`` around each call, garbage collector disabled during the timed
loop (collected before), one untimed warm-up pass of up to 200 steps after a ``reset``.

What the figures cover (read before comparing them with a target):
* Every timed pass starts with ``reset`` at the first replayed state, so UMVIC's gains ramp in
  from ``gains.initial_scale`` over ``gains.ramp_time`` (config/umvic.yaml: 2 s, i.e. the whole
  default 4000-step window): the bring-up path of ``GainSchedule.update``, costlier than the
  settled one (no ramp). The replayed states themselves come from the settled closed loop.
  ``step_settled_us`` (controllers with a ``GainSchedule``) times the same pass as ``step_us``
  with the gains at their targets from the start (``gains.reset(t0, initial=targets)`` after
  ``reset``): tracking after bring-up.
* The controller node calls ``prepare`` for the next expected state right after publishing a
  command (``ControlLoop.prepare_next``, from nodes/controller_node.py), so ``step_us`` is its
  state-to-torque cost when states come on schedule; a state off schedule (late, early, after
  a dropout) costs ``step_without_prepare_us`` (th_d computed inside ``step``).
* ``machine_noise_us`` is what this timer reports for a FIXED amount of small-vector work
  (calibrated to ``NOISE_WORK_US``, the p50 target of the step), interleaved like the step passes:
  its p99 / p50 is the machine's own timing tail (interrupts, the hypervisor, a slower moment of
  a shared host), which any step of that length carries. ``step_min_us`` (each step's minimum
  over several passes) is the step's tail without it.
"""

from __future__ import annotations

import gc
import json
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import yaml

from umvic_ros.control.factory import controller_names
from umvic_ros.control.interface import MeasuredState, Reference
from umvic_ros.params import build_controller, load_config
from umvic_ros.paths import config_path

DT = 5e-4


@dataclass
class Replay:
    """Recorded closed-loop samples (model order): t (N,), state (N, 4, n) = q, dq, th, dth,
    wrench (N, 6), ref (N, 5, n) = q_d .. q_d''''."""

    t: np.ndarray
    state: np.ndarray
    wrench: np.ndarray
    ref: np.ndarray
    source: str

    def __len__(self) -> int:
        """The number of samples N."""
        return len(self.t)

    def states(self) -> list[MeasuredState]:
        """One ``MeasuredState`` (q, q', th, th', wrench) per sample."""
        return [MeasuredState(s[0], s[1], s[2], s[3], w) for s, w in zip(self.state, self.wrench)]

    def refs(self) -> list[Reference]:
        """One ``Reference`` (q_d and its four derivatives) per sample."""
        return [Reference(*r) for r in self.ref]

    def save(self, path: str | Path) -> None:
        """Write the replay to ``path`` (.npz, compressed), for ``--states``."""
        np.savez_compressed(path, t=self.t, state=self.state, wrench=self.wrench, ref=self.ref,
                            source=np.array(self.source))

    @classmethod
    def load(cls, path: str | Path) -> "Replay":
        """Read a replay written by :meth:`save`."""
        d = np.load(path)
        return cls(d["t"], d["state"], d["wrench"], d["ref"], str(d["source"]))


def default_params(path: str | Path | None = None) -> dict:
    """The ``ros__parameters`` mapping of a controller parameter file (default config/umvic.yaml)."""
    data = yaml.safe_load(Path(path or config_path("umvic.yaml")).read_text())
    return data["umvic_controller"]["ros__parameters"] if "umvic_controller" in data else data


def record_closed_loop(model, params: Mapping, n_steps: int, record_from: float | None = None,
                       controller: str = "umvic", world: str = "free", seed: int = 0) -> Replay:
    """Run ``controller`` on the simulator from its start pose with the configured trajectory and
    record ``n_steps`` samples from ``record_from`` (s; default the pattern start); the plant
    gets the torque clamped to +-tau_max. Raises ImportError without MuJoCo."""
    from umvic_ros.control.trajectory import make_trajectory
    from umvic_ros.sim import SeaArmSim  # MuJoCo: bench/dev machines only

    cfg = load_config(params, model)
    sim = SeaArmSim(world=world, seed=seed, control_dt=DT)
    sim.reset()
    s = sim.sensors()
    traj = make_trajectory(cfg.trajectory, model, s.q.copy(), s.time, check="homing")
    if record_from is None:
        record_from = float(getattr(traj, "t_pattern", 0.0))
    ctrl = build_controller(controller, model, params)
    state = s.measured_state()
    ctrl.reset(s.time, state)
    tau_max = np.asarray(model.sea.tau_max, float)
    n = model.n
    T, S, W, R = [], [], [], []
    while len(T) < n_steps:
        t = s.time
        ref = traj.sample(t)
        if t >= record_from - 1e-12:
            T.append(t)
            S.append(np.array([state.q, state.dq, state.theta, state.dtheta]))
            W.append(np.zeros(6) if state.wrench is None else np.array(state.wrench, float))
            R.append(np.array([ref.q, ref.dq, ref.ddq, ref.d3q, ref.d4q]))
        out = ctrl.step(t, state, ref)
        sim.step(np.clip(out.tau, -tau_max, tau_max))
        s = sim.sensors()
        state = s.measured_state()
    return Replay(np.array(T), np.array(S).reshape(-1, 4, n), np.array(W).reshape(-1, 6),
                  np.array(R).reshape(-1, 5, n),
                  f"closed loop: {controller} on SeaArmSim(world={world!r}, seed={seed}), "
                  f"t = {T[0]:.4f} .. {T[-1]:.4f} s, dt = {DT}")


NOISE_WORK_US = 20.0


def _noise_work(a: np.ndarray, b: np.ndarray, out: np.ndarray, reps: int) -> None:
    """A fixed amount of small-vector numpy work (the instruction mix of a control step)."""
    for _ in range(reps):
        np.multiply(a, b, out=out)
        np.add(out, a, out=out)
        np.subtract(out, b, out=out)
        float(out @ a)


def time_machine_noise(n: int, work_us: float = NOISE_WORK_US, gap_us: float = 20.0) -> dict:
    """perf_counter_ns around a FIXED AMOUNT of small-vector work (calibrated once to take about
    ``work_us`` at this moment), ``n`` times, ``gap_us`` of busy waiting apart, gc disabled: the
    timing tail of the machine itself for work of a step's kind and length. A slower moment of the
    machine shows up here as it does in the steps (a fixed-duration wait would not show it).
    Returns {work_us, reps, p50, p99, max, mean, p99_over_p50}."""
    clock = time.perf_counter_ns
    a, b, o = np.linspace(0.1, 0.7, 7), np.linspace(1.0, 2.0, 7), np.zeros(7)
    ts = []
    for _ in range(100):  # calibrate: the repetition count whose median takes work_us now
        t0 = clock()
        _noise_work(a, b, o, 8)
        ts.append(clock() - t0)
    reps = max(1, int(round(8 * work_us * 1e3 / float(np.median(ts)))))
    gap = int(gap_us * 1e3)
    out = np.empty(n, dtype=np.int64)
    gc.collect()
    was = gc.isenabled()
    gc.disable()
    try:
        for k in range(n):
            t0 = clock()
            _noise_work(a, b, o, reps)
            out[k] = clock() - t0
            t1 = clock()
            while clock() - t1 < gap:
                pass
    finally:
        if was:
            gc.enable()
    st = _stats(out)
    return {"work_us": work_us, "reps": reps, **st, "p99_over_p50": st["p99"] / st["p50"]}


def _stats(ns: np.ndarray) -> dict:
    us = ns / 1e3
    return {"p50": float(np.percentile(us, 50)), "p99": float(np.percentile(us, 99)), "max": float(us.max()),
            "mean": float(us.mean())}


def _timed_pass(ctrl, ts, states, refs, prepare: str, settled: bool = False) -> np.ndarray:
    """prepare: "none" | "outside" (prepare untimed before step) | "inside" (timed with step).
    settled: gains at their targets from the start (no bring-up ramp)."""
    n = len(ts)
    out = np.empty(n, dtype=np.int64)
    clock = time.perf_counter_ns
    step = ctrl.step
    prep = getattr(ctrl, "prepare", None)
    ctrl.reset(float(ts[0]), states[0])
    if settled:
        ctrl.gains.reset(float(ts[0]), initial=ctrl.gains.targets)
    gc.collect()
    was = gc.isenabled()
    gc.disable()
    try:
        for k in range(n):
            t = float(ts[k])
            if prepare == "outside":
                prep(t, refs[k])
                t0 = clock()
                step(t, states[k], refs[k])
                out[k] = clock() - t0
            elif prepare == "inside":
                t0 = clock()
                prep(t, refs[k])
                step(t, states[k], refs[k])
                out[k] = clock() - t0
            else:
                t0 = clock()
                step(t, states[k], refs[k])
                out[k] = clock() - t0
    finally:
        if was:
            gc.enable()
    return out


def time_controller(name: str, model, params: Mapping, replay: Replay, warmup: int = 200, passes: int = 5) -> dict:
    """Per-step timings of one controller on the replay (see the module docstring). ``step_min_us``:
    each step's minimum over ``passes`` passes of ``step_us``, then its percentiles (the code's own
    tail, without the machine's: see ``machine_noise_us``)."""
    ctrl = build_controller(name, model, params)
    ts, states, refs = replay.t, replay.states(), replay.refs()
    has_prepare = callable(getattr(ctrl, "prepare", None))
    w = min(warmup, len(ts))
    _timed_pass(ctrl, ts[:w], states[:w], refs[:w], "none")  # warm-up
    res: dict = {}
    if has_prepare:
        first = _timed_pass(ctrl, ts, states, refs, "outside")
        res["step_us"] = _stats(first)
        res["step_min_us"] = _stats(np.min([first] + [_timed_pass(ctrl, ts, states, refs, "outside")
                                                      for _ in range(passes - 1)], axis=0))
        res["step_incl_prepare_us"] = _stats(_timed_pass(ctrl, ts, states, refs, "inside"))
    else:
        first = _timed_pass(ctrl, ts, states, refs, "none")
        res["step_us"] = _stats(first)
        res["step_min_us"] = _stats(np.min([first] + [_timed_pass(ctrl, ts, states, refs, "none")
                                                      for _ in range(passes - 1)], axis=0))
    res["step_without_prepare_us"] = _stats(_timed_pass(ctrl, ts, states, refs, "none")) if has_prepare else None
    if res["step_without_prepare_us"] is None:
        del res["step_without_prepare_us"]
    gains = getattr(ctrl, "gains", None)
    if callable(getattr(gains, "reset", None)) and getattr(gains, "targets", None) is not None:
        res["step_settled_us"] = _stats(_timed_pass(ctrl, ts, states, refs, "outside" if has_prepare else "none",
                                                    settled=True))
    res["n_steps"] = len(ts)
    res["has_prepare"] = has_prepare
    return res


def time_trajectory(model, params: Mapping, replay: Replay) -> dict:
    """``trajectory_sample_us``: {p50, p99, max, mean} (us) of ``Trajectory.sample`` of the
    configured trajectory at the replay's times (shifted to the pattern start), gc disabled."""
    from umvic_ros.control.trajectory import make_trajectory

    traj = make_trajectory(load_config(params, model).trajectory, model, replay.state[0, 0], 0.0, check="none")
    ts = replay.t - replay.t[0] + getattr(traj, "t_pattern", 0.0)
    out = np.empty(len(ts), dtype=np.int64)
    clock = time.perf_counter_ns
    gc.collect()
    gc.disable()
    try:
        for k, t in enumerate(ts):
            t0 = clock()
            traj.sample(float(t))
            out[k] = clock() - t0
    finally:
        gc.enable()
    return _stats(out)


def time_observer(model, params: Mapping, replay: Replay, warmup: int = 200) -> dict:
    """``observer_us``: {p50, p99, max, mean} (us) of ``MomentumObserver.update`` on the replayed
    states (the ``observer`` section of ``params``; tau_s = K (th - q)), gc disabled."""
    from umvic_ros.control.observer import MomentumObserver

    obs = MomentumObserver(model, load_config(params, model).observer)
    K = np.asarray(model.sea.K, float)
    ts, S = replay.t, replay.state
    tau = [K * (x[2] - x[0]) for x in S]
    clock = time.perf_counter_ns

    def one_pass(n: int) -> np.ndarray:
        out = np.empty(n, dtype=np.int64)
        obs.reset()
        for k in range(n):
            dt = float(ts[k] - ts[k - 1]) if k else 0.0
            t0 = clock()
            obs.update(dt, S[k, 0], S[k, 1], tau[k], S[k, 3])
            out[k] = clock() - t0
        return out

    one_pass(min(warmup, len(ts)))
    gc.collect()
    gc.disable()
    try:
        return _stats(one_pass(len(ts)))
    finally:
        gc.enable()


def run_step_bench(model, params: Mapping, n_steps: int = 4000, controllers: Sequence[str] | None = None,
                   replay: Replay | None = None, record_from: float | None = None) -> dict:
    """The ``umvic_bench step`` result (JSON-ready)."""
    names = list(controllers) if controllers else controller_names()
    if replay is None:
        replay = record_closed_loop(model, params, n_steps, record_from)
    result: dict = {"controllers": {}}
    for name in names:
        try:
            result["controllers"][name] = time_controller(name, model, params, replay)
        except Exception as e:  # a controller that cannot run on these parameters: say so
            result["controllers"][name] = {"error": f"{type(e).__name__}: {e}"}
    result["trajectory_sample_us"] = time_trajectory(model, params, replay)
    result["observer_us"] = time_observer(model, params, replay)
    um = (result["controllers"].get("umvic") or {}).get("step_settled_us")
    result["observer_over_umvic_step"] = (result["observer_us"]["p50"] / um["p50"]) if um else None
    result["machine_noise_us"] = time_machine_noise(len(replay))
    result["n_joints"] = model.n
    result["n_steps"] = len(replay)
    result["states"] = replay.source
    result["timer"] = "time.perf_counter_ns per call; gc disabled during timed passes; 200-step warm-up"
    result["machine"] = {"python": sys.version.split()[0], "numpy": np.__version__, "platform": platform.platform(),
                         "cpu_count": os.cpu_count(),
                         "load_avg_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None}
    return result


def format_table(result: dict) -> str:
    """The result of :func:`run_step_bench` as a text table (p50, p99, max in us)."""
    lines = [f"umvic_bench step: n = {result['n_joints']} joints, {result['n_steps']} steps; states: {result['states']}",
             f"{'controller':<18} {'what':<22} {'p50 us':>8} {'p99 us':>8} {'max us':>8}"]
    for name, r in result["controllers"].items():
        if "error" in r:
            lines.append(f"{name:<18} ERROR {r['error']}")
            continue
        for key in ("step_us", "step_min_us", "step_incl_prepare_us", "step_without_prepare_us", "step_settled_us"):
            if key in r:
                s = r[key]
                lines.append(f"{name:<18} {key:<22} {s['p50']:8.1f} {s['p99']:8.1f} {s['max']:8.1f}")
    s = result["trajectory_sample_us"]
    lines.append(f"{'trajectory':<18} {'sample':<22} {s['p50']:8.1f} {s['p99']:8.1f} {s['max']:8.1f}")
    s = result.get("observer_us")
    if s:
        lines.append(f"{'observer':<18} {'update':<22} {s['p50']:8.1f} {s['p99']:8.1f} {s['max']:8.1f}")
    if result.get("observer_over_umvic_step") is not None:
        lines.append(f"observer p50 / umvic settled step p50: {result['observer_over_umvic_step']:.2f}")
    s = result.get("machine_noise_us")
    if s:
        what = f"fixed work ~{s['work_us']:g} us"
        lines.append(f"{'machine noise':<18} {what:<22} {s['p50']:8.1f} {s['p99']:8.1f} {s['max']:8.1f}")
    return "\n".join(lines)


def main(args) -> int:
    """``umvic_bench step``: record (or load) the states, time every controller, print the
    table and the JSON. Returns 0; 1 when a controller failed; 2 when states cannot be
    recorded (no MuJoCo) and none were given."""
    from umvic_ros.model import ArmModel

    model = ArmModel()
    params = default_params(args.params)
    replay = Replay.load(args.states) if args.states else None
    if replay is None:
        try:
            replay = record_closed_loop(model, params, args.n_steps, args.record_from)
        except ImportError as e:
            print(f"umvic_bench step: cannot record closed-loop states without the simulator ({e}); "
                  "pass --states FILE.npz recorded with --save-states on a machine that has MuJoCo",
                  file=sys.stderr)
            return 2
    elif args.n_steps and args.n_steps < len(replay):
        replay = Replay(replay.t[:args.n_steps], replay.state[:args.n_steps], replay.wrench[:args.n_steps],
                        replay.ref[:args.n_steps], replay.source)
    if args.save_states:
        replay.save(args.save_states)
    ctrls = [c for c in args.controllers.split(",") if c] if args.controllers else None
    result = run_step_bench(model, params, len(replay), ctrls, replay=replay)
    print(format_table(result))
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        out = Path(args.json)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n")
    bad = [n for n, r in result["controllers"].items() if "error" in r]
    return 1 if bad else 0


def add_parser(sub) -> None:
    """Add the ``step`` subcommand to the ``umvic_bench`` subparsers ``sub``."""
    p = sub.add_parser("step", help="time one control step of every registered controller on replayed states")
    p.add_argument("--json", metavar="FILE", help="also write the result here")
    p.add_argument("--n-steps", type=int, default=4000, help="replayed steps (2 kHz samples; default 4000)")
    p.add_argument("--params", metavar="YAML", help="controller parameter file (default config/umvic.yaml)")
    p.add_argument("--controllers", metavar="A,B", help="comma-separated subset (default: all registered)")
    p.add_argument("--record-from", type=float, default=None, metavar="S",
                   help="start of the recorded window in the closed loop (default: the pattern start)")
    p.add_argument("--states", metavar="NPZ", help="replay these states instead of recording (see --save-states)")
    p.add_argument("--save-states", metavar="NPZ", help="write the replayed states")
    p.set_defaults(func=main)
