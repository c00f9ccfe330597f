"""``sea_arm_sim``: the MuJoCo series-elastic arm (umvic_ros.sim.SeaArmSim) as a ROS 2 node.

    sea_arm_sim --ros-args -p world:=phri -p mode:=lockstep -p duration:=10.0
    sea_arm_sim --export-mjcf out/arm.xml [--world NAME]      # no ROS: umvic_ros.sim.export

Publishes (names and QoS from ``umvic_ros.runtime.topics``): ``joint_states`` (link q, q';
effort = the measured spring torque K (th - q)), ``motor_states`` (th, th'; effort = the
motor torque applied in the last step), ``wrench`` (WrenchStamped, frame ``base``), ``/clock``
(sim time), ``sim/events`` (JSON of ``SeaArmSim.events()`` whenever it changes, transient-local),
``sim/truth`` (Float64MultiArray, evaluation only, layout ``sim/truth.py``, every
``truth_decimation``-th step), ``/diagnostics`` (1 Hz: steps, steps per wall second, bad and
missing commands, clamp counts). Every message of one step carries the same stamp = sim time.

Modes (parameter ``mode``):

* ``lockstep`` (default; reliable QoS): publish the state at sim time S, wait for the
  ``torque_command_stamped`` whose header.stamp == S (computed from THAT state), step once
  with it (matched by joint name), publish the next state. Deterministic: the same seed, world
  and controller give the same run however fast DDS is. Commands with other stamps are counted
  and ignored. The first state is published once the controller's subscriptions and its
  command publisher are matched (``min_subscribers``: subscriptions needed on each state
  topic of ``start_topics``, default 1 on all three); while it waits, it says every 5 s what
  is missing. A state whose command has not come after ``resend_after`` s of wall time
  (default 1.0; 0: never) is published again, same stamp and content (counted: ``resends``;
  the controller ignores the repeats of what it already has, and publishes again a command it
  wrote before a reader had matched). With ``pace_topic`` (the experiment runner gives it the
  recorder's ``~/progress``), a state more than ``pace_lead`` s of sim time ahead of that
  progress waits for it (``paced``; none before the first progress message). Why:
  docs/decisions/lockstep.md, docs/decisions/recorder.md.
* ``realtime`` (best effort): steps at ``rate_hz`` on absolute wall-clock deadlines with the
  latest ``torque_command`` (Float64MultiArray in the order of the ``joints`` parameter; or a
  stamped command, by name, if that is what arrives), and publishes the state after each step.
  The loop runs in the executor's thread: between steps the executor waits for commands until
  the next deadline (``run_realtime``; docs/decisions/realtime-loop.md). Missed deadlines
  are counted, not caught up: a missed deadline is a slot (1 / rate_hz) in which no step
  started because the previous step ended after that slot's deadline. A stamped command
  older (by stamp) than the one in use is ignored (``old_commands``). ``command_source``:
  ``any`` (default; both command topics), ``stamped`` (only ``torque_command_stamped``: each
  applied torque is then known by the state it came from) or ``array`` (only
  ``torque_command``). Real-time set-up of that thread:
  ``cpu`` (affinity, -1 none) and ``fifo_priority`` (SCHED_FIFO, 0 none), where permitted;
  ``spin_us`` (default 0): end the wait this long before each deadline and busy-wait the rest.
  ``clock_decimation``: publish ``/clock`` every k-th step (1 = every step; a realtime
  controller on wall time does not need it). In realtime the state topics go out first, then
  ``/clock``, events and truth. ``telemetry_file``: at exit, write the loop's per-step records
  (``sim.telemetry.StepTelemetry``: slot deadlines, step start/end, the state each applied torque was
  computed from, state publish and command receive times) to this .npz, for
  ``umvic_bench loop``; recorded into preallocated arrays, nothing per step but index stores.

A command that is non-finite, the wrong size or misses a joint is not applied: the step uses
zero torque and ``bad_commands`` counts it (the simulator refuses non-finite torque).
``duration`` > 0 ends the node after that much sim time (it prints the step rate).
``wall_duration`` > 0 (soak runs) stops STEPPING after that much wall time and prints the same
final lines, but the node stays up until it is signalled, so reliable writers can still repair
every sample for a recorder.

Fault injection (``umvic_ros.sim.faults``, whose docstring gives the YAML format):
parameter ``faults`` (YAML text) or ``faults_file`` (path to a YAML file). Faults change what is
PUBLISHED (dropouts, wrench spikes, noise bursts, NaN in a field) and what the plant GETS
(dropped or delayed commands), never the physics or ``sim/truth``. In lockstep a step whose
state topics were not all published (a dropout) gets no command: the sim does not wait for one
and steps on with the missing-command torque (the last applied command for
``command_timeout`` s, then zero), as it does for a dropped command. The controller's
watchdog may see such a gap on ``/clock`` (which keeps running), so lockstep runs with dropouts
are bounded but not bit-identical run to run. Counts: ``/diagnostics`` keys ``faults.<kind>``
and ``published.<topic>`` (messages actually sent per sim topic); the final lines on stderr
(``sea_arm_sim: N steps, ...`` then ``sea_arm_sim: counts {json}``).
"""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path

import numpy as np
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from umvic_ros.nodes.declare import ros_parameter
from umvic_ros.nodes.msgs import (CdrClock, CdrFloat64Array, CdrJointState, CdrWrenchStamped, RawReader,
                                  fill_float64_array, fill_joint_state, msg_class, qos_profile, set_joint_arrays,
                                  set_stamp_ns, stamp_to_ns, wrench_fill)
from umvic_ros.nodes.spin import run_node, set_realtime, spin_until_shutdown, wants_help
from umvic_ros.params.schema import help_text
from umvic_ros.runtime import topics as T
from umvic_ros.runtime.inputs import InputError, JointMatcher, sec_to_ns
from umvic_ros.sim import SeaArmSim
from umvic_ros.sim.faults import FaultInjector, FaultSpecError
from umvic_ros.sim.lockstep import SimCycle
from umvic_ros.sim.parameters import SIM_PARAMETERS
from umvic_ros.sim.telemetry import StepTelemetry
from umvic_ros.sim.truth import TRUTH_SIZE

NODE_NAME = "sea_arm_sim"
HELP_USAGE = """\
  sea_arm_sim --ros-args -p world:=phri -p mode:=lockstep -p duration:=10.0
  sea_arm_sim --export-mjcf PATH [--world NAME]      (no ROS: a self-contained MJCF)"""


class SimNode(Node):
    """The simulator node (module docstring). Raises SystemExit on invalid parameters."""

    def __init__(self):
        """Declare the parameters, build the simulator, the publishers and subscriptions."""
        super().__init__(NODE_NAME)
        v = {d.name: self.declare_parameter(d.name, *ros_parameter(d, d.default)).value for d in SIM_PARAMETERS}
        self.world, self.seed, self.control_dt = v["world"], v["seed"], v["control_dt"]
        self.mode, self.rate_hz, self.duration = v["mode"], v["rate_hz"], v["duration"]
        q0 = v["q0"]
        overrides = v["world_overrides"]  # YAML text merged into the world file
        self.truth_decimation = v["truth_decimation"]
        self.cmd_joints = v["joints"]
        faults_text, faults_file = v["faults"], v["faults_file"]  # YAML text / file (umvic_ros.sim.faults)
        self.wall_duration = v["wall_duration"]
        # lockstep starts once each state topic has this many subscriptions (a test or a
        # recorder next to the controller gets the first state too)
        self.min_subscribers = max(int(v["min_subscribers"]), 1)
        self.start_topics = tuple(v["start_topics"])
        known = (T.JOINT_STATES.name, T.MOTOR_STATES.name, T.WRENCH.name)
        if not self.start_topics or any(x not in known for x in self.start_topics):
            raise SystemExit(f"{NODE_NAME}: start_topics {list(self.start_topics)} must name some of {list(known)}")
        self.resend_after = float(v["resend_after"])  # s of wall time; 0: never
        self.pace_topic, self.pace_lead = str(v["pace_topic"]), float(v["pace_lead"])
        self.pace_ns: int | None = None  # the recorder's progress (None: none heard yet, no pacing)
        self.paced = False  # a state held back until the recorder's progress lets it go
        # realtime loop set-up and telemetry (module docstring)
        self.cpu, self.fifo_priority = int(v["cpu"]), int(v["fifo_priority"])
        self.spin_us = float(v["spin_us"])
        self.clock_decimation = max(int(v["clock_decimation"]), 1)
        self.command_source, self.telemetry_file = v["command_source"], v["telemetry_file"]
        if self.command_source not in ("any", "stamped", "array"):
            raise SystemExit(f"{NODE_NAME}: command_source {self.command_source!r} is not any, stamped or array")
        if self.mode not in T.MODES:
            raise SystemExit(f"{NODE_NAME}: mode {self.mode!r} is not one of {T.MODES}")
        ov = yaml.safe_load(overrides) if overrides else None
        self.sim = SeaArmSim(world=self.world, seed=self.seed, control_dt=self.control_dt, overrides=ov)
        self.sim.reset(np.asarray(q0, dtype=float) if q0 else None)
        self.names = tuple(self.sim.joint_names)
        if faults_text and faults_file:
            raise SystemExit(f"{NODE_NAME}: give faults (YAML text) or faults_file, not both")
        try:
            fi = FaultInjector(Path(faults_file) if faults_file else faults_text, self.names,
                               self.control_dt, seed=self.seed)
        except FaultSpecError as e:
            raise SystemExit(f"{NODE_NAME}: {e}") from None
        self.faults = fi if fi.enabled else None
        self.cycle = SimCycle(self.sim, self.faults, self.truth_decimation)
        self.matcher = JointMatcher(self.names)
        cj = tuple(self.cmd_joints) if self.cmd_joints else self.names
        if sorted(cj) != sorted(self.names):
            raise SystemExit(f"{NODE_NAME}: joints {list(cj)} must be a permutation of {list(self.names)}")
        self.model_from_cmd = np.array([cj.index(j) for j in self.names], dtype=np.intp)
        self.K = np.asarray(self.sim.model.sea.K, dtype=float)
        mode = self.mode
        pub = lambda s: self.create_publisher(msg_class(s), s.name, qos_profile(s, mode))  # noqa: E731
        self.pub_js, self.pub_ms, self.pub_wr = pub(T.JOINT_STATES), pub(T.MOTOR_STATES), pub(T.WRENCH)
        self.pub_clock, self.pub_ev, self.pub_truth = pub(T.CLOCK), pub(T.SIM_EVENTS), pub(T.SIM_TRUTH)
        self.pub_diag = pub(T.DIAGNOSTICS)
        self.JS, self.WS = msg_class(T.JOINT_STATE), msg_class(T.WRENCH)
        self.Clock, self.String, self.F64 = msg_class(T.CLOCK), msg_class(T.SIM_EVENTS), msg_class(T.SIM_TRUTH)
        self.DiagnosticArray, self.DiagnosticStatus, self.KeyValue = DiagnosticArray, DiagnosticStatus, KeyValue
        self._zeros = np.zeros(len(self.names))
        self._msg_js = fill_joint_state(self.JS(), self.names)
        self._msg_ms = fill_joint_state(self.JS(), self.names)
        self._msg_ws = self.WS()
        self._msg_clock = self.Clock()
        # the state topics in publication order: joint_states last (a controller stepping on it
        # has the rest)
        self._state_out = ((self.pub_ms, self._msg_ms, T.MOTOR_STATES), (self.pub_wr, self._msg_ws, T.WRENCH),
                           (self.pub_js, self._msg_js, T.JOINT_STATES))
        try:  # the per-step publications as CDR bytes refilled in place (nodes/msgs.py), else messages
            self._cdr = (CdrJointState(self.JS, self.names), CdrJointState(self.JS, self.names),
                         CdrWrenchStamped(self.WS), CdrClock(self.Clock),
                         CdrFloat64Array(self.F64, TRUTH_SIZE, label="TRUTH_LAYOUT"))
        except ValueError:
            self._cdr = None
        self._state_sent = tuple(m for _, m, _ in self._state_out)  # what the resend repeats
        self.lock = threading.Lock()
        self.counts = {"unmatched_stamps": 0, "missed_deadlines": 0, "commands": 0}
        self.published = {spec.name: 0 for spec in (T.JOINT_STATES, T.MOTOR_STATES, T.WRENCH, T.CLOCK,
                                                    T.SIM_EVENTS, T.SIM_TRUTH)}
        self.stopped = False  # wall_duration reached: no more steps
        # until the first command: the motor torque of the static equilibrium the sim was reset
        # to (K (th - q) = g(q)), as a robot holds its pose before a controller takes over
        self.tau = np.array(self.sim.sensors().tau_s, dtype=float)
        self.last_error = ""
        self.pending_stamp: int | None = None
        self.pending_since = 0.0  # monotonic s when the pending state was published
        self.counts["resends"] = 0
        self._wait_log = 0.0
        self._wait_lines = 0
        self.done = threading.Event()
        self.wall0 = None
        self.tel = None
        self.tau_idx = -1  # realtime: state index of the stamped command in self.tau
        if mode == T.REALTIME and self.telemetry_file:
            rate = float(self.rate_hz)
            cap = int(self.duration / self.control_dt) + 2 if self.duration > 0 else int(300 * rate)
            if self.wall_duration > 0:
                cap = min(cap, int(self.wall_duration * rate * 1.05) + 2)
            self.tel = StepTelemetry(cap, sec_to_ns(self.control_dt))
        if mode == T.LOCKSTEP or self.command_source != "array":
            rd = RawReader()  # CDR bytes read directly (docs/decisions/raw-inputs.md)
            self.create_subscription(msg_class(T.TORQUE_COMMAND_STAMPED), T.TORQUE_COMMAND_STAMPED.name,
                                     lambda b: self._on_stamped(rd.joint_state(b)),
                                     qos_profile(T.TORQUE_COMMAND_STAMPED, mode, control=True), raw=True)
        if mode == T.REALTIME and self.command_source != "stamped":
            self.create_subscription(msg_class(T.TORQUE_COMMAND), T.TORQUE_COMMAND.name, self._on_command,
                                     qos_profile(T.TORQUE_COMMAND, mode, control=True))
        self.create_timer(1.0, self._diagnostics)
        self.rt_status = "not requested"
        if mode == T.LOCKSTEP and self.pace_topic:
            self.create_subscription(msg_class(T.CLOCK), self.pace_topic, self._on_progress,
                                     qos_profile(T.CLOCK, mode))
        if mode == T.LOCKSTEP:
            self._start_timer = self.create_timer(0.05, self._lockstep_start)
            if self.resend_after > 0:
                self.create_timer(min(0.25, self.resend_after), self._resend)

    # -------------------------------------------------------------- publishing
    def _publish_state(self) -> bool:
        """Publish the state of this step; True when a command for it is awaited (every state
        topic was published), False after a dropout (faults). Order: lockstep /clock, events, the
        state topics, truth (evaluation only: computed while the controller works on the state);
        realtime the state topics first."""
        st = self.cycle.state()
        s, ns, dropped = st.sensors, st.stamp_ns, st.dropped
        if self._cdr is not None:
            cj, cm, cw = self._cdr[:3]
            self._state_sent = (cm.fill(ns, s.theta, s.dtheta, st.tau_applied), cw.fill(ns, s.wrench),
                                cj.fill(ns, s.q, s.dq, s.tau_s))
        else:
            js, ms, ws = self._msg_js, self._msg_ms, self._msg_ws
            for m in (js, ms, ws):
                set_stamp_ns(m.header.stamp, ns)
            set_joint_arrays(js, s.q, s.dq, s.tau_s)
            set_joint_arrays(ms, s.theta, s.dtheta, st.tau_applied)
            wrench_fill(ws, s.wrench)
        realtime = self.mode == T.REALTIME
        if not realtime:  # the controller's ROS time (/clock) before the state it steps on
            self._publish_clock_events(ns, st.events)
        self.pending_stamp = None if dropped else ns  # before publishing: the answer may come at once
        self.pending_since = time.monotonic()
        tel, k = self.tel, self.sim.steps
        for (pub, _, topic), m in zip(self._state_out, self._state_sent):
            if topic.name not in dropped:
                if tel is not None and topic is T.JOINT_STATES and k < tel.capacity:
                    tel.pub[k] = time.monotonic_ns()
                pub.publish(m)
                self.published[topic.name] += 1
        if realtime:
            self._publish_clock_events(ns, st.events)
        self._publish_truth()
        return not dropped

    def _publish_truth(self) -> None:
        if self.cycle.truth_due():
            if self._cdr is not None:
                tv = self._cdr[4]
                self.cycle.truth_into(tv.data)
                tv = tv.bytes()
            else:
                tv = fill_float64_array(self.F64(), self.cycle.truth(), label="TRUTH_LAYOUT")
            self.pub_truth.publish(tv)
            self.published[T.SIM_TRUTH.name] += 1

    def _publish_clock_events(self, ns: int, events: str | None) -> None:
        """/clock (every clock_decimation-th step) and the events (when they changed)."""
        if self.clock_decimation == 1 or self.cycle.steps % self.clock_decimation == 0:
            if self._cdr is not None:
                c = self._cdr[3].fill(ns)
            else:
                c = self._msg_clock
                set_stamp_ns(c.clock, ns)
            self.pub_clock.publish(c)
            self.published[T.CLOCK.name] += 1
        if events is not None:
            m = self.String()
            m.data = events
            self.pub_ev.publish(m)
            self.published[T.SIM_EVENTS.name] += 1

    def _apply(self, tau_model: np.ndarray | None, missing: bool = False):
        """Step with the command of this step (model order); ``missing``: none came."""
        self.cycle.apply(tau_model, missing)

    def _finished(self) -> bool:
        if self.duration > 0 and self.sim.time >= self.duration - 1e-12:
            if not self.done.is_set():
                self.done.set()
            return True
        if self.wall_duration > 0 and self.wall0 is not None \
                and time.monotonic() - self.wall0 >= self.wall_duration:
            if not self.stopped:
                self.stopped = True
                self.wall_end = time.monotonic()
                print(self.final_lines(), file=sys.stderr, flush=True)
            return True
        return False

    def _ahead(self) -> bool:
        """Lockstep with ``pace_topic``: whether the next state is more than ``pace_lead`` ahead of
        the recorder's progress (never before the first progress message)."""
        return self.pace_ns is not None and self.sim.time - self.pace_ns * 1e-9 > self.pace_lead

    def _on_progress(self, msg):
        with self.lock:
            self.pace_ns = stamp_to_ns(msg.clock)
            if self.paced and not self._ahead() and not self.stopped and not self.done.is_set():
                self.paced = False
                self._advance()

    def _advance(self):
        """Lockstep: publish the next state; while a step gets no command (a dropout),
        step on with the missing-command torque. With ``pace_topic``, a state that would run more
        than ``pace_lead`` ahead of the recorder waits for its progress (``paced`` holds)."""
        if self._ahead():
            self.paced = True
            self.counts["paced"] = self.counts.get("paced", 0) + 1
            return
        while not self._publish_state():
            self._apply(None, missing=True)
            if self._finished():
                return

    def _counts(self) -> dict:
        return {"steps": self.cycle.steps, "bad_commands": self.cycle.bad_commands, **self.counts}

    def final_lines(self) -> str:
        """The two final stderr lines (steps and rate; counts as JSON) the runner parses."""
        counts = {**self._counts(), "published": self.published,
                  "faults": dict(self.faults.counts) if self.faults is not None else {}}
        return (f"{NODE_NAME}: {self.cycle.steps} steps, sim time {self.sim.time:.4f} s, "
                f"{self.rate():.1f} steps per wall second ({self.mode})\n"
                f"{NODE_NAME}: counts {json.dumps(counts, sort_keys=True)}")

    # -------------------------------------------------------------- lockstep
    def _lockstep_start(self):
        # wait until the controller is listening to every state topic and publishes commands
        if not self._waiting_for():
            self._start_timer.cancel()
            if self._wait_lines:
                print(f"{NODE_NAME}: lockstep starts", file=sys.stderr, flush=True)
            time.sleep(0.2)  # let the remaining discovery (other topics) settle
            self.wall0 = time.monotonic()
            with self.lock:
                self._advance()
        else:  # say what is missing, every 5 s
            now = time.monotonic()
            if self._wait_log == 0.0:
                self._wait_log = now
            elif now - self._wait_log >= 5.0:
                self._wait_log = now
                self._wait_lines += 1
                print(f"{NODE_NAME}: lockstep waits for {self._waiting_for()}", file=sys.stderr, flush=True)

    def _waiting_for(self) -> str:
        """What the lockstep start still lacks ("" when nothing): ``min_subscribers``
        subscriptions on each state topic of ``start_topics`` and a command publisher."""
        m = self.min_subscribers
        have = {topic.name: pub.get_subscription_count() for pub, _, topic in self._state_out
                if topic.name in self.start_topics}
        miss = [f"{k} subscriptions {v}/{m}" for k, v in have.items() if v < m]
        if self.count_publishers(T.TORQUE_COMMAND_STAMPED.name) == 0:
            miss.append(f"a {T.TORQUE_COMMAND_STAMPED.name} publisher")
        return ", ".join(miss)

    def _resend(self):
        """Lockstep: publish the pending state again when its command is overdue."""
        with self.lock:
            if self.stopped or self.pending_stamp is None or self.done.is_set() \
                    or time.monotonic() - self.pending_since < self.resend_after:
                return
            for (pub, _, _), m in zip(self._state_out, self._state_sent):
                pub.publish(m)  # not in ``published`` (distinct states): counted as resends
            self.pending_since = time.monotonic()
            self.counts["resends"] += 1
            n = self.counts["resends"]
        if n == 1 or n % 10 == 0:
            print(f"{NODE_NAME}: no command for the state at sim time {self.sim.time:.4f} s within "
                  f"{self.resend_after:g} s: published it again ({n} resends)", file=sys.stderr, flush=True)

    def _command_from_stamped(self, msg) -> np.ndarray | None:
        try:
            (tau,) = self.matcher.take(msg.name, (msg.effort,), ("effort",))
            return tau
        except InputError as e:
            self.last_error = str(e)
            return None

    def _on_stamped(self, msg):
        if self.mode != T.LOCKSTEP:
            rx = time.monotonic_ns()
            with self.lock:
                tau = self._command_from_stamped(msg)
                if tau is None:
                    self.cycle.bad_commands += 1
                    return
                tel = self.tel
                k = (tel or self).index(msg.stamp_ns)
                if k < self.tau_idx:  # older than the command in use (reordered)
                    self.counts["old_commands"] = self.counts.get("old_commands", 0) + 1
                    return
                self.tau = tau
                self.tau_idx = k
                self.counts["commands"] += 1
                if self.counts["commands"] == 1:
                    print(f"{NODE_NAME}: first command at step {self.sim.steps}", file=sys.stderr, flush=True)
                if tel is not None and 0 <= k < tel.capacity and tel.rx[k] < 0:
                    tel.rx[k] = rx
            return
        with self.lock:
            if self.stopped or self.pending_stamp is None or msg.stamp_ns != self.pending_stamp:
                self.counts["unmatched_stamps"] += 1
                return
            self.pending_stamp = None
            self.counts["commands"] += 1
            self._apply(self._command_from_stamped(msg))
            if self._finished():
                return
            self._advance()

    # -------------------------------------------------------------- realtime
    def _on_command(self, msg):
        a = np.asarray(msg.data, dtype=float)
        with self.lock:
            if a.size != len(self.names):
                self.cycle.bad_commands += 1
                self.last_error = f"torque_command has {a.size} values for {len(self.names)} joints"
                return
            self.tau = a[self.model_from_cmd]
            self.tau_idx = -1
            self.counts["commands"] += 1
            if self.counts["commands"] == 1:
                print(f"{NODE_NAME}: first command at step {self.sim.steps}", file=sys.stderr, flush=True)

    def index(self, stamp_ns: int) -> int:
        """State index k of a command stamp (ns): stamp / control_dt, rounded; what
        ``StepTelemetry.index`` gives, for runs without telemetry."""
        dt = sec_to_ns(self.control_dt)
        return (stamp_ns + dt // 2) // dt

    def run_realtime(self, executor) -> None:
        """The realtime loop, in the calling thread, which is also the executor's: between
        steps the executor waits for commands (and runs the timers) until the next deadline,
        so a command is taken as soon as it arrives (one thread for both: why in
        docs/decisions/realtime-loop.md). Sets up ``fifo_priority`` / ``cpu`` for this thread
        first. Each slot of 1 / ``rate_hz`` on absolute CLOCK_MONOTONIC deadlines: wait, step
        with the latest command (``self.tau``, model order), publish the next state; missed
        slots are counted (``missed_deadlines``), not caught up. The wait overshoots by the
        wake-up latency; ``spin_us`` > 0 ends it that long before the deadline and busy-waits
        the rest (commands arriving in the busy wait are applied one step later). Once the
        stamped command computed from the state just published has arrived, the loop
        busy-waits to the deadline (one wake-up per step instead of two, and no overshoot).
        Returns at ``duration``, ``wall_duration`` or shutdown."""
        self.rt_status = set_realtime(self.fifo_priority, self.cpu)
        print(f"{NODE_NAME}: realtime loop (executor thread): {self.rt_status}", file=sys.stderr, flush=True)
        period = int(round(1e9 / self.rate_hz))
        spin = int(self.spin_us * 1000)
        tel = self.tel
        mono = time.monotonic_ns
        spin_once = executor.spin_once
        ok = self.context.ok
        self.wall0 = time.monotonic()
        with self.lock:
            self._publish_state()
        deadline = mono() + period
        while not self.done.is_set() and not self.stopped and ok():
            now = mono()
            sim = self.sim
            while now < deadline - spin and self.tau_idx != sim.steps:
                spin_once(timeout_sec=(deadline - spin - now) * 1e-9)
                now = mono()
            # the command computed from the state just published is in (nothing newer can
            # come before the next state): busy-wait to the deadline, no second wake-up
            while now < deadline:
                now = mono()
            with self.lock:
                k = self.sim.steps
                if tel is not None:
                    if k < tel.capacity:
                        tel.deadline[k] = deadline
                        tel.start[k] = now
                        tel.cmd[k] = self.tau_idx
                    else:
                        tel.overflow += 1
                self._apply(self.tau.copy())
                if self._finished():
                    break
                self._publish_state()
                if tel is not None and k < tel.capacity:
                    tel.end[k] = mono()
            deadline += period
            if tel is not None:
                tel.loop_cpu_ns = time.thread_time_ns()
            late = mono() - deadline
            if late > 0:
                k = late // period + 1
                self.counts["missed_deadlines"] += int(k)
                deadline += k * period

    # -------------------------------------------------------------- diagnostics
    wall_end = None

    def rate(self) -> float:
        """Steps per wall second since the first state was published (up to ``wall_end`` once
        stepping stopped); 0.0 before that."""
        if self.wall0 is None:
            return 0.0
        end = self.wall_end if self.wall_end is not None else time.monotonic()
        return self.cycle.steps / max(end - self.wall0, 1e-9)

    def _diagnostics(self):
        arr = self.DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        st = self.DiagnosticStatus()
        st.name = f"{self.get_name()}: sim"
        st.hardware_id = "umvic_ros"
        st.message = f"{self.mode}, world {self.world}"
        with self.lock:
            kv = {**{k: str(v) for k, v in self._counts().items()}, "sim_time": f"{self.sim.time:.4f}",
                  "steps_per_wall_s": f"{self.rate():.1f}", "world_hash": self.sim.world_hash,
                  "clamp_count": str(self.sim.clamp_count.tolist()), "last_error": self.last_error,
                  "realtime_thread": self.rt_status,
                  **{f"published.{k}": str(v) for k, v in self.published.items()}}
            if self.faults is not None:
                kv.update({f"faults.{k}": str(v) for k, v in sorted(self.faults.counts.items())})
        st.values = [self.KeyValue(key=k, value=v) for k, v in kv.items()]
        arr.status.append(st)
        self.pub_diag.publish(arr)


def _run(node: SimNode, executor) -> None:
    if node.mode == T.REALTIME:
        node.run_realtime(executor)  # returns at duration, wall_duration (then spins on) or shutdown
    spin_until_shutdown(executor, node.done.is_set)
    if node.done.is_set():
        print(node.final_lines(), file=sys.stderr, flush=True)


def _finish(node: SimNode) -> None:
    node.done.set()
    if node.tel is not None:
        node.tel.save(node.telemetry_file, missed_deadlines=node.counts["missed_deadlines"],
                      loop_thread_cpu_ns=node.tel.loop_cpu_ns, process_cpu_ns=time.process_time_ns(),
                      steps=node.cycle.steps, period_ns=int(round(1e9 / node.rate_hz)))


def main(args=None) -> int:
    """The ``sea_arm_sim`` console script (``--export-mjcf PATH [--world NAME]`` needs no ROS;
    ``-h`` / ``--help``: the parameters, from ``sim/parameters.py``)."""
    argv = list(sys.argv[1:] if args is None else args)
    if wants_help(argv):
        print(help_text(NODE_NAME, __doc__.split("\n\n")[0] + "\n\n" + HELP_USAGE, SIM_PARAMETERS), end="")
        return 0
    if "--export-mjcf" in argv or "--describe" in argv:  # no ROS: umvic_ros.sim.export
        from umvic_ros.sim import export

        return int(export.main(argv) or 0)
    return run_node(SimNode, args, run=_run, finish=_finish)


if __name__ == "__main__":
    sys.exit(main())
