"""ROS-free, in-process lockstep harness: the SAME simulator (``SeaArmSim``), the SAME controller
node logic (``nodes.controller_node.ControlLoop``: input guards, sync, hold/terminal/recovery,
clamp and rate limit, contact trigger, the controller from ``make_controller``) and the SAME
parameters (``experiments.config.controller_parameters``) as ``umvic_experiment``, stepped in
one process, for speed (issue 6 item 5). No DDS: messages are handed over as plain objects.

One lockstep cycle is what ``sea_arm_sim`` + ``umvic_controller`` do in lockstep mode
(nodes/sim_node.py): the sim publishes its state at time S (events when they changed, truth
every ``truth_decimation`` steps, motor_states, wrench, then joint_states), the controller
steps on it (``loop.sync: exact``), the sim steps once with the command stamped S. The cycle
runs ``round(duration / control_dt)`` times, as the sim node does.

Everything the DDS run records is recorded here into the same series types the bag reader
builds (``bags.reader.JointStateSeries`` ...), wrapped in :class:`MemoryRun`, the in-memory
twin of ``bags.run.Run``; metrics.json is then computed by the SAME code
(``experiments.metrics.compute_metrics`` + the experiment's ``metrics:`` sets, e.g.
``task`` of ``experiments.claims``) and figures by ``plots.plot_run``. Keys that only DDS has
(``messages_published`` counts, discovery/diagnostics) are filled with what the harness knows
(every message is "recorded"; ``transport: in_process``).

    from umvic_ros.experiments.harness import run_harness
    res = run_harness(load_experiment("hbi4"), out="/tmp/hbi4")    # res.metrics, res.run
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Mapping

import numpy as np

from umvic_ros.bags.reader import ArraySeries, JointStateSeries, WrenchSeries
from umvic_ros.bags.run import Run
from umvic_ros.experiments.config import CONTROLLER_NODE, Experiment, controller_parameters
from umvic_ros.nodes import topics as T
from umvic_ros.nodes.conversions import sec_to_ns

#: files written per run besides metrics.json: the law's torque per step (for windowed
#: comparisons between finished runs, robustness.py) and the run's parameters
TAU_FILE = "tau_cmd.npz"


class MemoryRun(Run):
    """``bags.run.Run`` over in-memory series: the same accessors (topic, get, messages,
    joint_states, arrays, wrenches, joints, tau_max) on what the harness recorded."""

    def __init__(self, meta: dict, series: dict[str, object], node: str = CONTROLLER_NODE):  # noqa: D107
        self.path = None
        self.meta = meta
        self.node = node
        self._series = series
        self.counts = {k: len(v) for k, v in series.items()}
        self.qos: dict = {}


class _Rec:
    """Preallocated per-step rows of one JointState-like topic."""

    def __init__(self, n_rows: int, names, width: int | None = None):
        self.names = tuple(names)
        w = len(self.names) if width is None else width
        self.stamp = np.zeros(n_rows)
        self.p, self.v, self.e = np.zeros((n_rows, w)), np.zeros((n_rows, w)), np.zeros((n_rows, w))
        self.k = 0

    def add(self, stamp, p, v=None, e=None):
        k = self.k
        self.stamp[k] = stamp
        self.p[k] = p
        if v is not None:
            self.v[k] = v
        if e is not None:
            self.e[k] = e
        self.k = k + 1

    def series(self) -> JointStateSeries:
        k = self.k
        st = self.stamp[:k].copy()
        return JointStateSeries(st, st, self.names, self.p[:k], self.v[:k], self.e[:k])


def _stamp(ns: int) -> SimpleNamespace:
    return SimpleNamespace(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _joint_msg(ns, names, p, v, e) -> SimpleNamespace:
    return SimpleNamespace(header=SimpleNamespace(stamp=_stamp(ns)), name=names, position=p, velocity=v, effort=e)


def _wrench_msg(ns, w) -> SimpleNamespace:
    V = SimpleNamespace
    return V(header=V(stamp=_stamp(ns)), wrench=V(force=V(x=w[0], y=w[1], z=w[2]), torque=V(x=w[3], y=w[4], z=w[5])))


@dataclass
class HarnessResult:
    experiment: Experiment
    metrics: dict
    run: MemoryRun
    out: Path | None = None
    figures: dict = field(default_factory=dict)
    wall_time_s: float = 0.0
    loop_wall_s: float = 0.0  # the stepping loop alone (umvic_bench lockstep)


def run_harness(exp: Experiment, out: Path | str | None = None, *, figures: bool = False,
                world: str | None = None, world_overrides: Mapping | None = None,
                controller_overrides: Mapping | None = None, model=None) -> HarnessResult:
    """Run ``exp`` in process (module docstring) and compute its metrics.

    Args:
        exp: the experiment (command-line style overrides already applied).
        out: directory for metrics.json, tau_cmd.npz (and figures/); None writes nothing.
        figures: draw the figures into ``out/figures``.
        world, world_overrides, controller_overrides: robustness variants (robustness.py):
            another world, world keys merged over the file (recorded in the metrics and in the
            effective world hash), controller parameters merged over the experiment's.
    """
    from dataclasses import replace

    from umvic_ros.experiments.config import merge
    from umvic_ros.experiments.metrics import compute_metrics, extra_metrics
    from umvic_ros.experiments.runner import world_hash
    from umvic_ros.model import ArmModel
    from umvic_ros.nodes.controller_node import ControlLoop
    from umvic_ros.sim import SeaArmSim

    if world is not None or world_overrides or controller_overrides:
        exp = replace(exp, world=world or exp.world,
                      world_overrides=merge(exp.world_overrides, world_overrides or {}),
                      controller_params=merge(exp.controller_params, controller_overrides or {}))
        exp.validate()
    t_wall, t_cpu = time.monotonic(), time.process_time()
    model = model or ArmModel()
    params = controller_parameters(exp)
    joints = list(params["joints"])
    sim_cfg = dict(exp.sim)
    dt = float(sim_cfg.get("control_dt", 5e-4))
    truth_dec = int(sim_cfg.get("truth_decimation", 1))
    sim = SeaArmSim(world=exp.world, seed=exp.seed, control_dt=dt, overrides=exp.world_overrides or None,
                    model=model)
    q0 = sim_cfg.get("q0")
    sim.reset(np.asarray(q0, dtype=float) if q0 else None)
    # sea_arm_sim reads one sensor sample at start-up (its torque held until the first command,
    # nodes/sim_node.py), which advances the noise generator by one sample: mirrored here so that
    # the noise sequence, hence the run, is the DDS run's
    sim.sensors()
    loop = ControlLoop(model, params, use_sim_time=True)
    names = tuple(sim.joint_names)
    cmd_names = tuple(loop.cfg.joints)
    model_from_cmd = np.array([cmd_names.index(j) for j in names], dtype=np.intp)
    idx = loop.cfg.cmd_from_model  # model -> command order
    n_steps = int(round(exp.duration / dt))

    js = _Rec(n_steps, names)
    ms = _Rec(n_steps, names)
    wr_t, wr = np.zeros(n_steps), np.zeros((n_steps, 6))
    cmd = _Rec(n_steps, cmd_names)
    sig = {k: _Rec(n_steps, cmd_names) for k in ("q_d", "theta_d", "tau_pss", "tau")}
    gain_names = [f"{j}/{g}" for g in T.GAIN_NAMES for j in cmd_names]
    sig["gains"] = _Rec(n_steps, gain_names)
    for key, labels in (("energy", T.ENERGY_NAMES), ("contact", T.CONTACT_NAMES), ("timing", T.TIMING_NAMES)):
        sig[key] = _Rec(n_steps, labels)
    from umvic_ros.nodes.sim_node import truth_vector

    truth_rows, truth_t = [], []
    events: list[tuple[float, str]] = []
    last_ev = None
    last_ev_dict = None
    bad_commands = 0
    t_loop = time.perf_counter()
    for k in range(n_steps):
        s = sim.sensors(fresh=False)  # the same samples; everything below copies what it keeps
        t = sim.time
        ns = sec_to_ns(t)
        ev = sim.events()
        if ev != last_ev_dict:  # equal events serialise equally: no JSON for an unchanged step
            last_ev_dict = ev
            ej = json.dumps(ev, sort_keys=True, default=float)
            if ej != last_ev:
                last_ev = ej
                events.append((t, json.dumps({"time": t, **ev}, sort_keys=True, default=float)))
        if truth_dec > 0 and k % truth_dec == 0:
            truth_t.append(t)
            truth_rows.append(truth_vector(sim.truth()))
        tau_applied = sim.tau_applied if hasattr(sim, "tau_applied") else np.zeros(len(names))
        ms.add(t, s.theta, s.dtheta, tau_applied)
        wr_t[k], wr[k] = t, s.wrench
        js.add(t, s.q, s.dq, s.tau_s)
        loop.on_motor_state(_joint_msg(ns, names, s.theta, s.dtheta, tau_applied), 0)
        loop.on_wrench(_wrench_msg(ns, s.wrench), 0)
        o = loop.on_joint_state(_joint_msg(ns, names, s.q, s.dq, s.tau_s), 0)
        tau_model = None
        if o is not None and o.publish:
            tau_model = np.asarray(o.tau, dtype=float)[model_from_cmd]
            if o.stamped:
                cmd.add(t, o.q[idx] if o.q is not None else 0.0, o.dq[idx] if o.dq is not None else 0.0, o.tau)
        if o is not None and o.signals:
            sg = o.signals
            for key in ("q_d", "theta_d", "tau_pss", "tau"):
                if key in sg:
                    p, v, e = sg[key]
                    sig[key].add(t, p[idx], v[idx], e[idx])
            if "gains" in sg:
                sig["gains"].add(t, *[np.concatenate([x[i][idx] for x in sg["gains"]]) for i in range(3)])
            for key in ("energy", "contact", "timing"):
                if key in sg:
                    sig[key].add(t, sg[key])
        if tau_model is None or not np.all(np.isfinite(tau_model)):
            bad_commands += 1  # the sim node applies zero torque then
            tau_model = np.zeros(len(names))
        sim.step(tau_model)
    loop_wall = time.perf_counter() - t_loop

    tau_max = np.asarray(model.sea.tau_max, dtype=float)[[list(names).index(j) for j in joints]]
    lim = (params.get("safety") or {}).get("torque_limit")
    if lim:
        tau_max = np.minimum(tau_max, np.asarray(lim, dtype=float))
    trigger = params.get("trigger") or {}
    meta = {
        "experiment": exp.name, "world": exp.world, "world_hash": world_hash(exp.world),
        "world_overrides": exp.world_overrides, "controller": params.get("controller"),
        "mode": exp.mode, "seed": exp.seed, "duration_s": exp.duration, "joints": joints,
        "tau_max": [float(x) for x in tau_max], "controller_node": CONTROLLER_NODE,
        "trigger_joints": list(trigger.get("joints") or []) if trigger.get("enabled", True) else [],
        "description": exp.description, "controller_params": exp.controller_params,
    }
    R = lambda spec: spec.resolved(CONTROLLER_NODE)  # noqa: E731
    series: dict[str, object] = {
        R(T.JOINT_STATES): js.series(), R(T.MOTOR_STATES): ms.series(),
        R(T.WRENCH): WrenchSeries(wr_t, wr_t, wr[:, :3], wr[:, 3:]),
        R(T.CLOCK): js.stamp[: js.k].copy(),
        R(T.TORQUE_COMMAND_STAMPED): cmd.series(),
        R(T.TORQUE_COMMAND): ArraySeries(cmd.stamp[: cmd.k].copy(), cmd.e[: cmd.k]),
        R(T.SIM_EVENTS): events,
        R(T.SIM_TRUTH): ArraySeries(np.asarray(truth_t), np.asarray(truth_rows).reshape(len(truth_rows), -1)),
        R(T.SIG_Q_D): sig["q_d"].series(), R(T.SIG_THETA_D): sig["theta_d"].series(),
        R(T.SIG_TAU_PSS): sig["tau_pss"].series(), R(T.SIG_TAU): sig["tau"].series(),
        R(T.SIG_GAINS): sig["gains"].series(), R(T.SIG_ENERGY): sig["energy"].series(),
        R(T.SIG_CONTACT): sig["contact"].series(), R(T.SIG_TIMING): sig["timing"].series(),
    }
    run = MemoryRun(meta, series)
    wall = time.monotonic() - t_wall
    published = {name: len(v) for name, v in series.items()}
    extra = {
        "seed": exp.seed,
        "world_overrides": exp.world_overrides or None,
        "wall_time_s": round(wall, 3),
        "cpu_time_s": round(time.process_time() - t_cpu, 3),
        "sim_steps": n_steps,
        "sim_steps_per_wall_s": round(n_steps / wall, 1) if wall > 0 else None,
        "messages_published_source": {name: "in_process" for name in published},
        "recorder_repaired": {},
        "world_hash_sim": sim.world_hash,
        "effective_world_hash": sim.effective_world_hash,
        "diagnostics": {"harness": {"bad_commands": str(bad_commands), "counts": json.dumps(loop.counts)}},
        "transport": "in_process",
    }
    metrics = compute_metrics(run, messages_published=published, extra=extra)
    for name in exp.metrics:
        metrics.update(extra_metrics(name, run, exp))
    res = HarnessResult(exp, metrics, run, wall_time_s=wall, loop_wall_s=loop_wall)
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "metrics.json").write_text(json.dumps(metrics, indent=1, allow_nan=False))
        tau = run.joint_states(T.SIG_TAU)
        np.savez_compressed(out / TAU_FILE, stamp=tau.stamp, tau_law=tau.effort, joints=np.array(joints))
        res.out = out
        if figures:
            from umvic_ros.plots import plot_run

            res.figures = plot_run(run, out / "figures")
    return res
