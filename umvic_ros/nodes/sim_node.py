"""``sea_arm_sim``: the MuJoCo series-elastic arm (umvic_ros.sim.SeaArmSim) as a ROS 2 node.

    sea_arm_sim --ros-args -p world:=phri -p mode:=lockstep -p duration:=10.0
    sea_arm_sim --export-mjcf out/arm.xml [--world NAME]      # no ROS: umvic_ros.sim.export

Publishes (names and QoS from ``umvic_ros.nodes.topics``): ``joint_states`` (link q, q';
effort = the measured spring torque K (th - q)), ``motor_states`` (th, th'; effort = the
motor torque applied in the last step), ``wrench`` (WrenchStamped, frame ``base``), ``/clock``
(sim time), ``sim/events`` (JSON of ``SeaArmSim.events()`` whenever it changes, transient-local),
``sim/truth`` (Float64MultiArray, evaluation only, layout ``TRUTH_LAYOUT`` below, every
``truth_decimation``-th step), ``/diagnostics`` (1 Hz: steps, steps per wall second, bad and
missing commands, clamp counts). Every message of one step carries the same stamp = sim time.

Modes (parameter ``mode``):

* ``lockstep`` (default; reliable QoS): publish the state at sim time S, wait for the
  ``torque_command_stamped`` whose header.stamp == S (computed from THAT state), step once
  with it (matched by joint name), publish the next state. Deterministic: the same seed, world
  and controller give the same run however fast DDS is. Commands with other stamps are counted
  and ignored. The first state is published once the controller's subscriptions and its
  command publisher are matched (``min_subscribers``: subscriptions needed on each state
  topic, default 1); while it waits, it says every 5 s what is missing. A state whose command
  has not come after ``resend_after`` s of wall time (default 1.0; 0: never) is published
  again, same stamp and content (counted: ``resends``): the state topics are volatile, so a
  controller reader matched a moment after the first state went out (a recorder or a relay
  made the subscription count) would otherwise never see it and the run would wait forever;
  the controller ignores the repeats of what it already has.
* ``realtime`` (best effort): steps at ``rate_hz`` on absolute wall-clock deadlines with the
  latest ``torque_command`` (Float64MultiArray in the order of the ``joints`` parameter; or a
  stamped command, by name, if that is what arrives), and publishes the state after each step.
  The loop runs in the executor's thread: between steps the executor waits for commands until
  the next deadline (``run_realtime``). Missed deadlines are counted, not caught up: a missed
  deadline is a slot (1 / rate_hz) in which no step started because the previous step ended
  after that slot's deadline. A stamped command older (by stamp) than the one in use is
  ignored (``old_commands``). ``command_source``: ``any`` (default; both command topics),
  ``stamped`` (only ``torque_command_stamped``: each applied torque is then known by the state
  it came from) or ``array`` (only ``torque_command``). Real-time set-up of that thread:
  ``cpu`` (affinity, -1 none) and ``fifo_priority`` (SCHED_FIFO, 0 none), where permitted;
  ``spin_us`` (default 0): end the wait this long before each deadline and busy-wait the rest.
  ``clock_decimation``: publish ``/clock`` every k-th step (1 = every step; a realtime
  controller on wall time does not need it). In realtime the state topics go out first, then
  ``/clock``, events and truth. ``telemetry_file``: at exit, write the loop's per-step records
  (``StepTelemetry``: slot deadlines, step start/end, the state each applied torque was
  computed from, state publish and command receive times) to this .npz, for
  ``umvic_bench loop``; recorded into preallocated arrays, nothing per step but index stores.

A command that is non-finite, the wrong size or misses a joint is not applied: the step uses
zero torque and ``bad_commands`` counts it (the simulator refuses non-finite torque).
``duration`` > 0 ends the node after that much sim time (it prints the step rate).
``wall_duration`` > 0 (soak runs) stops STEPPING after that much wall time and prints the same
final lines, but the node stays up until it is signalled, so reliable writers can still repair
every sample for a recorder.

Fault injection (issue 7; ``umvic_ros.sim.faults``, whose docstring gives the YAML format):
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

from umvic_ros.nodes import topics as T
from umvic_ros.nodes.conversions import (
    InputError,
    JointMatcher,
    RawReader,
    fill_float64_array,
    fill_joint_state,
    sec_to_ns,
    set_joint_arrays,
    set_stamp_ns,
    stamp_to_ns,
    wrench_fill,
)

NODE_NAME = "sea_arm_sim"

#: sim/truth layout: (name, size) in order; n = 7 joints, model order. See SeaArmSim.truth().
TRUTH_LAYOUT = (
    ("time", 1), ("contact_force", 3), ("contact_force_norm", 1), ("hand_wrench", 6),
    ("tau_m_requested", 7), ("tau_m_applied", 7), ("clamp_count", 7),
    ("q", 7), ("dq", 7), ("theta", 7), ("dtheta", 7), ("tau_s", 7),
    ("energy", 1), ("T_link", 1), ("T_motor", 1), ("V_spring", 1), ("V_gravity", 1),
    ("peak_contact_force", 1),
)


def truth_offsets() -> dict[str, slice]:
    out, i = {}, 0
    for name, size in TRUTH_LAYOUT:
        out[name] = slice(i, i + size)
        i += size
    return out


_TRUTH_SLICES = tuple((name, sl.start, sl.stop) for name, sl in truth_offsets().items())
_TRUTH_SIZE = _TRUTH_SLICES[-1][2]


def truth_vector(tr: dict) -> np.ndarray:
    """``SeaArmSim.truth()`` as one vector in ``TRUTH_LAYOUT`` order (missing or None entries
    0; an entry of the wrong size is repeated/cut to its size, as np.resize does)."""
    out = np.empty(_TRUTH_SIZE)
    for name, a, b in _TRUTH_SLICES:
        v = tr.get(name)
        if v is None:
            out[a:b] = 0.0
            continue
        v = np.asarray(v, dtype=float).reshape(-1)
        out[a:b] = v if v.size == b - a else np.resize(v, b - a)
    return out


class StepTelemetry:
    """Per-step records of the realtime loop in preallocated arrays (``capacity`` steps; later
    steps are counted in ``overflow``, not recorded). Index k = sim step number: state k is the
    state after k steps, step k applies a torque to state k and yields state k+1. Times are
    ``time.monotonic_ns()`` (CLOCK_MONOTONIC: one clock for every process of the machine);
    -1 = none.

    ``deadline[k]`` the slot deadline step k waited for; ``start[k]`` when it began (after the
    wait); ``end[k]`` when its physics and the publication of state k+1 were done; ``cmd[k]``
    the state index (stamp) the torque applied in step k was computed from (-1: no stamped
    command yet, or an unstamped one); ``pub[k]`` when state k was handed to the
    ``joint_states`` publisher (the last of the state topics); ``rx[k]`` when the first stamped
    command computed from state k arrived.
    """

    FIELDS = ("deadline", "start", "end", "cmd", "pub", "rx")

    def __init__(self, capacity: int, dt_ns: int):
        self.capacity = int(capacity)
        self.dt_ns = int(dt_ns)
        for f in self.FIELDS:
            setattr(self, f, np.full(self.capacity, -1, dtype=np.int64))
        self.overflow = 0
        self.loop_cpu_ns = 0  # CPU time of the loop thread (time.thread_time_ns), kept up to date

    def index(self, stamp_ns: int) -> int:
        """State index of a stamp (sim time k * control_dt, rounded to ns)."""
        return (stamp_ns + self.dt_ns // 2) // self.dt_ns

    def save(self, path: str, **extra) -> None:
        n = int(np.max(np.flatnonzero(self.start >= 0), initial=-1)) + 2  # steps + the last state
        n = min(n, self.capacity)
        np.savez(path, dt_ns=self.dt_ns, overflow=self.overflow,
                 **{f: getattr(self, f)[:n] for f in self.FIELDS}, **extra)


def export_main(argv: list[str]) -> int:
    """``--export-mjcf PATH [--world NAME]``: delegated to umvic_ros.sim.export (no rclpy)."""
    from umvic_ros.sim import export

    return int(export.main(argv) or 0)


def make_node():
    import rclpy  # noqa: F401
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from umvic_ros.sim import SeaArmSim
    from umvic_ros.sim.faults import FaultInjector, FaultSpecError

    class SimNode(Node):
        def __init__(self):
            super().__init__(NODE_NAME)
            p = self.declare_parameter
            self.world = p("world", "free").value
            self.seed = p("seed", 0).value
            self.control_dt = p("control_dt", 5e-4).value
            self.mode = p("mode", T.LOCKSTEP).value
            self.rate_hz = p("rate_hz", 2000.0).value
            self.duration = p("duration", 0.0).value
            q0 = p("q0", Parameter.Type.DOUBLE_ARRAY).value
            overrides = p("world_overrides", "").value  # YAML text merged into the world file
            self.truth_decimation = p("truth_decimation", 1).value
            self.cmd_joints = p("joints", Parameter.Type.STRING_ARRAY).value
            faults_text = p("faults", "").value  # YAML text (umvic_ros.sim.faults)
            faults_file = p("faults_file", "").value
            self.wall_duration = p("wall_duration", 0.0).value
            # lockstep starts once each state topic has this many subscriptions (a test or a
            # recorder next to the controller gets the first state too)
            self.min_subscribers = max(int(p("min_subscribers", 1).value), 1)
            self.resend_after = float(p("resend_after", 1.0).value)  # s of wall time; 0: never
            # realtime loop set-up and telemetry (module docstring)
            self.cpu = int(p("cpu", -1).value)
            self.fifo_priority = int(p("fifo_priority", 0).value)
            self.spin_us = float(p("spin_us", 0.0).value)
            self.clock_decimation = max(int(p("clock_decimation", 1).value), 1)
            self.command_source = p("command_source", "any").value
            self.telemetry_file = p("telemetry_file", "").value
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
            self.matcher = JointMatcher(self.names)
            cj = tuple(self.cmd_joints) if self.cmd_joints else self.names
            if sorted(cj) != sorted(self.names):
                raise SystemExit(f"{NODE_NAME}: joints {list(cj)} must be a permutation of {list(self.names)}")
            self.model_from_cmd = np.array([cj.index(j) for j in self.names], dtype=np.intp)
            self.K = np.asarray(self.sim.model.sea.K, dtype=float)
            mode = self.mode
            pub = lambda s: self.create_publisher(T.msg_class(s), s.name, T.qos_profile(s, mode))  # noqa: E731
            self.pub_js, self.pub_ms, self.pub_wr = pub(T.JOINT_STATES), pub(T.MOTOR_STATES), pub(T.WRENCH)
            self.pub_clock, self.pub_ev, self.pub_truth = pub(T.CLOCK), pub(T.SIM_EVENTS), pub(T.SIM_TRUTH)
            self.pub_diag = pub(T.DIAGNOSTICS)
            self.JS, self.WS = T.msg_class(T.JOINT_STATE), T.msg_class(T.WRENCH)
            self.Clock, self.String, self.F64 = T.msg_class(T.CLOCK), T.msg_class(T.SIM_EVENTS), T.msg_class(T.SIM_TRUTH)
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
            self.lock = threading.Lock()
            self.counts = {"steps": 0, "bad_commands": 0, "unmatched_stamps": 0, "missed_deadlines": 0,
                           "commands": 0}
            self.published = {spec.name: 0 for spec in (T.JOINT_STATES, T.MOTOR_STATES, T.WRENCH, T.CLOCK,
                                                        T.SIM_EVENTS, T.SIM_TRUTH)}
            self.stopped = False  # wall_duration reached: no more steps
            # until the first command: the motor torque of the static equilibrium the sim was reset
            # to (K (th - q) = g(q)), as a robot holds its pose before a controller takes over
            self.tau = np.array(self.sim.sensors().tau_s, dtype=float)
            self.last_error = ""
            self._events_json = None
            self._events_dict = None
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
                rd = RawReader()  # CDR bytes read directly: half the executor CPU of a message object
                self.create_subscription(T.msg_class(T.TORQUE_COMMAND_STAMPED), T.TORQUE_COMMAND_STAMPED.name,
                                         lambda b: self._on_stamped(rd.joint_state(b)),
                                         T.qos_profile(T.TORQUE_COMMAND_STAMPED, mode, control=True), raw=True)
            if mode == T.REALTIME and self.command_source != "stamped":
                self.create_subscription(T.msg_class(T.TORQUE_COMMAND), T.TORQUE_COMMAND.name, self._on_command,
                                         T.qos_profile(T.TORQUE_COMMAND, mode, control=True))
            self.create_timer(1.0, self._diagnostics)
            self.rt_status = "not requested"
            if mode == T.LOCKSTEP:
                self._start_timer = self.create_timer(0.05, self._lockstep_start)
                if self.resend_after > 0:
                    self.create_timer(min(0.25, self.resend_after), self._resend)

        # -------------------------------------------------------------- publishing
        def _publish_state(self) -> bool:
            """Publish the state of this step; True when a command for it is awaited (every
            state topic was published), False after a dropout (faults). The messages are built
            once and refilled (rclpy copies a message when it is published). Order: lockstep
            /clock, events, the state topics, truth (evaluation only: computed while the
            controller works on the state); realtime the state topics first."""
            sim = self.sim
            faults = self.faults
            s = sim.sensors(fresh=faults is not None)  # copied into the messages below
            dropped = ()
            if faults is not None:  # the arrays of a fresh sample are ours to change
                dropped = faults.apply_state(sim.steps, {"q": s.q, "dq": s.dq, "theta": s.theta,
                                                         "dtheta": s.dtheta, "tau_s": s.tau_s, "wrench": s.wrench})
            ns = sec_to_ns(sim.time)
            js, ms, ws = self._msg_js, self._msg_ms, self._msg_ws
            for m in (js, ms, ws):
                set_stamp_ns(m.header.stamp, ns)
            set_joint_arrays(js, s.q, s.dq, s.tau_s)
            set_joint_arrays(ms, s.theta, s.dtheta, getattr(sim, "tau_applied", self._zeros))
            wrench_fill(ws, s.wrench)
            realtime = self.mode == T.REALTIME
            if not realtime:  # the controller's ROS time (/clock) before the state it steps on
                self._publish_aux(ns, truth=False)
            self.pending_stamp = None if dropped else ns  # before publishing: the answer may come at once
            self.pending_since = time.monotonic()
            tel = self.tel
            for pub, m, topic in self._state_out:
                if topic.name not in dropped:
                    if tel is not None and topic is T.JOINT_STATES and sim.steps < tel.capacity:
                        tel.pub[sim.steps] = time.monotonic_ns()
                    pub.publish(m)
                    self.published[topic.name] += 1
            if realtime:
                self._publish_aux(ns)
            elif self.truth_decimation > 0:  # evaluation only: computed while the controller works
                self._publish_aux(ns, clock_events=False)
            return not dropped

        def _publish_aux(self, ns: int, clock_events: bool = True, truth: bool = True) -> None:
            """/clock (every clock_decimation-th step), events (when changed), truth."""
            sim = self.sim
            if truth and self.truth_decimation > 0 and self.counts["steps"] % self.truth_decimation == 0:
                tv = self.F64()
                fill_float64_array(tv, truth_vector(sim.truth()), label="TRUTH_LAYOUT")
                self.pub_truth.publish(tv)
                self.published[T.SIM_TRUTH.name] += 1
            if not clock_events:
                return
            if self.clock_decimation == 1 or self.counts["steps"] % self.clock_decimation == 0:
                c = self._msg_clock
                set_stamp_ns(c.clock, ns)
                self.pub_clock.publish(c)
                self.published[T.CLOCK.name] += 1
            ev = sim.events()
            if ev != self._events_dict:  # equal events serialise equally: no JSON per unchanged step
                self._events_dict = ev
                ej = json.dumps(ev, sort_keys=True, default=float)
                if ej != self._events_json:
                    self._events_json = ej
                    m = self.String()
                    m.data = json.dumps({"time": sim.time, **ev}, sort_keys=True, default=float)
                    self.pub_ev.publish(m)
                    self.published[T.SIM_EVENTS.name] += 1

        def _apply(self, tau_model: np.ndarray | None, missing: bool = False):
            """Step with the command of this step (model order). ``missing``: none came (a
            dropout or, in faults, a dropped command): the faults' missing-command torque."""
            if not missing and (tau_model is None or not np.all(np.isfinite(tau_model))):
                self.counts["bad_commands"] += 1
                tau_model = np.zeros(len(self.names))
            if self.faults is not None:
                tau_model = self.faults.apply_command(self.sim.steps, None if missing else tau_model)
            if tau_model is None:
                tau_model = np.zeros(len(self.names))
            self.sim.step(tau_model)
            self.counts["steps"] += 1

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

        def _advance(self):
            """Lockstep: publish the next state; while a step gets no command (a dropout),
            step on with the missing-command torque."""
            while not self._publish_state():
                self._apply(None, missing=True)
                if self._finished():
                    return

        def final_lines(self) -> str:
            counts = {**self.counts, "published": self.published,
                      "faults": dict(self.faults.counts) if self.faults is not None else {}}
            return (f"{NODE_NAME}: {self.counts['steps']} steps, sim time {self.sim.time:.4f} s, "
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
            subscriptions on each state topic and a command publisher."""
            m = self.min_subscribers
            have = {topic.name: pub.get_subscription_count() for pub, _, topic in self._state_out}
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
                for pub, m, _ in self._state_out:
                    pub.publish(m)  # not in ``published`` (distinct states): counted as resends
                self.pending_since = time.monotonic()
                self.counts["resends"] += 1
                n = self.counts["resends"]
            if n == 1 or n % 10 == 0:
                print(f"{NODE_NAME}: no command for the state at sim time {self.sim.time:.4f} s within "
                      f"{self.resend_after:g} s: published it again ({n} resends)", file=sys.stderr, flush=True)

        def _command_from_stamped(self, msg) -> np.ndarray | None:
            try:
                (tau,) = self.matcher.take(msg.name, {"effort": msg.effort}, ("effort",))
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
                        self.counts["bad_commands"] += 1
                        return
                    tel = self.tel
                    k = (tel or self).index(stamp_to_ns(msg.header.stamp))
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
                if self.stopped or self.pending_stamp is None or stamp_to_ns(msg.header.stamp) != self.pending_stamp:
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
                    self.counts["bad_commands"] += 1
                    self.last_error = f"torque_command has {a.size} values for {len(self.names)} joints"
                    return
                self.tau = a[self.model_from_cmd]
                self.tau_idx = -1
                self.counts["commands"] += 1
                if self.counts["commands"] == 1:
                    print(f"{NODE_NAME}: first command at step {self.sim.steps}", file=sys.stderr, flush=True)

        def index(self, stamp_ns: int) -> int:
            """State index of a command stamp (without telemetry)."""
            dt = sec_to_ns(self.control_dt)
            return (stamp_ns + dt // 2) // dt

        def run_realtime(self, executor) -> None:
            """The realtime loop, in the calling thread, which is also the executor's: between
            steps the executor waits for commands (and runs the timers) until the next deadline.
            One thread for both, so a command is taken as soon as it arrives, with no GIL
            hand-over between a loop thread and an executor thread (measured on this 2-core VM:
            each thread hand-over costs 35-50 us of CPU, and with two threads the step and its
            publication took 3x their single-thread time). The wait overshoots by the
            wake-up latency (~60 us here under SCHED_FIFO): steps start that late, every slot;
            ``spin_us`` > 0 ends the wait that long before the deadline and busy-waits the
            rest (commands arriving in the busy wait are applied one step later). Once the
            stamped command computed from the state just published has arrived, the loop
            busy-waits to the deadline (one wake-up per step instead of two, and no overshoot)."""
            from umvic_ros.nodes.controller_node import _set_realtime

            self.rt_status = _set_realtime(self.fifo_priority, self.cpu)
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
            if self.wall0 is None:
                return 0.0
            end = self.wall_end if self.wall_end is not None else time.monotonic()
            return self.counts["steps"] / max(end - self.wall0, 1e-9)

        def _diagnostics(self):
            arr = self.DiagnosticArray()
            arr.header.stamp = self.get_clock().now().to_msg()
            st = self.DiagnosticStatus()
            st.name = f"{self.get_name()}: sim"
            st.hardware_id = "umvic_ros"
            st.message = f"{self.mode}, world {self.world}"
            with self.lock:
                kv = {**{k: str(v) for k, v in self.counts.items()}, "sim_time": f"{self.sim.time:.4f}",
                      "steps_per_wall_s": f"{self.rate():.1f}", "world_hash": self.sim.world_hash,
                      "clamp_count": str(self.sim.clamp_count.tolist()), "last_error": self.last_error,
                      "realtime_thread": self.rt_status,
                      **{f"published.{k}": str(v) for k, v in self.published.items()}}
                if self.faults is not None:
                    kv.update({f"faults.{k}": str(v) for k, v in sorted(self.faults.counts.items())})
            st.values = [self.KeyValue(key=k, value=v) for k, v in kv.items()]
            arr.status.append(st)
            self.pub_diag.publish(arr)

    return SimNode()


def main(args=None):
    argv = list(sys.argv[1:] if args is None else args)
    if "--export-mjcf" in argv or "--describe" in argv:  # no ROS: umvic_ros.sim.export
        return export_main(argv)
    import rclpy

    from umvic_ros.nodes import profiling
    from umvic_ros.nodes.controller_node import _executor
    from umvic_ros.nodes.profiling import freeze_heap

    rclpy.init(args=args)
    profiling.start()
    node = None
    try:
        node = make_node()
        ex = _executor()
        ex.add_node(node)
        freeze_heap()
        if node.mode == T.REALTIME:
            node.run_realtime(ex)  # returns at duration, wall_duration (then spins on) or shutdown
        while rclpy.ok() and not node.done.is_set():
            ex.spin_once(timeout_sec=0.1)
        if node.done.is_set():
            print(node.final_lines(), file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        pass
    except Exception as e:
        if type(e).__name__ != "ExternalShutdownException":
            raise
    finally:
        if node is not None:
            node.done.set()
            if node.tel is not None:
                node.tel.save(node.telemetry_file, missed_deadlines=node.counts["missed_deadlines"],
                              loop_thread_cpu_ns=node.tel.loop_cpu_ns,
                              process_cpu_ns=time.process_time_ns(),
                              steps=node.counts["steps"], period_ns=int(round(1e9 / node.rate_hz)))
            node.destroy_node()
        profiling.stop()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
