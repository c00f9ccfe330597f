"""The ROS-free control loop: samples in, one command out, the safe behaviour around the law.

    loop = ControlLoop(model, cfg, use_sim_time=True)      # cfg: umvic_ros.params.Config
    out = loop.on_motor_state(sample, recv_ns)             # state-triggered: an Output when a
    out = loop.on_wrench(sample, recv_ns)                  # step ran (joint_states completes the
    out = loop.on_joint_state(sample, recv_ns)             # set under loop.sync: exact)
    loop.prepare_next(out.stamp_ns)                        # after publishing: sensing, signals, next reference
    out = loop.watchdog(ros_ns, wall_ns)                   # state-triggered: stale state
    out = loop.timer_step(ros_ns, wall_ns)                 # timer mode

Time. ``t = (stamp - epoch)`` s, with ``epoch`` the whole second of the first state stamp (a
simulation starting at 0 uses t = stamp). State-triggered: one step per joint_states sample at
its stamp; ``loop.sync: exact`` waits for joint_states, motor_states (if used) and the wrench
(if ``loop.require_wrench``) with the same stamp. Timer: the latest state at the node clock's
time. Stale: older than ``loop.stale_timeout`` s (0: ``stale_periods`` x the measured state
period, at least ``stale_min``), on the ROS clock against the stamp with ``use_sim_time``, by
wall-clock receive age otherwise.

Safe behaviour (``runtime/safety.py``). Invalid or stale state -> HOLD g(q_last) for at most
``safety.hold_time``, then TERMINAL; recovery after ``safety.recovery_samples`` consecutive valid
samples restarts the law from the measured pose (gains ramp in). A non-finite law output is
invalid state. Every valid state also goes to the contact trigger's force source
(``runtime/contact.py``: the momentum observer with ``trigger.wrench_source: observer``, else
the wrench samples); a change of the contact state hands the trigger's gain targets (the
contact set) to the controller. That sensing, and the packing of the step's signals, run after
the command is out (``prepare_next``; else when ``Output.signals`` is read or the next step
begins): the contact decision taken on the state at step k shapes the gains from step k + 1
(docs/decisions/sensing-after-command.md). The first valid state starts the law there, with the parameter trajectory from
that pose; the rate limit starts from the measured spring torque. ``torque_scale`` multiplies
the command; ``shadow`` publishes nothing but the signals. The command after scale, clamp and
rate limit goes back to the law (``Controller.applied``: UMVIC's energy tank charges what was
sent, not what it asked for); not in shadow mode, where nothing is sent.

Torques of an ``Output`` are in command (``joints``) order; everything inside is model order.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from umvic_ros.control.factory import make_controller
from umvic_ros.control.interface import MeasuredState
from umvic_ros.control.task import with_task
from umvic_ros.control.trajectory import make_trajectory
from umvic_ros.control.trigger import ContactTrigger
from umvic_ros.params import load_config
from umvic_ros.params.loader import Config, ConfigError
from umvic_ros.params.sections import torque_limit
from umvic_ros.runtime import topics as T
from umvic_ros.runtime.contact import ContactSensing
from umvic_ros.runtime.inputs import Bounds, InputError, InputSync, JointMatcher, SpringTorqueMotorEstimate, guard_state
from umvic_ros.runtime.reference import (REFERENCE_JUMP_DQ, REFERENCE_JUMP_Q, HoldTrajectory, JointTrajectoryReference,
                                         LastSample, ReferenceSample)
from umvic_ros.runtime.safety import HOLD, MODE_CODE, RUN, START, TERMINAL, SafetyStates, TorqueLimiter
from umvic_ros.runtime.telemetry import SignalPacker, Telemetry, diagnostics
from umvic_ros.runtime.update import apply_update

#: s, period of the state-triggered mode's staleness watchdog (the node's timer)
WATCHDOG_PERIOD = 0.005


@dataclass
class Output:
    """One step's result: ``tau`` in command (``joints``) order; ``publish`` False: send nothing;
    q, q' of the state used (model order, None without one); ``signals`` (None: none this step;
    packed off the command's path, on first reading at the latest); ``stamped`` False for
    watchdog outputs (no state to stamp them with)."""

    stamp_ns: int
    tau: np.ndarray
    publish: bool
    q: np.ndarray | None
    dq: np.ndarray | None
    packed_signals: dict | None
    stamped: bool = True
    settle: Callable[[], None] | None = field(default=None, repr=False, compare=False)

    @property
    def signals(self) -> dict | None:
        """The step's signals ({signal: value}: ``telemetry.Signals`` of a RUN step) or None."""
        if self.settle is not None:
            self.settle()  # the loop's work after the command: sensing, then these signals
        return self.packed_signals


@dataclass
class _AfterCommand:
    """One step's work left for after its command (``ControlLoop._settle``): the wrench samples
    queued before its state, the command sent (None: nothing goes back to the law), the valid
    state for the observer (t, MeasuredState, tau_s), the signals' arguments (None: no signals
    this step), and the step's Output."""

    n_wrenches: int
    applied: np.ndarray | None = None
    sensed: tuple | None = None
    sig_args: tuple | None = None
    out: Output | None = None


class ControlLoop:
    """The node's logic without rclpy (module docstring). Thread-safe: every entry point takes
    ``lock``."""

    def __init__(self, model, cfg: Config, use_sim_time: bool = False):
        """Args: model: ``ArmModel``; cfg: the loaded parameters; use_sim_time: staleness on the
        ROS clock. Raises ValueError when the controller or the trigger cannot be built."""
        self.model = model
        self.use_sim_time = use_sim_time
        self.n = model.n
        self.lock = threading.RLock()
        self.counts: dict[str, int] = {}
        self.K = np.asarray(model.sea.K, dtype=float)
        self.tau_max = np.asarray(model.sea.tau_max, dtype=float)
        self.inputs = InputSync(JointMatcher(tuple(model.joint_names)), self.count)
        self.safety = SafetyStates(self.count)
        self.telemetry = Telemetry()
        self._configure(cfg)
        self.controller = make_controller(cfg.controller, model, cfg)
        self.trigger = ContactTrigger(cfg.trigger, model.joint_names, self._nominal_gains())
        self.sensing = ContactSensing(model, cfg)
        self.spring_est = SpringTorqueMotorEstimate(self.K, cfg.loop.spring_filter_hz)
        self.limiter = TorqueLimiter(self._lim, cfg.safety.torque_rate_max, 1.0 / cfg.loop.rate_hz)
        self.epoch_ns: int | None = None
        self.traj = None
        self.hold_ref = None  # ~/hold
        self.ext_traj = None  # from the reference topic
        self.t_prev: float | None = None
        self.q_last: np.ndarray | None = None
        self.last_valid: MeasuredState | None = None
        self.valid_run = 0
        self.wrench_offset = np.zeros(6)
        self.steps = 0
        self.last_error = ""
        self._decim = 0
        self._last_watchdog_wall: int | None = None
        self._samples = LastSample()  # prepare_next's sample, reused by the step at that t
        self._packer = SignalPacker(self.n)
        self._due: _AfterCommand | None = None  # the last step's work after its command (_settle)

    @classmethod
    def from_params(cls, model, params: Mapping, use_sim_time: bool = False) -> "ControlLoop":
        """Load ``params`` (a whole ``ros__parameters`` mapping) and build the loop; raises ConfigError."""
        return cls(model, load_config(params, model), use_sim_time=use_sim_time)

    def _configure(self, cfg: Config) -> None:
        """Per-config constants of the guards, limits and sync."""
        self.cfg = cfg
        lp, sf = cfg.loop, cfg.safety
        self.joints = tuple(cfg.joints)
        mj = tuple(self.model.joint_names)
        self.cmd_from_model = np.array([mj.index(j) for j in self.joints], dtype=np.intp)
        self._cmd_identity = self.joints == mj
        m = sf.position_margin
        self._bounds = Bounds(self.model.q_min - m, self.model.q_max + m,
                              sf.velocity_factor * np.asarray(self.model.dq_max),
                              sf.deflection_factor * self.tau_max / self.K)
        self._lim = torque_limit(cfg)
        self._use_ms = cfg.motor_state_source == "motor_states"
        self._exact = lp.sync == "exact"
        self._state_triggered = lp.mode == "state_triggered"
        qos = lp.qos if lp.qos != "auto" else (T.LOCKSTEP if self._state_triggered else T.REALTIME)
        self.qos_mode = qos
        self._decimation = lp.signal_decimation if lp.signal_decimation > 0 else (1 if qos == T.LOCKSTEP else 10)
        # what every state reads, looked up once per configuration (Config's attributes are a lookup)
        self._require_wrench, self._wrench_max = lp.require_wrench, sf.wrench_max
        self._scale, self._shadow, self._recovery_samples = cfg.torque_scale, cfg.shadow, sf.recovery_samples
        self._factors = (sf.velocity_factor, sf.deflection_factor)
        self._period_ns = int(round(1e9 / lp.rate_hz))
        if hasattr(self, "limiter"):
            self.limiter.set_limits(self._lim, sf.torque_rate_max)

    # ------------------------------------------------------------------ counters and time
    def count(self, kind: str, n: int = 1) -> None:
        """Add ``n`` to the diagnostics counter ``kind``."""
        self.counts[kind] = self.counts.get(kind, 0) + n

    @property
    def state(self) -> str:
        """The safety state (START, RUN, HOLD, TERMINAL)."""
        return self.safety.state

    def _nominal_gains(self) -> dict[str, np.ndarray]:
        """The nominal gain targets {name: (n,)} of the parameters (zeros without a gains section)."""
        g = self.cfg.gains
        if g is None:
            return {k: np.zeros(self.n) for k in self.cfg.trigger.contact}
        return g.targets.as_dict()

    def t_of(self, stamp_ns: int) -> float:
        """Loop time (s) of a stamp (ns); the first call fixes the epoch."""
        if self.epoch_ns is None:
            self.epoch_ns = (stamp_ns // 1_000_000_000) * 1_000_000_000
        return (stamp_ns - self.epoch_ns) * 1e-9

    def stale_timeout(self) -> float:
        """The stale timeout in force (s): ``loop.stale_timeout``, or when 0 ``stale_periods`` x
        the measured state period (nominal 1 / rate_hz before 5 samples), at least ``stale_min``."""
        lp = self.cfg.loop
        if lp.stale_timeout > 0:
            return lp.stale_timeout
        p = self.inputs.state_period()
        if not math.isfinite(p):
            p = 1.0 / lp.rate_hz
        return max(lp.stale_periods * p, lp.stale_min)

    def signal_decimation(self) -> int:
        """Publish the signals every k-th step (``loop.signal_decimation``; 0: by QoS)."""
        return self._decimation

    # ------------------------------------------------------------------ inputs
    def on_joint_state(self, sample, recv_ns: int) -> Output | None:
        """A joint_states sample (``inputs.JointSample``); an Output when a step ran."""
        with self.lock:
            if not self.inputs.joint_state(sample, recv_ns):
                return None
            return self._try_state_step()

    def on_motor_state(self, sample, recv_ns: int) -> Output | None:
        """A motor_states sample (ignored with ``motor_state_source: spring_torque``); an Output
        when it completes a state-triggered step."""
        with self.lock:
            if not self._use_ms or not self.inputs.motor_state(sample, recv_ns):
                return None
            return self._try_state_step()

    def on_wrench(self, sample, recv_ns: int) -> Output | None:
        """A wrench sample (``inputs.WrenchSample``, received at ``recv_ns``); queued for the
        trigger; an Output when it completes a state-triggered step."""
        with self.lock:
            if not self.inputs.wrench(sample, self._wrench_max):
                return None
            return self._try_state_step()

    def on_reference(self, sample: ReferenceSample, recv_ns: int) -> None:
        """A trajectory replaces the reference from the next step (validated first, see
        ``JointTrajectoryReference``, and refused if it would make q_d or q_d' jump by more than
        ``REFERENCE_JUMP_Q`` / ``REFERENCE_JUMP_DQ``). Refusals are counted (``reference.<kind>``)
        and kept in ``last_error``; outside RUN the sample is ignored (counted)."""
        with self.lock:
            if self.state != RUN or self.t_prev is None:
                self.count("reference.not_running")
                return
            t = self.t_prev
            t0 = t if sample.stamp_ns == 0 else self.t_of(sample.stamp_ns)
            current = self._samples.take(self.ext_traj or self.traj, t)
            m = self.model
            try:
                new = JointTrajectoryReference(sample, self.inputs.matcher, t0, current, m.q_min, m.q_max, m.dq_max)
                r = self._samples.take(new, t)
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

    def _try_state_step(self) -> Output | None:
        inp = self.inputs
        if not self._state_triggered or not inp.ready(self._exact, self._use_ms, self._require_wrench):
            return None
        inp.js_consumed = True
        t0 = time.perf_counter()
        js = inp.js
        out = self._step(js["stamp"])
        self.telemetry.step(t0, js["recv"], js["stamp"], time.monotonic_ns(), None)
        return out

    def _assemble(self, t: float) -> tuple[MeasuredState | None, str | None]:
        inp = self.inputs
        js = inp.js
        if js is None:
            return None, "no joint_states yet"
        if js["error"]:
            return None, js["error"]
        q, dq, tau_s = js["q"], js["dq"], js["tau_s"]
        if self._use_ms:
            ms = inp.ms
            if ms is None:
                return None, "no motor_states yet"
            if ms["error"]:
                return None, ms["error"]
            th, dth = ms["theta"], ms["dtheta"]
        else:
            th, dth = self.spring_est.update(self.t_of(js["stamp"]), q, dq, tau_s)
        err = guard_state(q, dq, th, self._bounds, self.model.joint_names, self.count, self._factors)
        if err is not None:
            return None, err
        wrench = None
        if inp.wr is not None and inp.wr["w"] is not None:
            wrench = inp.wr["w"] - self.wrench_offset
        return MeasuredState(q, dq, th, dth, wrench), None

    # ------------------------------------------------------------------ the step
    def _consume_wrench(self, n: int | None = None) -> None:
        """The first ``n`` queued wrench samples (None: all) to the trigger."""
        if self.sensing.from_topic(self.trigger, self.inputs.take_wrenches(n), self.t_of):
            self._apply_gain_targets(self.trigger.targets())

    def _apply_gain_targets(self, targets: dict) -> None:
        if targets and self.state == RUN and self.t_prev is not None:
            self.controller.set_gain_targets(targets, self.t_prev)

    def _reference(self):
        return self.hold_ref or self.ext_traj or self.traj

    def _step(self, stamp_ns: int, t: float | None = None) -> Output:
        """One step for the state with ``stamp_ns`` (t: its time); sensing, signals: ``_settle``."""
        self._settle()  # the previous step's, if nothing did it after its command
        due = _AfterCommand(len(self.inputs.wr_queue))  # the wrenches in before this state
        due.out = out = self._compute(stamp_ns, t, due)
        self._due = due
        if due.sig_args is not None:
            out.settle = self._settle
        return out

    def _settle(self) -> None:
        """The last step's work after its command: the command sent back to the law (``applied``),
        its wrench samples and (valid state) its observer update to the trigger (a change of contact
        hands its targets to the controller, applied from the next step), then its signals."""
        with self.lock:
            due = self._due
            if due is None:
                return
            self._due = None
            if due.applied is not None:
                self.controller.applied(due.applied)
            self._consume_wrench(due.n_wrenches)
            if due.sensed is not None and self.sensing.from_state(self.trigger, *due.sensed):
                self._apply_gain_targets(self.trigger.targets())
            due.out.settle = None
            if due.sig_args is not None:
                due.out.packed_signals = self._packer.pack(*due.sig_args, self.trigger, self._timing_vector(),
                                                           self._scale, self._lim)

    def _compute(self, stamp_ns: int, t: float | None, due: "_AfterCommand") -> Output:
        """The state-to-torque part of ``_step``; what ``_settle`` does after it goes into ``due``."""
        if t is None:
            t = self.t_of(stamp_ns)
        state, err = self._assemble(t)
        dt = 0.0 if self.t_prev is None else min(max(t - self.t_prev, 0.0), 0.1)
        self.steps += 1
        if err is not None:
            self.count("state.invalid")
            self.last_error = err
            return self._unsafe(stamp_ns, t, dt, err)
        self.valid_run += 1
        self.q_last = state.q
        self.last_valid = state
        due.sensed = (t, state, self.inputs.js["tau_s"])
        lim = self.limiter
        if lim.tau_prev is None:  # bring-up: the rate limit starts from the measured torque
            js = self.inputs.js
            lim.tau_prev = np.clip(js["tau_s"], -self.tau_max, self.tau_max) if js else np.zeros(self.n)
        recover = self.state in (HOLD, TERMINAL) and self.valid_run >= self._recovery_samples
        if self.state == START or recover:
            try:
                self._restart(t, state)
            except (ValueError, KeyError) as e:  # e.g. TrajectoryError: the reference from this pose is refused
                self.count("trajectory.refused")
                self.last_error = f"restart refused: {e}"
                self.valid_run = 0  # retried after recovery_samples valid samples
                if self.state == START:
                    self.safety.state = TERMINAL
                return self._unsafe(stamp_ns, t, dt, self.last_error)
        if self.state != RUN:
            return self._unsafe(stamp_ns, t, dt, None)
        if self.hold_ref is None and hasattr(self.traj, "observe"):  # control/task.py: switch on measured q
            try:
                self.traj.observe(t, state.q)
            except ValueError as e:  # TrajectoryError: trajectory 2 from here is refused; keep trajectory 1
                self.count("task.refused")
                self.last_error = f"task: second trajectory refused, trajectory 1 goes on: {e}"
                self.traj = self.traj.first
        ref = self._samples.at(self._reference(), t)
        try:
            out = self.controller.step(t, state, ref)
            tau_law = np.array(out.tau, dtype=float)
        except (ValueError, FloatingPointError) as e:  # the law refuses (e.g. non-finite torque)
            self.last_error = f"law: {e}"
            tau_law = np.full(self.n, np.nan)
        # a finite sum proves every entry finite; otherwise the element-wise check decides
        if not math.isfinite(sum(tau_law.tolist())) and not np.isfinite(tau_law).all():
            self.count("law.nonfinite_output")
            self.valid_run = 0
            return self._unsafe(stamp_ns, t, dt, "law output non-finite")
        scale = self._scale
        tau = lim.limit(tau_law * scale if scale != 1.0 else tau_law, dt)  # x 1.0 changes no bit
        if not self._shadow:  # the law's energy tank charges the command actually sent (control/umvic/tank.py)
            due.applied = tau
        self.t_prev = t
        if self._want_signals():
            due.sig_args = (out.record, ref, tau_law, tau, getattr(getattr(self.controller, "gains", None),
                                                                   "targets", None),
                            getattr(getattr(self.controller, "options", None), "p_d", None))
        return Output(stamp_ns, tau.copy() if self._cmd_identity else tau[self.cmd_from_model], not self._shadow,
                      state.q, state.dq, None)

    def prepare_next(self, stamp_ns: int) -> None:
        """Off the state-to-torque path, once the command for the state at ``stamp_ns`` is out:
        that step's sensing and signals (``_settle``), then (state-triggered mode) the law's
        reference-only part (``prepare``: th_d, th_d', th_d'' and tau_MD's reference part) for
        the next expected state, one nominal period (1 / loop.rate_hz) later. The law uses it
        only when that state comes at exactly that time with the same reference (its cache
        compares them): a late, early or dropped state, or a changed reference, costs time,
        never a different torque."""
        with self.lock:
            self._settle()
            prepare = getattr(self.controller, "prepare", None)
            if prepare is None or self.state != RUN or not self._state_triggered:
                return
            t = self.t_of(stamp_ns + self._period_ns)
            try:
                prepare(t, self._samples.take(self._reference(), t))
                self.count("prepare.ahead")
            except (ValueError, FloatingPointError, KeyError) as e:  # the step computes it again
                self.count("prepare.failed")
                self.last_error = f"prepare: {e}"

    def _restart(self, t: float, state: MeasuredState) -> None:
        """Start the law at the measured pose: gains ramp in, trajectory from q."""
        self.controller.reset(t, state)
        cfg = self.cfg
        traj = make_trajectory(cfg.trajectory, self.model, state.q.copy(), t, check="homing")
        self.traj = with_task(cfg.task, self.model, traj)
        self.hold_ref = HoldTrajectory(state.q.copy()) if self.hold_ref is not None else None
        self.ext_traj = None  # a restart starts from the measured pose with the parameter trajectory
        if self.state != START:
            self.count("safety.recoveries")
        self.safety.run(t)
        if self.trigger.active and self.trigger.targets():  # the contact set applies from the start
            self.controller.set_gain_targets(self.trigger.targets(), t)

    def _unsafe(self, stamp_ns: int, t: float, dt: float, err: str | None, wall_ns: int | None = None,
                stamped: bool = True) -> Output:
        """HOLD g(q_last) for at most hold_time, then the terminal action (``runtime/safety.py``)."""
        if err is not None:
            self.valid_run = 0
        js = self.inputs.js
        sf = self.cfg.safety
        state = self.safety.enter_hold(t, wall_ns, (js or {}).get("recv"), sf.hold_time, err or self.last_error)
        if state == HOLD and self.q_last is not None:
            target = np.asarray(self.model.gravity(self.q_last), dtype=float) * self.cfg.torque_scale
        else:  # TERMINAL or START without a valid pose
            target = np.zeros(self.n)
        if self.limiter.tau_prev is None:
            self.limiter.tau_prev = np.zeros(self.n)
        tau = self.limiter.limit(target, dt)  # the rate limit applies on the way to g(q) and to zero
        if dt > 0:
            self.t_prev = t
        # START: no valid state yet, nothing to command (the robot keeps what it does before the
        # controller takes over)
        publish = not self.cfg.shadow and state != START and not (state == TERMINAL and sf.terminal_action == "stop")
        q = js["q"] if (js and js.get("q") is not None) else None
        dq = js["dq"] if (js and js.get("dq") is not None) else None
        sig = {"timing": self._timing_vector()} if self._want_signals() else None
        return Output(stamp_ns, tau[self.cmd_from_model], publish, q, dq, sig, stamped)

    # ------------------------------------------------------------------ timer / watchdog
    def is_stale(self, ros_now_ns: int, wall_now_ns: int) -> bool:
        """Whether the latest joint state is older than the stale timeout."""
        js = self.inputs.js
        if js is None:
            return False  # nothing to be stale yet: START publishes nothing
        to = self.stale_timeout()
        if self.use_sim_time:
            return (ros_now_ns - js["stamp"]) * 1e-9 > to
        return (wall_now_ns - js["recv"]) * 1e-9 > to

    def watchdog(self, ros_now_ns: int, wall_now_ns: int) -> Output | None:
        """State-triggered mode, called every ``WATCHDOG_PERIOD``: on stale state the safe
        behaviour runs on wall time (HOLD, then terminal), published unstamped."""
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
            return self._unsafe(self.inputs.js["stamp"], t, dt, "stale", wall_ns=wall_now_ns, stamped=False)

    def timer_step(self, ros_now_ns: int, wall_now_ns: int) -> Output | None:
        """Timer mode: one step with the latest state at the node clock's time."""
        with self.lock:
            inp = self.inputs
            js = inp.js
            if js is None:
                return None
            t0 = time.perf_counter()
            if self.epoch_ns is None:
                self.t_of(js["stamp"])
            t = (ros_now_ns - self.epoch_ns) * 1e-9
            if self.t_prev is not None and t <= self.t_prev:
                t = self.t_prev + 1.0 / self.cfg.loop.rate_hz  # clock jump back / not moving
            if self.is_stale(ros_now_ns, wall_now_ns):
                if self.state == RUN:
                    self.count("state.stale")
                self.steps += 1
                self._settle()
                self._consume_wrench()
                dt = 0.0 if self.t_prev is None else min(t - self.t_prev, 0.1)
                out = self._unsafe(js["stamp"], t, dt, "stale", wall_ns=wall_now_ns)
            else:
                fresh = not inp.js_consumed
                inp.js_consumed = True
                if not fresh and self.state != RUN:
                    # no new sample: do not count it again towards recovery
                    self.valid_run = max(self.valid_run - 1, 0)
                out = self._step(js["stamp"], t=t)
            self.telemetry.step(t0, js["recv"], js["stamp"], wall_now_ns, ros_now_ns)
            return out

    # ------------------------------------------------------------------ signals
    def _timing_vector(self) -> list[float]:
        return self.telemetry.vector(self.steps, self.mode_code())

    def mode_code(self) -> int:
        """~/timing mode_code: 0 run, 1 hold, 2 terminal (or not started), 3 shadow, 4 held by ~/hold."""
        if self.cfg.shadow:
            return 3
        if self.hold_ref is not None and self.state == RUN:
            return 4
        return MODE_CODE[self.state]

    def _want_signals(self) -> bool:
        self._decim += 1
        if self._decim >= self._decimation:
            self._decim = 0
            return True
        return False

    # ------------------------------------------------------------------ services
    def hold(self) -> str:
        """~/hold: freeze the reference at the measured pose (the law keeps running)."""
        with self.lock:
            if self.last_valid is None:
                return "no valid state yet"
            self.hold_ref = HoldTrajectory(self.last_valid.q.copy())
            return f"holding q = {np.round(self.last_valid.q, 4).tolist()}"

    def resume(self) -> str:
        """~/resume: leave hold; the trajectory restarts from the measured pose, gains ramp in."""
        with self.lock:
            self.hold_ref = None
            if self.last_valid is None or self.t_prev is None:
                return "no valid state yet"
            if self.state == RUN:
                self._restart(self.t_prev, self.last_valid)
            return "trajectory restarted from the measured pose"

    def reset_trigger(self) -> str:
        """~/reset_trigger: leave contact now; the gains ramp back to nominal."""
        with self.lock:
            was = self.trigger.clear()
            self._apply_gain_targets(self.trigger.targets())
            return "contact cleared" if was else "trigger was not active"

    def tare_wrench(self) -> str:
        """~/tare_wrench: the window mean of the wrench force becomes the offset."""
        with self.lock:
            off = self.trigger.tare()
            wr = self.inputs.wr
            if wr is not None and wr["w"] is not None:
                self.wrench_offset = np.r_[off, wr["w"][3:]]
            return f"wrench offset {np.round(self.wrench_offset, 4).tolist()}"

    # ------------------------------------------------------------------ parameters
    def try_update(self, changes: Mapping[str, Any]) -> str | None:
        """Validate a runtime update (flat names, per-joint arrays in ``joints`` order) with the
        loader and apply it (``runtime.update.apply_update``). Returns the reason of a refusal,
        or None when applied."""
        with self.lock:
            return apply_update(self, changes)

    # ------------------------------------------------------------------ diagnostics
    def diagnostics(self) -> dict[str, dict[str, str]]:
        """{"loop", "trigger", "inputs"}: text key-values for /diagnostics (``telemetry.diagnostics``)."""
        with self.lock:
            return diagnostics(self)


__all__ = ["ConfigError", "ControlLoop", "Output", "WATCHDOG_PERIOD"]
