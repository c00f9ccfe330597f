"""``umvic_controller``: the UMVIC (or a baseline) controller as a ROS 2 node.

    ros2 run umvic_ros umvic_controller --ros-args --params-file config/umvic.yaml
    .venv/bin/umvic_controller --ros-args -p use_sim_time:=true -p loop.mode:=timer

The node only converts messages, keeps time, guards its inputs and calls the control core
(``make_controller``); the law itself is in ``umvic_ros.control``. Topic names, types and QoS
come from ``umvic_ros.nodes.topics`` (see its docstring for the signal layouts).

Inputs (relative names, remappable): ``joint_states`` (link q, q'; effort = K (th - q)),
``motor_states`` (th, th'), or with ``motor_state_source: spring_torque`` th = q + tau_s / K and
th' from the filter of ``conversions.SpringTorqueMotorEstimate``; ``wrench`` (WrenchStamped,
for the contact trigger of section VI.C and the law's wrench input); messages are matched by
joint name (extra names ignored; missing or duplicated configured joints rejected).

Outputs: ``torque_command`` (Float64MultiArray, ``joints`` order), ``torque_command_stamped``
(JointState: effort = the same torques, position/velocity = the q, q' used, header.stamp =
stamp of the state used), the signals ``~/q_d ~/theta_d ~/tau_pss ~/gains ~/energy ~/contact
~/timing ~/tau`` (standard messages; layouts in ``topics``), ``/diagnostics`` at
``diagnostics_rate`` Hz: every rejected-input counter, the trigger window in seconds at the
measured wrench rate, loop statistics, the safety state.

Time. ``t = (stamp - epoch)``, in seconds, where ``epoch`` is the whole second of the first
state stamp (so a simulation starting at 0 uses t = stamp exactly; wall-clock stamps keep full
resolution). In ``state_triggered`` mode (default) one step is computed per state sample, at
the state's stamp; with ``loop.sync: exact`` a step waits until joint_states, motor_states (if
used) and wrench (if ``loop.require_wrench``) with the SAME stamp have arrived: deterministic
in lockstep. ``loop.sync: latest`` steps on each joint_states with the latest other inputs
(robots that stream topics at different rates). In ``timer`` mode a dedicated thread runs at
``loop.rate_hz`` on absolute deadlines (SCHED_FIFO priority ``loop.fifo_priority`` and CPU
``loop.cpu`` when permitted) with the latest state, t from the node clock, while an
EventsExecutor delivers messages. In ``state_triggered`` mode those two parameters apply to
the executor thread, where the steps run. ``loop.raw_inputs`` (default true): the three state
topics are taken as CDR bytes and read by ``conversions.RawReader`` (the same values, about
half the executor CPU per message). ``torque_command_stamped`` is published before
``torque_command``; the output messages are built once and refilled. The README section
"Real-time on a robot PC" and ``umvic_bench loop`` (bench/loop.py) give the set-up and the
figures measured.

Staleness. The state is stale when it is older than ``loop.stale_timeout`` s, measured on the
ROS clock against its stamp when ``use_sim_time`` is true (so a lockstep simulation, whose
clock only moves when we answer, is never stale) and by wall-clock receive age otherwise.
``stale_timeout: 0`` means ``loop.stale_periods`` times the measured state period, at least
``loop.stale_min``. In state-triggered mode a watchdog timer checks it every ``WATCHDOG_PERIOD`` (5 ms).

Safe behaviour (issue 7). Every command is finite and inside ``safety.torque_limit`` (default:
the actuator limits) and changes at most ``safety.torque_rate_max`` Nm/s. Invalid or stale
state -> HOLD: command g(q_last) (the last valid link pose) for at most ``safety.hold_time`` s,
then TERMINAL: ``safety.terminal_action`` ``zero`` (publish zero torque) or ``stop`` (publish
nothing; for drivers with their own command timeout, Baxter's 0.2 s). Recovery: after
``safety.recovery_samples`` consecutive valid samples the law restarts from the measured pose
(``Controller.reset``: gains ramp in). A non-finite law output is treated as invalid state.

Bring-up. The first valid state starts the law there (reset: gains ramp in over
``gains.ramp_time``) with the trajectory of the parameters starting at the measured pose;
the rate limit starts from the measured motor torque. ``torque_scale`` multiplies the command;
``shadow: true`` computes and publishes the signals but no torque commands.

Services (std_srvs/Trigger): ``~/hold`` (reference frozen at the measured pose, law keeps
running), ``~/resume`` (trajectory restarts from the measured pose, gains ramp in),
``~/reset_trigger`` (leave contact now, K_PJ ramps back), ``~/tare_wrench`` (current window
mean of the wrench force becomes the offset, for the trigger and the law).

Parameters are declared from the parameter file's content with descriptors (ranges, read-only
for structural ones); runtime updates of ``gains.*``, ``trigger.*``, ``torque_scale``,
``shadow``, ``safety.*`` and ``loop.stale_*`` are validated by constructing the controller
from the candidate parameter set (its loader and gain conditions, for the nominal AND the
contact K_PJ) and refused with the reason otherwise; accepted gain changes go to
``Controller.set_gain_targets`` (decreases at once, increases ramp).
"""

from __future__ import annotations

import copy
import math
import os
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
import yaml

from umvic_ros.control.config import ConfigError, flatten, load_config, nest  # noqa: F401 (nest: used by tests)
from umvic_ros.control.interface import MeasuredState, Reference, make_controller
try:  # control/task.py (task switching on the measured pose), added to this node by its author
    from umvic_ros.control.task import with_task
except ModuleNotFoundError as _e:  # not in this checkout yet: plain trajectories
    if _e.name != "umvic_ros.control.task":
        raise

    def with_task(config, model, traj):
        return traj
from umvic_ros.control.trigger import ContactTrigger, TriggerConfig
from umvic_ros.nodes import topics as T
from umvic_ros.nodes.conversions import (
    InputError,
    JointMatcher,
    JointTrajectoryReference,
    RawReader,
    SpringTorqueMotorEstimate,
    f64_array,
    fill_joint_state,
    set_joint_arrays,
    set_stamp_ns,
    stamp_to_ns,
    wrench_array,
)

NODE_NAME = "umvic_controller"

# --------------------------------------------------------------------------------- config
#: keys that may change while running (everything else is read-only after start; the
#: loader's ``read_only`` flags add to this)
RUNTIME_PREFIXES = ("gains.", "trigger.", "safety.", "umvic.p_d")
RUNTIME_KEYS = ("torque_scale", "shadow", "loop.stale_timeout", "loop.stale_periods", "loop.stale_min",
                "loop.signal_decimation")


def is_runtime(name: str) -> bool:
    return name in RUNTIME_KEYS or name.startswith(RUNTIME_PREFIXES)


def load_params_file(path, node_name: str = NODE_NAME) -> dict:
    """The ``ros__parameters`` mapping of ``node_name`` (or ``/**``) in a ROS parameter file."""
    with open(path) as f:
        data = yaml.safe_load(f) or {}
    for key in (node_name, "/" + node_name, "/**"):
        if key in data:
            return dict(data[key].get("ros__parameters", {}))
    raise ConfigError(f"{path}: no '{node_name}: ros__parameters:' section")


def default_params() -> dict:
    """config/umvic.yaml of the package (the defaults a params file overrides), if present."""
    from umvic_ros.paths import config_path

    try:
        p = config_path("umvic.yaml")
    except FileNotFoundError:
        return {}
    return load_params_file(p) if p.exists() else {}


@dataclass
class NodeConfig:
    """What the node reads from the validated ``Config`` (per-joint arrays in MODEL order)."""

    config: Any  # umvic_ros.control.config.Config
    joints: tuple[str, ...]  # command (``joints``) order
    cmd_from_model: np.ndarray  # cmd[i] = model[cmd_from_model[i]]
    values: dict[str, Any]  # flat node keys -> validated value
    torque_limit: np.ndarray  # model order
    trigger: TriggerConfig
    gains: dict[str, np.ndarray]  # nominal targets, model order

    def __getitem__(self, key):
        return self.values[key]


def node_config(params: Mapping, model) -> NodeConfig:
    """Validate the whole parameter set with the one loader (control/config.py)."""
    cfg = load_config(params, model)
    mj = tuple(model.joint_names)
    joints = tuple(cfg.joints)
    cmd_from_model = np.array([mj.index(j) for j in joints], dtype=np.intp)
    loop, safety = cfg.section("loop"), cfg.section("safety")
    vals = {"controller": cfg.controller, "torque_scale": float(cfg.torque_scale), "shadow": bool(cfg.shadow),
            "motor_state_source": cfg.motor_state_source}
    for sec_name, sec in (("loop", loop), ("safety", safety)):
        for k in sec.keys():
            vals[f"{sec_name}.{k}"] = sec[k]
    if vals["loop.mode"] == "timed":
        vals["loop.mode"] = "timer"
    lim = safety.torque_limit
    limit = np.array(model.sea.tau_max, dtype=float) if lim is None else np.array(lim, dtype=float)
    trig = cfg.section("trigger")
    gains = {}
    g = cfg.section("gains")
    for k in T.GAIN_NAMES:
        try:
            gains[k] = np.array(getattr(g, k), dtype=float)
        except AttributeError:
            pass
    return NodeConfig(cfg, joints, cmd_from_model, vals, limit, trig, gains)


def build_controller(params: Mapping, model):
    """Validate everything (the loader checks the gain conditions of the nominal and the contact
    gain sets) and construct (node config, controller). Raises ValueError naming the key."""
    cfg = node_config(params, model)
    ctrl = make_controller(cfg["controller"], model, params)
    return cfg, ctrl


def make_reference_trajectory(cfg: NodeConfig, q0: np.ndarray, t0: float):
    """The parameter trajectory from q0 at t0 (control/trajectory.py)."""
    from umvic_ros.control.trajectory import make_trajectory

    return make_trajectory(cfg.config, q0, t0)


class HoldTrajectory:
    """q_d = q0 constant (used by ~/hold)."""

    def __init__(self, q0: np.ndarray):
        z = np.zeros_like(q0)
        self.ref = Reference(np.array(q0, dtype=float), z, z.copy(), z.copy(), z.copy())

    def sample(self, t: float) -> Reference:
        return self.ref



# ---------------------------------------------------------------------------- the loop logic
RUN, HOLD, TERMINAL, START = "run", "hold", "terminal", "start"
#: s, period of the state-triggered mode's staleness watchdog: stale state is detected at most
#: this long after ``stale_timeout`` (within two stale periods for timeouts >= this period;
#: the automatic timeout is at least ``loop.stale_min`` = 10 ms by default)
WATCHDOG_PERIOD = 0.005
#: a reference from the topic is refused when it would move q_d (rad) / q_d' (rad/s) by more
#: than this at the moment it is accepted (its first points at or before now, a past stamp)
REFERENCE_JUMP_Q = 1e-3
REFERENCE_JUMP_DQ = 1e-2
MODE_CODE = {RUN: 0, HOLD: 1, TERMINAL: 2, START: 2}


@dataclass
class Output:
    """One step's result. ``tau`` in command (joints) order; ``publish`` False: send nothing."""

    stamp_ns: int
    tau: np.ndarray
    publish: bool
    q: np.ndarray | None
    dq: np.ndarray | None
    signals: dict | None  # None: no signals this step
    stamped: bool = True  # False for watchdog outputs (no state to stamp them with)


class ControlLoop:
    """The node's logic without rclpy: input guards, sync, safe behaviour, limits, trigger.

    Feed messages with ``on_joint_state/on_motor_state/on_wrench`` (they return an ``Output``
    when a state-triggered step ran), call ``timer_step(now)`` in timer mode and
    ``watchdog(now)`` in state-triggered mode. ``now`` is (ros_ns, wall_ns).
    """

    def __init__(self, model, params: Mapping, use_sim_time: bool = False):
        self.model = model
        self.params = copy.deepcopy(dict(params))
        self.cfg, self.controller = build_controller(self.params, model)
        self.use_sim_time = use_sim_time
        self.n = model.n
        mj = tuple(model.joint_names)
        self.matcher = JointMatcher(mj)  # arrays in MODEL order
        self.K = np.asarray(model.sea.K, dtype=float)
        self.tau_max = np.asarray(model.sea.tau_max, dtype=float)
        self.lock = threading.RLock()
        self.counts: dict[str, int] = {}
        self.trigger = ContactTrigger(self.cfg.trigger, mj, self._nominal_K_PJ())
        self.spring_est = SpringTorqueMotorEstimate(self.K, self.cfg["loop.spring_filter_hz"])
        self.state = START
        self.epoch_ns: int | None = None
        self.traj = None
        self.hold_ref = None  # ~/hold
        self.ext_traj = None  # from the reference topic
        self.tau_prev: np.ndarray | None = None
        self.t_prev: float | None = None
        self.q_last: np.ndarray | None = None
        self.last_valid: MeasuredState | None = None
        self.valid_run = 0
        self.hold_start_t: float | None = None
        self.hold_start_wall: int | None = None
        self.wrench_offset = np.zeros(6)
        self.steps = 0
        self.saturations = 0
        self.rate_limited = 0
        # inputs
        self._js: dict | None = None  # latest parsed joint state (pending step if not consumed)
        self._js_consumed = True
        self._ms: dict | None = None
        self._wr: dict | None = None
        self._wr_queue: deque = deque()
        self._last_js_stamp: int | None = None
        self._last_ms_stamp: int | None = None
        self._last_wr_stamp: int | None = None
        self.recv_intervals: deque = deque(maxlen=200)
        self._last_js_recv: int | None = None
        self.wr_intervals: deque = deque(maxlen=200)
        # telemetry
        self.timing = {"period": 0.0, "compute": 0.0, "state_age": 0.0, "stamp_age": 0.0}
        self.missed = 0
        self.cycles = 0  # timer mode: deadlines passed
        self.stats: dict[str, deque] = {k: deque(maxlen=4000) for k in ("period", "compute", "state_age")}
        self._decim = 0

    # ------------------------------------------------------------------ helpers
    def count(self, kind: str, n: int = 1) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + n

    def _nominal_K_PJ(self) -> np.ndarray:
        return self.cfg.gains.get("K_PJ", np.zeros(self.n))

    def t_of(self, stamp_ns: int) -> float:
        if self.epoch_ns is None:
            self.epoch_ns = (stamp_ns // 1_000_000_000) * 1_000_000_000
        return (stamp_ns - self.epoch_ns) * 1e-9

    def state_period(self) -> float:
        if len(self.recv_intervals) < 5:
            return float("nan")
        return float(np.median(self.recv_intervals)) * 1e-9

    def stale_timeout(self) -> float:
        st = self.cfg["loop.stale_timeout"]
        if st > 0:
            return st
        p = self.state_period()
        if not math.isfinite(p):
            p = 1.0 / self.cfg["loop.rate_hz"]
        return max(self.cfg["loop.stale_periods"] * p, self.cfg["loop.stale_min"])

    def signal_decimation(self) -> int:
        d = self.cfg["loop.signal_decimation"]
        if d > 0:
            return d
        qos = self.cfg["loop.qos"]
        if qos == "auto":
            qos = T.LOCKSTEP if self.cfg["loop.mode"] == "state_triggered" else T.REALTIME
        return 1 if qos == T.LOCKSTEP else 10

    # ------------------------------------------------------------------ input callbacks
    def on_joint_state(self, msg, recv_ns: int) -> Output | None:
        with self.lock:
            stamp = stamp_to_ns(msg.header.stamp)
            if self._last_js_recv is not None:
                self.recv_intervals.append(recv_ns - self._last_js_recv)
            self._last_js_recv = recv_ns
            if self._last_js_stamp is not None and stamp <= self._last_js_stamp:
                self.count("joint_states.stamp_backwards" if stamp < self._last_js_stamp else "joint_states.stamp_repeated")
                return None
            self._last_js_stamp = stamp
            entry = {"stamp": stamp, "recv": recv_ns, "error": None}
            try:
                q, dq, tau_s = self.matcher.take(msg.name, {"position": msg.position, "velocity": msg.velocity,
                                                            "effort": msg.effort}, ("position", "velocity", "effort"))
                entry.update(q=q, dq=dq, tau_s=tau_s)
            except InputError as e:
                self.count(f"joint_states.{e.kind}")
                entry["error"] = f"joint_states: {e}"
            self._js = entry
            self._js_consumed = False
            return self._try_state_step()

    def on_motor_state(self, msg, recv_ns: int) -> Output | None:
        with self.lock:
            if self.cfg["motor_state_source"] != "motor_states":
                return None
            stamp = stamp_to_ns(msg.header.stamp)
            if self._last_ms_stamp is not None and stamp <= self._last_ms_stamp:
                self.count("motor_states.stamp_backwards" if stamp < self._last_ms_stamp else "motor_states.stamp_repeated")
                return None
            self._last_ms_stamp = stamp
            entry = {"stamp": stamp, "recv": recv_ns, "error": None}
            try:
                th, dth = self.matcher.take(msg.name, {"position": msg.position, "velocity": msg.velocity},
                                            ("position", "velocity"))
                entry.update(theta=th, dtheta=dth)
            except InputError as e:
                self.count(f"motor_states.{e.kind}")
                entry["error"] = f"motor_states: {e}"
            self._ms = entry
            return self._try_state_step()

    def on_wrench(self, msg, recv_ns: int) -> Output | None:
        with self.lock:
            stamp = stamp_to_ns(msg.header.stamp)
            if self._last_wr_stamp is not None and stamp <= self._last_wr_stamp:
                self.count("wrench.stamp_backwards" if stamp < self._last_wr_stamp else "wrench.stamp_repeated")
                return None
            if self._last_wr_stamp is not None:
                self.wr_intervals.append(stamp - self._last_wr_stamp)
            self._last_wr_stamp = stamp
            entry = {"stamp": stamp, "w": None}
            try:
                w = wrench_array(msg)
                fn = float(np.linalg.norm(w[:3]))
                if fn > self.cfg["safety.wrench_max"]:
                    raise InputError("wrench_too_large", f"wrench force {fn:.1f} N above safety.wrench_max")
                entry["w"] = w
                self._wr_queue.append((stamp, w))
                if len(self._wr_queue) > 10000:
                    self._wr_queue.popleft()
            except InputError as e:
                self.count(f"wrench.{e.kind}")
            self._wr = entry
            return self._try_state_step()

    def on_reference(self, msg, recv_ns: int) -> None:
        """A JointTrajectory replaces the reference from the next step (validated first)."""
        with self.lock:
            if self.state != RUN or self.t_prev is None:
                self.count("reference.not_running")
                return
            t = self.t_prev
            stamp = stamp_to_ns(msg.header.stamp)
            t0 = t if stamp == 0 else self.t_of(stamp)
            current = (self.ext_traj or self.traj).sample(t)
            try:
                new = JointTrajectoryReference(msg, self.matcher, t0, current, self.model.q_min,
                                               self.model.q_max, self.model.dq_max)
                r = new.sample(t)
                jump_q = float(np.abs(r.q - current.q).max())
                jump_dq = float(np.abs(r.dq - current.dq).max())
                if jump_q > REFERENCE_JUMP_Q or jump_dq > REFERENCE_JUMP_DQ:
                    raise InputError("reference_jump", f"q_d would jump by {jump_q:.4f} rad, q_d' by {jump_dq:.4f} "
                                     "rad/s at acceptance (points at or before now that the reference in use does not "
                                     "pass through)")
                self.ext_traj = new
                self.count("reference.accepted")
            except InputError as e:
                self.count(f"reference.{e.kind}")
                self.last_error = f"reference: {e}"

    # ------------------------------------------------------------------ state assembly
    def _ready(self) -> bool:
        js = self._js
        if js is None or self._js_consumed:
            return False
        if self.cfg["loop.mode"] != "state_triggered":
            return False
        if self.cfg["loop.sync"] == "exact":
            s = js["stamp"]
            if self.cfg["motor_state_source"] == "motor_states" and (self._ms is None or self._ms["stamp"] != s):
                return False
            if self.cfg["loop.require_wrench"] and (self._wr is None or self._wr["stamp"] != s):
                return False
        elif self.cfg["motor_state_source"] == "motor_states" and self._ms is None:
            return False
        return True

    def _try_state_step(self) -> Output | None:
        if not self._ready():
            return None
        self._js_consumed = True
        t0 = time.perf_counter()
        out = self._step(self._js["stamp"], self._js["recv"])
        self._telemetry(t0, self._js["recv"], time.monotonic_ns(), None)
        return out

    def _assemble(self, t: float) -> tuple[MeasuredState | None, str | None]:
        js = self._js
        if js is None:
            return None, "no joint_states yet"
        if js["error"]:
            return None, js["error"]
        q, dq, tau_s = js["q"], js["dq"], js["tau_s"]
        if self.cfg["motor_state_source"] == "motor_states":
            ms = self._ms
            if ms is None:
                return None, "no motor_states yet"
            if ms["error"]:
                return None, ms["error"]
            th, dth = ms["theta"], ms["dtheta"]
        else:
            th, dth = self.spring_est.update(self.t_of(js["stamp"]), q, dq, tau_s)
        # range guards (issue 7 item 1)
        b = self._bounds()
        out = (q < b["q_lo"]) | (q > b["q_hi"])
        if out.any():
            self.count("state.position_out_of_limits")
            return None, f"q outside joint limits for {self._names(out)}"
        out = np.abs(dq) > b["vlim"]
        if out.any():
            self.count("state.velocity_out_of_limits")
            return None, f"q' beyond {self.cfg['safety.velocity_factor']} x velocity limit for {self._names(out)}"
        out = np.abs(th - q) > b["dlim"]
        if out.any():
            self.count("state.deflection_too_large")
            return None, f"spring deflection |th - q| beyond {self.cfg['safety.deflection_factor']} x tau_max/K for {self._names(out)}"
        wrench = None
        if self._wr is not None and self._wr["w"] is not None:
            wrench = self._wr["w"] - self.wrench_offset
        return MeasuredState(q, dq, th, dth, wrench), None

    def _names(self, mask) -> list[str]:
        return [self.model.joint_names[i] for i in np.flatnonzero(mask)]

    # ------------------------------------------------------------------ the step
    def _consume_wrench(self) -> None:
        changed = False
        while self._wr_queue:
            stamp, w = self._wr_queue.popleft()
            changed |= self.trigger.update(self.t_of(stamp), w)
        if changed:
            self._apply_gain_targets({"K_PJ": self.trigger.targets()})

    def _apply_gain_targets(self, targets: dict) -> None:
        if self.state == RUN and self.t_prev is not None:
            self.controller.set_gain_targets(targets, self.t_prev)

    def _step(self, stamp_ns: int, recv_ns: int | None, t: float | None = None) -> Output:
        """One control step for the state with ``stamp_ns`` (t defaults to its time)."""
        if t is None:
            t = self.t_of(stamp_ns)
        state, err = self._assemble(t)
        self._consume_wrench()
        dt = 0.0 if self.t_prev is None else min(max(t - self.t_prev, 0.0), 0.1)
        self.steps += 1
        if err is not None:
            self.count("state.invalid")
            self.last_error = err
            return self._unsafe(stamp_ns, t, dt, err)
        self.valid_run += 1
        self.q_last = state.q
        self.last_valid = state
        if self.tau_prev is None:  # bring-up: the rate limit starts from the measured torque
            self.tau_prev = np.clip(self._js["tau_s"], -self.tau_max, self.tau_max) if self._js else np.zeros(self.n)
        if self.state == START or (self.state in (HOLD, TERMINAL) and self.valid_run >= self.cfg["safety.recovery_samples"]):
            try:
                self._restart(t, state)
            except (ValueError, KeyError) as e:  # e.g. TrajectoryError: the reference from this pose is refused
                self.count("trajectory.refused")
                self.last_error = f"restart refused: {e}"
                self.valid_run = 0  # retried after recovery_samples valid samples
                if self.state == START:
                    self.state = TERMINAL
                return self._unsafe(stamp_ns, t, dt, self.last_error)
        if self.state != RUN:
            return self._unsafe(stamp_ns, t, dt, None)
        if self.hold_ref is None and hasattr(self.traj, "observe"):  # control/task.py: switch on measured q
            self.traj.observe(t, state.q)
        if self.hold_ref is not None:
            ref = self.hold_ref.sample(t)
        else:
            ref = (self.ext_traj or self.traj).sample(t)
        try:
            out = self.controller.step(t, state, ref)
            tau_law = np.array(out.tau, dtype=float)
        except (ValueError, FloatingPointError) as e:  # the law refuses (e.g. non-finite torque)
            self.last_error = f"law: {e}"
            tau_law = np.full(self.n, np.nan)
        if not np.isfinite(tau_law).all():
            self.count("law.nonfinite_output")
            self.valid_run = 0
            return self._unsafe(stamp_ns, t, dt, "law output non-finite")
        tau = self._limit(tau_law * self.cfg["torque_scale"], dt)
        self.t_prev = t
        sig = self._signals(out, ref, tau_law, tau, state) if self._want_signals() else None
        publish = not self.cfg["shadow"]
        return Output(stamp_ns, tau[self.cfg.cmd_from_model], publish, state.q, state.dq, sig)

    def prepare_next(self, stamp_ns: int) -> None:
        """Off the state-to-torque path, once the command for the state at ``stamp_ns`` is out
        (state-triggered mode): the law's reference-only part (``prepare``: th_d, th_d', th_d''
        and tau_MD's reference part, eqs. 9, 32, 33) for the next expected state, one nominal
        period (1 / loop.rate_hz) later. The law's step uses it only when that state comes at
        exactly that time with the same q_d, q_d', q_d'' (its cache compares them), else it
        computes them itself: a late, early or dropped state, or a changed reference, costs
        time, never a different torque."""
        with self.lock:
            prepare = getattr(self.controller, "prepare", None)
            if prepare is None or self.state != RUN or self.cfg["loop.mode"] != "state_triggered":
                return
            t = self.t_of(stamp_ns + int(round(1e9 / self.cfg["loop.rate_hz"])))
            try:
                ref = (self.hold_ref or self.ext_traj or self.traj).sample(t)
                prepare(t, ref)
                self.count("prepare.ahead")
            except (ValueError, FloatingPointError, KeyError) as e:  # the step computes it again
                self.count("prepare.failed")
                self.last_error = f"prepare: {e}"

    def _restart(self, t: float, state: MeasuredState) -> None:
        """Start the law at the measured pose: gains ramp in, trajectory from q."""
        self.controller.reset(t, state)
        self.traj = with_task(self.cfg.config, self.model, make_reference_trajectory(self.cfg, state.q.copy(), t))
        self.hold_ref = HoldTrajectory(state.q.copy()) if self.hold_ref is not None else None
        self.ext_traj = None  # a restart starts from the measured pose with the parameter trajectory
        if self.state != START:
            self.count("safety.recoveries")
        self.state = RUN
        self.hold_start_t = None
        self.hold_start_wall = None
        # the trigger's current K_PJ (contact) applies from the start
        if self.trigger.active:
            self.controller.set_gain_targets({"K_PJ": self.trigger.targets()}, t)

    def _limit(self, tau: np.ndarray, dt: float) -> np.ndarray:
        """Clamp to the torque limit, then limit the change from the previous command to
        torque_rate_max * dt (dt <= 0, e.g. the first step, counts as one nominal period
        1 / loop.rate_hz)."""
        b = self._bounds()
        lim, neg = b["lim"], b["neg_lim"]
        c = _clip(tau, neg, lim)
        if (c != tau).any():
            self.saturations += 1
        if self.tau_prev is not None:
            if dt <= 0.0:
                dt = 1.0 / self.cfg["loop.rate_hz"]
            step = b["rate_max"] * dt
            r = _clip(c, self.tau_prev - step, self.tau_prev + step)
            if (r != c).any():
                self.rate_limited += 1
            c = _clip(r, neg, lim)
        self.tau_prev = c
        return c

    def _bounds(self) -> dict:
        """Per-config constants of the guards and limits (recomputed when ``cfg`` changes)."""
        b = self._bounds_cache
        if b is not None and b["cfg"] is self.cfg:
            return b
        cfg, model = self.cfg, self.model
        m = cfg["safety.position_margin"]
        lim = cfg.torque_limit
        self._bounds_cache = b = {
            "cfg": cfg, "lim": lim, "neg_lim": -lim, "rate_max": cfg["safety.torque_rate_max"],
            "q_lo": model.q_min - m, "q_hi": model.q_max + m,
            "vlim": cfg["safety.velocity_factor"] * np.asarray(model.dq_max),
            "dlim": cfg["safety.deflection_factor"] * self.tau_max / self.K,
            "motor_states": cfg["motor_state_source"] == "motor_states",
        }
        return b

    _bounds_cache: dict | None = None

    def _unsafe(self, stamp_ns: int, t: float, dt: float, err: str | None, wall_ns: int | None = None,
                stamped: bool = True) -> Output:
        """HOLD g(q_last) for at most hold_time, then the terminal action. The hold time runs on
        the state stamps when driven by messages (deterministic in lockstep) and on the wall
        clock ``wall_ns`` when driven by the watchdog or the timer."""
        if err is not None:
            self.valid_run = 0
        if self.state == RUN:
            self.state = HOLD
            self.hold_start_t = t
            self.hold_start_wall = wall_ns if wall_ns is not None else (self._js or {}).get("recv")
            self.count("safety.holds")
        if self.state == HOLD:
            if wall_ns is not None and self.hold_start_wall is not None:
                elapsed = (wall_ns - self.hold_start_wall) * 1e-9
            else:
                elapsed = t - self.hold_start_t if self.hold_start_t is not None else 0.0
            if elapsed >= self.cfg["safety.hold_time"] - 1e-12:
                self.state = TERMINAL
                self.count("safety.terminal")
        if self.state == HOLD and self.q_last is not None:
            target = np.asarray(self.model.gravity(self.q_last), dtype=float) * self.cfg["torque_scale"]
        else:  # TERMINAL or START without a valid pose
            target = np.zeros(self.n)
        if self.tau_prev is None:
            self.tau_prev = np.zeros(self.n)
        tau = self._limit(target, dt)  # the rate limit applies on the way to g(q) and to zero
        if dt > 0:
            self.t_prev = t
        publish = not self.cfg["shadow"] and not (self.state == TERMINAL and self.cfg["safety.terminal_action"] == "stop")
        q = self._js["q"] if (self._js and self._js.get("q") is not None) else None
        dq = self._js["dq"] if (self._js and self._js.get("dq") is not None) else None
        sig = None
        if self._want_signals():
            sig = {"timing": self._timing_vector()}
        return Output(stamp_ns, tau[self.cfg.cmd_from_model], publish, q, dq, sig, stamped)

    # ------------------------------------------------------------------ timer / watchdog
    def is_stale(self, ros_now_ns: int, wall_now_ns: int) -> bool:
        js = self._js
        if js is None:
            return False  # nothing to be stale yet: START publishes nothing
        to = self.stale_timeout()
        if self.use_sim_time:
            return (ros_now_ns - js["stamp"]) * 1e-9 > to
        return (wall_now_ns - js["recv"]) * 1e-9 > to

    def watchdog(self, ros_now_ns: int, wall_now_ns: int) -> Output | None:
        """State-triggered mode: called periodically; on stale state the safe behaviour runs
        on wall time (HOLD, then terminal), published unstamped (torque_command only)."""
        with self.lock:
            if self.state == START or not self.is_stale(ros_now_ns, wall_now_ns):
                self._last_watchdog_wall = None
                return None
            self.count("state.stale_checks")
            if self.state == RUN:
                self.count("state.stale")
            self.valid_run = 0
            t = self.t_prev if self.t_prev is not None else 0.0
            dt = 0.0
            if self._last_watchdog_wall is not None:
                dt = min((wall_now_ns - self._last_watchdog_wall) * 1e-9, 0.1)
            self._last_watchdog_wall = wall_now_ns
            # the rate limit runs on wall time between watchdog outputs
            return self._unsafe(self._js["stamp"], t, dt, "stale", wall_ns=wall_now_ns, stamped=False)

    _last_watchdog_wall: int | None = None

    def timer_step(self, ros_now_ns: int, wall_now_ns: int) -> Output | None:
        """Timer mode: one step with the latest state at the node clock's time."""
        with self.lock:
            if self._js is None:
                return None
            t0 = time.perf_counter()
            if self.epoch_ns is None:
                self.t_of(self._js["stamp"])
            t = (ros_now_ns - self.epoch_ns) * 1e-9
            if self.t_prev is not None and t <= self.t_prev:
                t = self.t_prev + 1.0 / self.cfg["loop.rate_hz"]  # clock jump back / not moving
            if self.is_stale(ros_now_ns, wall_now_ns):
                if self.state == RUN:
                    self.count("state.stale")
                self.steps += 1
                self._consume_wrench()
                dt = 0.0 if self.t_prev is None else min(t - self.t_prev, 0.1)
                out = self._unsafe(self._js["stamp"], t, dt, "stale", wall_ns=wall_now_ns)
            else:
                fresh = not self._js_consumed
                self._js_consumed = True
                if not fresh and self.state != RUN:
                    # no new sample: do not count it again towards recovery
                    self.valid_run = max(self.valid_run - 1, 0)
                out = self._step(self._js["stamp"], self._js["recv"], t=t)
            self._telemetry(t0, self._js["recv"], wall_now_ns, ros_now_ns)
            return out

    # ------------------------------------------------------------------ telemetry & signals
    def _telemetry(self, t0: float, recv_ns: int, wall_now_ns: int, ros_now_ns: int | None) -> None:
        now = time.perf_counter()
        compute = now - t0
        prev = getattr(self, "_tel_prev", None)
        self._tel_prev = t0
        period = (t0 - prev) if prev is not None else 0.0
        age = max(wall_now_ns - recv_ns, 0) * 1e-9
        self.timing = {"period": period, "compute": compute, "state_age": age,
                       "stamp_age": ((ros_now_ns - self._js["stamp"]) * 1e-9) if ros_now_ns is not None else 0.0}
        if prev is not None:
            self.stats["period"].append(period)
        self.stats["compute"].append(compute)
        self.stats["state_age"].append(age)

    def _timing_vector(self) -> list[float]:
        tm = self.timing
        return [tm["period"], tm["compute"], tm["state_age"], tm["stamp_age"], float(self.missed), float(self.steps),
                float(self.mode_code())]

    def mode_code(self) -> int:
        if self.cfg["shadow"]:
            return 3
        if self.hold_ref is not None and self.state == RUN:
            return 4
        return MODE_CODE[self.state]

    def _want_signals(self) -> bool:
        self._decim += 1
        if self._decim >= self.signal_decimation():
            self._decim = 0
            return True
        return False

    def _signals(self, out, ref: Reference, tau_law, tau, state) -> dict:
        r = out.record
        n = self.n
        z = np.zeros(n)

        def arr(key, default=z):
            v = r.get(key)
            return default if v is None else np.array(v, dtype=float).reshape(-1)  # copies: the law reuses buffers

        def num(key):
            v = r.get(key)
            try:
                f = float(v)
            except (TypeError, ValueError):
                return 0.0
            return f if math.isfinite(f) else 0.0

        targets = getattr(getattr(self.controller, "gains", None), "targets", None)
        gains = []
        for k in T.GAIN_NAMES:
            tgt = getattr(targets, k, None)
            gains.append((arr(k), arr("d" + k), z if tgt is None else np.asarray(tgt, dtype=float)))
        th_d = arr("theta_d")
        p_d = np.asarray(getattr(self.controller, "options", {}).get("p_d", z), dtype=float).reshape(-1)
        if p_d.shape != (n,):
            p_d = z
        dth_e = -arr("dtheta_E")  # th_e' = th' - th_d'
        return {
            "q_d": (ref.q.copy(), ref.dq.copy(), ref.ddq.copy()),
            "theta_d": (th_d, arr("dtheta_d"), arr("ddtheta_d")),
            "tau_pss": (p_d, dth_e, arr("tau_pss")),
            "gains": gains,
            "energy": [num("V"), num("E_psi"), num("p_ss"), num("p_sse"), num("p_sl"), num("pss_fraction_cum"),
                       num("n_store_empty")],
            "contact": [float(self.trigger.active), self.trigger.force_norm, self.cfg.trigger.force_threshold,
                        self.trigger.restore_threshold, float(self.cfg.trigger.window),
                        _nan0(self.trigger.window_seconds()), float(self.trigger.events)],
            "timing": self._timing_vector(),
            "tau": (tau, (np.abs(tau_law * self.cfg["torque_scale"]) > self.cfg.torque_limit).astype(float),
                    tau_law.copy()),
        }

    # ------------------------------------------------------------------ services
    def hold(self) -> str:
        with self.lock:
            if self.last_valid is None:
                return "no valid state yet"
            self.hold_ref = HoldTrajectory(self.last_valid.q.copy())
            return f"holding q = {np.round(self.last_valid.q, 4).tolist()}"

    def resume(self) -> str:
        with self.lock:
            self.hold_ref = None
            if self.last_valid is None or self.t_prev is None:
                return "no valid state yet"
            if self.state == RUN:
                self._restart(self.t_prev, self.last_valid)
            return "trajectory restarted from the measured pose"

    def reset_trigger(self) -> str:
        with self.lock:
            was = self.trigger.clear()
            self._apply_gain_targets({"K_PJ": self.trigger.targets()})
            return "contact cleared" if was else "trigger was not active"

    def tare_wrench(self) -> str:
        with self.lock:
            off = self.trigger.tare()
            if self._wr is not None and self._wr["w"] is not None:
                self.wrench_offset = np.r_[off, self._wr["w"][3:]]
            return f"wrench offset {np.round(self.wrench_offset, 4).tolist()}"

    # ------------------------------------------------------------------ parameters
    def try_update(self, changes: Mapping[str, Any]) -> str | None:
        """Validate a runtime update (flat names, per-joint arrays in ``joints`` order) with the
        loader (gain conditions of the nominal and contact sets included); apply it if valid.
        Returns the reason of a refusal, or None when applied."""
        with self.lock:
            for name in changes:
                if not is_runtime(name):
                    return f"{name}: read-only at runtime (restart the node to change it)"
            flat = flatten(self.params)
            flat.update({k: (list(v) if isinstance(v, (tuple, np.ndarray)) else v) for k, v in changes.items()})
            cand = nest(flat)
            try:
                cfg, ctrl = build_controller(cand, self.model)
            except (ValueError, KeyError, TypeError) as e:
                return str(e)
            if self.state != RUN:  # not running: the next (re)start uses the new controller
                self.controller = ctrl
            old_gains = self.cfg.gains
            trig_changed = any(k.startswith("trigger.") for k in changes)
            self.params, self.cfg = cand, cfg
            new_gains = cfg.gains
            if trig_changed:
                events = self.trigger.events
                self.trigger = ContactTrigger(cfg.trigger, self.model.joint_names, new_gains.get("K_PJ", np.zeros(self.n)))
                self.trigger.events = events
            else:
                self.trigger.set_nominal(new_gains.get("K_PJ", np.zeros(self.n)))
            targets = {k: v for k, v in new_gains.items() if k not in old_gains or not np.array_equal(v, old_gains[k])}
            if "K_PJ" in targets or trig_changed:
                targets["K_PJ"] = self.trigger.targets()
            if targets:
                try:
                    self._apply_gain_targets(targets)
                except (ValueError, KeyError) as e:  # the controller's own gain rules
                    return str(e)
            if any(k.startswith("umvic.p_d") for k in changes) and self.state == RUN:
                self.controller = self._swap_controller(ctrl)
            return None

    def _swap_controller(self, ctrl):
        """Options that the running law cannot change in place: restart it at the last valid
        state (gains ramp in again)."""
        if self.last_valid is not None and self.t_prev is not None:
            ctrl.reset(self.t_prev, self.last_valid)
        return ctrl

    # ------------------------------------------------------------------ diagnostics
    def diagnostics(self) -> dict[str, dict[str, str]]:
        with self.lock:
            def pct(d, p):
                return f"{np.percentile(np.asarray(d), p) * 1e3:.4f}" if len(d) else "nan"

            loop = {
                "mode": self.cfg["loop.mode"], "state": self.state, "steps": str(self.steps),
                "missed_deadlines": str(self.missed),
                "cycles": str(self.cycles),
                "missed_pct": f"{100.0 * self.missed / max(self.cycles + self.missed, 1):.3f}",
                "period_ms_p50": pct(self.stats["period"], 50), "period_ms_p99": pct(self.stats["period"], 99),
                "compute_ms_p50": pct(self.stats["compute"], 50), "compute_ms_p99": pct(self.stats["compute"], 99),
                "state_age_ms_p50": pct(self.stats["state_age"], 50), "state_age_ms_p99": pct(self.stats["state_age"], 99),
                "state_period_ms": f"{self.state_period() * 1e3:.4f}", "stale_timeout_s": f"{self.stale_timeout():.4f}",
                "saturated_steps": str(self.saturations), "rate_limited_steps": str(self.rate_limited),
                "shadow": str(self.cfg["shadow"]), "torque_scale": str(self.cfg["torque_scale"]),
            }
            wr_dt = float(np.median(self.wr_intervals)) * 1e-9 if len(self.wr_intervals) >= 2 else float("nan")
            trig = {
                "active": str(self.trigger.active), "events": str(self.trigger.events),
                "force_norm_N": f"{self.trigger.force_norm:.4f}", "force_threshold_N": str(self.cfg.trigger.force_threshold),
                "window_samples": str(self.cfg.trigger.window),
                "window_s": f"{self.trigger.window_seconds():.6f}",
                "wrench_rate_hz": f"{(1.0 / wr_dt) if wr_dt > 0 else float('nan'):.2f}",
                "rejected_samples": str(self.trigger.rejected),
            }
            inputs = {k: str(v) for k, v in sorted(self.counts.items())}
            inputs["last_error"] = getattr(self, "last_error", "")
            return {"loop": loop, "trigger": trig, "inputs": inputs}


#: the ufunc np.clip calls (np.clip adds ~1.5 us of argument handling per call)
_clip = getattr(getattr(np, "_core", None), "umath", np).clip


def _nan0(x: float) -> float:
    return x if math.isfinite(x) else 0.0


# ================================================================================ rclpy node
def _ros():
    import rclpy
    from rclpy.node import Node

    return rclpy, Node


def ros_parameter(d, value: Any):
    """(value, rcl ParameterDescriptor) to declare one parameter from a loader descriptor
    (``umvic_ros.control.config.ParamDescriptor``) or, for ``d is None``, an unvalidated key."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    from rclpy.parameter import Parameter

    value = from_ros_value(value)
    if d is None:
        desc = ParameterDescriptor(description="(section without a registered schema)", dynamic_typing=True)
        return ros_value(value), desc
    name = d.name
    runtime = is_runtime(name) and not d.read_only
    desc = ParameterDescriptor(description=d.description, read_only=not runtime)
    big = sys.float_info.max
    if d.choices:
        desc.additional_constraints = f"one of {list(d.choices)}"
    finite = not (isinstance(value, float) and not math.isfinite(value))  # e.g. an inf default
    if d.ros_type == "double" and finite and (d.lo is not None or d.hi is not None):
        desc.floating_point_range = [FloatingPointRange(
            from_value=float(d.lo) if d.lo is not None else -big, to_value=float(d.hi) if d.hi is not None else big,
            step=0.0)]
    elif d.ros_type == "integer" and (d.lo is not None or d.hi is not None):
        desc.integer_range = [IntegerRange(from_value=int(d.lo) if d.lo is not None else -(2 ** 62),
                                           to_value=int(d.hi) if d.hi is not None else 2 ** 62, step=1)]
    elif d.ros_type.endswith("_array") and (d.lo is not None or d.hi is not None):
        desc.additional_constraints = (desc.additional_constraints + " " if desc.additional_constraints else "") + \
            f"each element in {d.range_text}"
    types = {"double": Parameter.Type.DOUBLE, "integer": Parameter.Type.INTEGER, "bool": Parameter.Type.BOOL,
             "string": Parameter.Type.STRING, "double_array": Parameter.Type.DOUBLE_ARRAY,
             "string_array": Parameter.Type.STRING_ARRAY}
    if value is None or (isinstance(value, list) and not value):
        return types[d.ros_type], desc  # declared without a value (e.g. an empty per-joint list)
    if d.ros_type == "double" and isinstance(value, (int, float)) and not isinstance(value, bool):
        value = float(value)
    elif d.ros_type == "double_array":
        value = [float(x) for x in value]
    elif d.ros_type == "integer" and isinstance(value, float) and value.is_integer():
        value = int(value)
    elif d.ros_type == "string_array":
        value = [str(x) for x in value]
    return value, desc


def ros_value(v: Any):
    """YAML value -> a value rclpy can declare (lists of ints become lists of floats)."""
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, tuple):
        v = list(v)
    if isinstance(v, list) and v and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        return [float(x) for x in v]
    return v


def from_ros_value(v: Any):
    if hasattr(v, "tolist"):
        v = v.tolist()
    if isinstance(v, (tuple, list)):
        return list(v)
    return v


def make_node(args=None):
    """Construct the controller node (rclpy must be initialised)."""
    rclpy, Node = _ros()
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.parameter import Parameter
    from std_srvs.srv import Trigger

    from umvic_ros.model import ArmModel

    class ControllerNode(Node):
        def __init__(self):
            super().__init__(NODE_NAME, automatically_declare_parameters_from_overrides=False)
            overrides = {n: from_ros_value(p.value) for n, p in self._parameter_overrides.items()}
            use_sim_time = bool(overrides.pop("use_sim_time", False))
            base = flatten(default_params())
            base.update(overrides)
            params = nest(base)
            self.model = ArmModel()
            try:
                self.loop = ControlLoop(self.model, params, use_sim_time=use_sim_time)
            except (ValueError, KeyError, TypeError) as e:
                raise SystemExit(f"{NODE_NAME}: invalid parameters, not starting: {e}") from None
            # declare every known parameter with its descriptor; values as given, else defaults
            from umvic_ros.control.config import parameter_descriptors

            given = flatten(self.loop.params)
            descs = {d.name: d for d in parameter_descriptors(self.model)}
            for name in sorted(set(descs) | set(given)):
                value = given.get(name, descs[name].default if name in descs else None)
                v, desc = ros_parameter(descs.get(name), value)
                self._parameter_overrides.pop(name, None)
                self.declare_parameter(name, v, desc)
            self.add_on_set_parameters_callback(self._on_set_parameters)
            self._build_io()

        # -------------------------------------------------------------- io
        def _build_io(self):
            lp = self.loop
            mode = lp.cfg["loop.qos"]
            if mode == "auto":
                mode = T.LOCKSTEP if lp.cfg["loop.mode"] == "state_triggered" else T.REALTIME
            self.io_mode = mode
            pub = lambda spec: self.create_publisher(T.msg_class(spec), spec.name, T.qos_profile(spec, mode))
            self.pub_cmd = pub(T.TORQUE_COMMAND)
            self.pub_cmd_stamped = pub(T.TORQUE_COMMAND_STAMPED)
            self.pub_sig = {s.name[2:]: pub(s) for s in T.CONTROLLER_SIGNALS}
            self.pub_diag = self.create_publisher(T.msg_class(T.DIAGNOSTICS), T.DIAGNOSTICS.name,
                                                  T.qos_profile(T.DIAGNOSTICS, mode))
            self.JointState = T.msg_class(T.JOINT_STATE)
            self.F64 = T.msg_class(T.FLOAT64_ARRAY)
            self._zeros = np.zeros(len(lp.cfg.joints))
            self._msg_cmd = self.F64()
            self._msg_stamped = fill_joint_state(self.JointState(), lp.cfg.joints)
            self._sig_msgs: dict = {}
            self._gain_names: dict = {}
            sub = lambda spec, cb: self.create_subscription(T.msg_class(spec), spec.name, cb,  # noqa: E731
                                                            T.qos_profile(spec, mode, control=True))
            mono = time.monotonic_ns
            if lp.cfg["loop.raw_inputs"]:  # CDR bytes, read by RawReader (params.py)
                rd = self.raw_reader = RawReader()
                rsub = lambda spec, cb: self.create_subscription(  # noqa: E731
                    T.msg_class(spec), spec.name, cb, T.qos_profile(spec, mode, control=True), raw=True)
                self.sub_js = rsub(T.JOINT_STATES, lambda b: self._publish(lp.on_joint_state(rd.joint_state(b), mono())))
                self.sub_ms = rsub(T.MOTOR_STATES, lambda b: self._publish(lp.on_motor_state(rd.joint_state(b), mono())))
                self.sub_wr = rsub(T.WRENCH, lambda b: self._publish(lp.on_wrench(rd.wrench_stamped(b), mono())))
            else:
                self.raw_reader = None
                self.sub_js = sub(T.JOINT_STATES, lambda m: self._publish(lp.on_joint_state(m, mono())))
                self.sub_ms = sub(T.MOTOR_STATES, lambda m: self._publish(lp.on_motor_state(m, mono())))
                self.sub_wr = sub(T.WRENCH, lambda m: self._publish(lp.on_wrench(m, mono())))
            self.sub_ref = sub(T.REFERENCE, lambda m: lp.on_reference(m, time.monotonic_ns()))
            for srv, fn in (("~/hold", lp.hold), ("~/resume", lp.resume), ("~/reset_trigger", lp.reset_trigger),
                            ("~/tare_wrench", lp.tare_wrench)):
                self.create_service(Trigger, srv, self._service(fn))
            self.create_timer(1.0 / lp.cfg["loop.diagnostics_rate"], self._publish_diagnostics)
            self._stop = threading.Event()
            self.loop_thread = None
            if lp.cfg["loop.mode"] == "state_triggered":
                self.create_timer(WATCHDOG_PERIOD, self._watchdog)
            else:
                self.loop_thread = threading.Thread(target=self._timer_loop, name="umvic_loop", daemon=True)
            self.rt_status = "not requested"

        def start(self):
            if self.loop_thread is not None:
                self.loop_thread.start()

        def stop(self):
            self._stop.set()
            if self.loop_thread is not None:
                self.loop_thread.join(timeout=2.0)

        def _service(self, fn):
            def cb(req, resp):
                resp.message = fn()
                resp.success = not resp.message.startswith("no valid")
                return resp
            return cb

        def _watchdog(self):
            self._publish(self.loop.watchdog(self.get_clock().now().nanoseconds, time.monotonic_ns()))

        def _timer_loop(self):
            lp = self.loop
            self.rt_status = _set_realtime(lp.cfg["loop.fifo_priority"], lp.cfg["loop.cpu"])
            period = int(round(1e9 / lp.cfg["loop.rate_hz"]))
            deadline = time.monotonic_ns() + period
            clock = self.get_clock()
            while not self._stop.is_set() and self.context.ok():
                now = time.monotonic_ns()
                if now < deadline:
                    rem = deadline - now
                    if rem > 150_000:
                        time.sleep((rem - 100_000) * 1e-9)
                    while time.monotonic_ns() < deadline:
                        pass
                lp.cycles += 1
                try:
                    out = lp.timer_step(clock.now().nanoseconds, time.monotonic_ns())
                    self._publish(out)
                except Exception as e:  # never let the loop thread die silently
                    if not self.context.ok():  # shutting down
                        break
                    lp.count("loop.exceptions")
                    lp.last_error = f"loop: {type(e).__name__}: {e}"
                    self.get_logger().error(lp.last_error, throttle_duration_sec=1.0)
                deadline += period
                late = time.monotonic_ns() - deadline
                if late > 0:  # this step ended after the next deadline: missed
                    missed = late // period + 1
                    lp.missed += int(missed)
                    deadline += missed * period

        # -------------------------------------------------------------- publishing
        def _publish(self, out: Output | None):
            """Publish one step's output. The messages are built once, with their names, and
            refilled (rclpy copies a message when it is published): no per-step objects but
            the value arrays."""
            if out is None:
                return
            if out.publish:
                if out.stamped:  # first: the simulator steps on this one
                    js = self._msg_stamped
                    set_stamp_ns(js.header.stamp, out.stamp_ns)
                    idx = self.loop.cfg.cmd_from_model
                    set_joint_arrays(js, self._zeros if out.q is None else out.q[idx],
                                     self._zeros if out.dq is None else out.dq[idx], out.tau)
                    self.pub_cmd_stamped.publish(js)
                m = self._msg_cmd
                m.data = f64_array(out.tau)
                self.pub_cmd.publish(m)
                self.loop.prepare_next(out.stamp_ns)  # the next state's reference part, while the sim steps
            if out.signals:
                self._publish_signals(out)

        def _signal_msg(self, key: str, names):
            """The message of signal ``key`` (built once per name list)."""
            m = self._sig_msgs.get(key)
            if m is None or m[0] != names:
                m = self._sig_msgs[key] = (names, fill_joint_state(self.JointState(), names))
            return m[1]

        def _publish_signals(self, out: Output):
            s = out.signals
            idx = self.loop.cfg.cmd_from_model
            names = self.loop.cfg.joints
            st = out.stamp_ns

            def send(key, names, p, v, e):
                m = self._signal_msg(key, names)
                set_stamp_ns(m.header.stamp, st)
                set_joint_arrays(m, p, v, e)
                self.pub_sig[key].publish(m)

            for key in ("q_d", "theta_d", "tau_pss", "tau"):
                if key in s:
                    p, v, e = s[key]
                    send(key, names, p[idx], v[idx], e[idx])
            if "gains" in s:
                gn = self._gain_names.get(names)
                if gn is None:
                    gn = self._gain_names[names] = [f"{j}/{g}" for g in T.GAIN_NAMES for j in names]
                vals = [np.concatenate([x[i][idx] for x in s["gains"]]) for i in range(3)]
                send("gains", gn, *vals)
            for key, labels in (("energy", T.ENERGY_NAMES), ("contact", T.CONTACT_NAMES), ("timing", T.TIMING_NAMES)):
                if key in s:
                    z = np.zeros(len(labels))
                    send(key, list(labels), s[key], z, z)

        def _publish_diagnostics(self):
            d = self.loop.diagnostics()
            d["loop"]["realtime_thread"] = self.rt_status
            if self.raw_reader is not None:
                d["inputs"]["raw_fallbacks"] = str(self.raw_reader.fallbacks)
            arr = DiagnosticArray()
            arr.header.stamp = self.get_clock().now().to_msg()
            for part, kv in d.items():
                st = DiagnosticStatus()
                st.name = f"{self.get_name()}: {part}"
                st.hardware_id = "umvic_ros"
                bad = part == "loop" and kv.get("state") in (HOLD, TERMINAL)
                st.level = DiagnosticStatus.WARN if bad else DiagnosticStatus.OK
                st.message = kv.get("state", "") if part == "loop" else ""
                st.values = [KeyValue(key=k, value=str(v)) for k, v in kv.items()]
                arr.status.append(st)
            self.pub_diag.publish(arr)

        # -------------------------------------------------------------- parameters
        def _on_set_parameters(self, params):
            changes = {p.name: from_ros_value(p.value) for p in params}
            reason = self.loop.try_update(changes)
            if reason is not None:
                self.get_logger().warn(f"parameter update refused: {reason}")
                return SetParametersResult(successful=False, reason=reason)
            return SetParametersResult(successful=True)

    return ControllerNode()


def _set_realtime(priority: int, cpu: int) -> str:
    """SCHED_FIFO / affinity for the calling thread, where permitted. Returns what happened."""
    done = []
    if cpu >= 0:
        try:
            os.sched_setaffinity(0, {cpu})
            done.append(f"cpu {cpu}")
        except OSError as e:
            done.append(f"affinity refused ({e.strerror})")
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            done.append(f"SCHED_FIFO {priority}")
        except (OSError, AttributeError) as e:
            done.append(f"SCHED_FIFO refused ({getattr(e, 'strerror', e)})")
    return ", ".join(done) or "not requested"


def _executor():
    try:
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    except ImportError:  # older rclpy
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor()


def main(args=None):
    from umvic_ros.nodes import profiling
    from umvic_ros.nodes.profiling import freeze_heap

    rclpy, _ = _ros()
    rclpy.init(args=args)
    profiling.start()
    node = None
    try:
        node = make_node()
        # EventsExecutor in both modes: measured 2-3x the lockstep rate of SingleThreadedExecutor
        executor = _executor()
        executor.add_node(node)
        freeze_heap()
        lc = node.loop.cfg
        if lc["loop.mode"] == "state_triggered" and (lc["loop.fifo_priority"] > 0 or lc["loop.cpu"] >= 0):
            # the steps run in the executor's callbacks: this thread gets the loop's set-up
            node.rt_status = "executor: " + _set_realtime(lc["loop.fifo_priority"], lc["loop.cpu"])
            print(f"{NODE_NAME}: realtime {node.rt_status}", file=sys.stderr, flush=True)
        node.start()
        # spin_once in a loop: EventsExecutor.spin() of the Jazzy wheels runs no callbacks here
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    except Exception as e:  # rclpy.executors.ExternalShutdownException on SIGINT/SIGTERM
        if type(e).__name__ != "ExternalShutdownException":
            raise
    except SystemExit as e:
        if node is None:
            print(e, file=sys.stderr)
            rclpy.try_shutdown()
            return 2
        raise
    finally:
        if node is not None:
            node.stop()
            try:  # the loop's own statistics, once at exit (umvic_bench loop reads them)
                import json

                print(f"{NODE_NAME}: loop {json.dumps(node.loop.diagnostics()['loop'], sort_keys=True)}",
                      file=sys.stderr, flush=True)
            except Exception:  # noqa: BLE001 - a report at exit must not mask the exit
                pass
            node.destroy_node()
        profiling.stop()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
