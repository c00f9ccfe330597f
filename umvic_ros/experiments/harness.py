"""ROS-free, in-process lockstep harness: the SAME simulator cycle (``sim.lockstep.SimCycle``), the
SAME control loop (``runtime.loop.ControlLoop``: input guards, sync, hold/terminal/recovery,
clamp and rate limit, contact trigger, the controller) and the SAME parameters
(``experiments.config.controller_parameters``) as ``umvic_experiment``, stepped in one process,
for speed. No DDS: the state goes to the loop as samples.

One lockstep cycle is what ``sea_arm_sim`` + ``umvic_controller`` do in lockstep mode: the sim
publishes its state at time S (events when they changed, motor_states, wrench, then
joint_states, truth every ``truth_decimation`` steps), the controller steps on it
(``loop.sync: exact``), the sim steps once with the command stamped S. The cycle runs
``round(duration / control_dt)`` times, as the sim node does.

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
from typing import Mapping

import numpy as np

from umvic_ros.bags.reader import ArraySeries, JointStateSeries, WrenchSeries
from umvic_ros.bags.run import Run
from umvic_ros.experiments.config import CONTROLLER_NODE, Experiment, controller_parameters, run_meta
from umvic_ros.runtime import topics as T
from umvic_ros.runtime.inputs import JointSample, WrenchSample
from umvic_ros.runtime.telemetry import JOINT_SIGNALS, VECTOR_SIGNALS, Signals, signal_layout
from umvic_ros.sim.truth import TRUTH_SIZE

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


def _series(stamp: np.ndarray, names, p: np.ndarray, v: np.ndarray, e: np.ndarray) -> JointStateSeries:
    """A JointStateSeries of recorded rows (C-contiguous copies: the arrays a bag reader builds)."""
    c = np.ascontiguousarray
    st = c(stamp)
    return JointStateSeries(st, st, tuple(names), c(p), c(v), c(e))


class _Signals:
    """The controller's ``~/`` signals of every step, one preallocated row of the flat signal
    vector per step (``telemetry.signal_layout``, model order), and which steps carried each
    signal; ``series`` puts them in command order with the layouts the node publishes
    (``nodes/outputs.py``)."""

    def __init__(self, n_steps: int, n: int):
        self.n = n
        lay = signal_layout(n)
        self.flat = np.zeros((n_steps, lay["width"].stop))
        self.rows = {k: self.flat[:, lay[k]] for k in Signals.KEYS}  # column views of ``flat``
        self.have = {k: np.zeros(n_steps, dtype=bool) for k in Signals.KEYS}

    def add(self, k: int, sg: dict) -> None:
        """Record step ``k``'s signals (only the keys it has): a RUN step's flat vector at once."""
        flat = getattr(sg, "flat", None)
        if flat is not None:
            self.flat[k] = flat
            for h in self.have.values():
                h[k] = True
            return
        rows, have = self.rows, self.have
        for key, v in sg.items():
            if key == "gains":
                np.concatenate([a for triple in v for a in triple], out=rows[key][k])
            elif key in rows:
                if type(v) is tuple:  # noqa: E721 - a joint signal's (position, velocity, effort)
                    np.concatenate(v, out=rows[key][k])
                else:
                    rows[key][k] = v
            else:
                continue
            have[key][k] = True

    def series(self, t: np.ndarray, cmd_names, idx: np.ndarray) -> dict:
        """{signal: JointStateSeries} in command order (``idx``: model -> command order)."""
        n, out = self.n, {}
        for key in JOINT_SIGNALS:
            h = self.have[key]
            r = self.rows[key][h]
            out[key] = _series(t[h], cmd_names, *(r[:, i * n:(i + 1) * n][:, idx] for i in range(3)))
        h = self.have["gains"]
        r = self.rows["gains"][h]
        G = len(T.GAIN_NAMES)
        fields = [np.concatenate([r[:, (3 * g + i) * n:(3 * g + i + 1) * n][:, idx] for g in range(G)], axis=1)
                  for i in range(3)]
        out["gains"] = _series(t[h], [f"{j}/{g}" for g in T.GAIN_NAMES for j in cmd_names], *fields)
        for key, labels in VECTOR_SIGNALS:
            h = self.have[key]
            r = self.rows[key][h]
            z = np.zeros_like(r)
            out[key] = _series(t[h], labels, r, z, z)
        return out


@dataclass
class HarnessResult:
    """What :func:`run_harness` returns: the experiment as run, its metrics (metrics.json
    content), the in-memory run, the output directory (None: nothing written), the figures
    (name -> PNG path), the wall time of the whole run and of the stepping loop alone (s)."""

    experiment: Experiment
    metrics: dict
    run: MemoryRun
    out: Path | None = None
    figures: dict = field(default_factory=dict)
    wall_time_s: float = 0.0
    loop_wall_s: float = 0.0  # the stepping loop alone (umvic_bench lockstep)
    loop_cpu_s: float = 0.0  # its process CPU time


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
        model: an ``ArmModel`` to reuse (default: a new one).

    Returns:
        :class:`HarnessResult`; with ``out``: metrics.json, ``TAU_FILE`` (stamp, tau_law in
        the ``joints`` order, joints) and the figures written there.

    Raises:
        ExperimentError: an invalid variant.
        ConfigError: controller parameters the loader refuses.
    """
    from dataclasses import replace

    from umvic_ros.experiments.config import merge
    from umvic_ros.experiments.metric_sets import extra_metrics
    from umvic_ros.experiments.metrics import compute_metrics
    from umvic_ros.model import ArmModel
    from umvic_ros.runtime.loop import ControlLoop
    from umvic_ros.sim import SeaArmSim
    from umvic_ros.sim.lockstep import SimCycle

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
    loop = ControlLoop.from_params(model, params, use_sim_time=True)
    cycle = SimCycle(sim, truth_decimation=truth_dec)
    names = tuple(sim.joint_names)
    cmd_names = tuple(loop.joints)
    model_from_cmd = np.array([cmd_names.index(j) for j in names], dtype=np.intp)
    idx = loop.cmd_from_model  # model -> command order
    n_steps = int(round(exp.duration / dt))

    n = len(names)
    stamps = np.zeros(n_steps)
    block = np.zeros((n_steps, 5 * n))  # the sensor block: q, theta, dq, dtheta, tau_s (sim/sensors.py)
    tau_app = np.zeros((n_steps, n))
    wr = np.zeros((n_steps, 6))
    cmd = np.zeros((n_steps, 3, n))  # the stamped command: q, q' used (model order), tau (command order)
    cmd_have = np.zeros(n_steps, dtype=bool)
    sig = _Signals(n_steps, n)
    n_truth = 0 if truth_dec <= 0 else (n_steps + truth_dec - 1) // truth_dec
    truth = np.zeros((n_truth, TRUTH_SIZE))
    truth_t = np.zeros(n_truth)
    it = 0
    events: list[tuple[float, str]] = []
    on_ms, on_wr, on_js, prepare = loop.on_motor_state, loop.on_wrench, loop.on_joint_state, loop.prepare_next
    state, apply, truth_due = cycle.state, cycle.apply, cycle.truth_due
    identity = bool(np.array_equal(model_from_cmd, np.arange(n)))
    t_loop, c_loop = time.perf_counter(), time.process_time()
    for k in range(n_steps):
        st = state()  # the same samples; everything below copies what it keeps
        s, t, ns, tau_applied = st.sensors, st.time, st.stamp_ns, st.tau_applied
        if st.events is not None:
            events.append((t, st.events))
        stamps[k] = t
        block[k] = s.block
        tau_app[k] = tau_applied
        wr[k] = s.wrench
        on_ms(JointSample(ns, names, s.theta, s.dtheta, tau_applied), 0)
        on_wr(WrenchSample(ns, s.wrench), 0)
        o = on_js(JointSample(ns, names, s.q, s.dq, s.tau_s), 0)
        if truth_due():
            truth_t[it] = t
            cycle.truth_into(truth[it])
            it += 1
        tau_model = None
        if o is not None:
            if o.publish:
                tau_model = o.tau if identity else np.asarray(o.tau, dtype=float)[model_from_cmd]
                if o.stamped:
                    c = cmd[k]
                    if o.q is not None:
                        c[0] = o.q
                    if o.dq is not None:
                        c[1] = o.dq
                    c[2] = o.tau
                    cmd_have[k] = True
                prepare(o.stamp_ns)  # the next state's reference part, as the node does after publishing
            if o.signals:
                sig.add(k, o.signals)
        apply(tau_model)
    loop_wall, loop_cpu = time.perf_counter() - t_loop, time.process_time() - c_loop
    c = cmd[cmd_have]
    cmd_t = stamps[cmd_have]
    sigs = sig.series(stamps, cmd_names, idx)

    tau_max = np.asarray(model.sea.tau_max, dtype=float)[[list(names).index(j) for j in joints]]
    meta = run_meta(exp, params, tau_max, controller_params=exp.controller_params)
    R = lambda spec: spec.resolved(CONTROLLER_NODE)  # noqa: E731
    b = [block[:, i * n:(i + 1) * n] for i in range(5)]  # q, theta, dq, dtheta, tau_s
    series: dict[str, object] = {
        R(T.JOINT_STATES): _series(stamps, names, b[0], b[2], b[4]),
        R(T.MOTOR_STATES): _series(stamps, names, b[1], b[3], tau_app),
        R(T.WRENCH): WrenchSeries(stamps, stamps, wr[:, :3], wr[:, 3:]),
        R(T.CLOCK): stamps.copy(),
        R(T.TORQUE_COMMAND_STAMPED): _series(cmd_t, cmd_names, c[:, 0][:, idx], c[:, 1][:, idx], c[:, 2]),
        R(T.TORQUE_COMMAND): ArraySeries(cmd_t.copy(), np.ascontiguousarray(c[:, 2])),
        R(T.SIM_EVENTS): events,
        R(T.SIM_TRUTH): ArraySeries(truth_t[:it], truth[:it]),
        R(T.SIG_Q_D): sigs["q_d"], R(T.SIG_THETA_D): sigs["theta_d"],
        R(T.SIG_TAU_PSS): sigs["tau_pss"], R(T.SIG_TAU): sigs["tau"],
        R(T.SIG_GAINS): sigs["gains"], R(T.SIG_ENERGY): sigs["energy"],
        R(T.SIG_CONTACT): sigs["contact"], R(T.SIG_TIMING): sigs["timing"],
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
        "diagnostics": {"harness": {"bad_commands": str(cycle.bad_commands), "counts": json.dumps(loop.counts)}},
        "transport": "in_process",
    }
    metrics = compute_metrics(run, messages_published=published, extra=extra)
    for name in exp.metrics:
        metrics.update(extra_metrics(name, run, exp))
    res = HarnessResult(exp, metrics, run, wall_time_s=wall, loop_wall_s=loop_wall, loop_cpu_s=loop_cpu)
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
