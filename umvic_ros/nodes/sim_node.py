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
  topic, default 1).
* ``realtime`` (best effort): a thread steps at ``rate_hz`` on absolute wall-clock deadlines with
  the latest ``torque_command`` (Float64MultiArray in the order of the ``joints`` parameter; or
  a stamped command, by name, if that is what arrives), and publishes the state after each
  step. Missed deadlines are counted, not caught up.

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
    fill_float64_array,
    fill_joint_state,
    sec_to_ns,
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


def truth_vector(tr: dict) -> np.ndarray:
    parts = []
    for name, size in TRUTH_LAYOUT:
        v = np.asarray(tr.get(name, 0.0) if tr.get(name) is not None else 0.0, dtype=float).reshape(-1)
        if v.size != size:
            v = np.resize(v, size)
        parts.append(v)
    return np.concatenate(parts)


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
            self.pending_stamp: int | None = None
            self.done = threading.Event()
            self.wall0 = None
            self.create_subscription(T.msg_class(T.TORQUE_COMMAND_STAMPED), T.TORQUE_COMMAND_STAMPED.name,
                                     self._on_stamped, T.qos_profile(T.TORQUE_COMMAND_STAMPED, mode))
            if mode == T.REALTIME:
                self.create_subscription(T.msg_class(T.TORQUE_COMMAND), T.TORQUE_COMMAND.name, self._on_command,
                                         T.qos_profile(T.TORQUE_COMMAND, mode))
            self.create_timer(1.0, self._diagnostics)
            self.thread = None
            if mode == T.LOCKSTEP:
                self._start_timer = self.create_timer(0.05, self._lockstep_start)
            else:
                self.thread = threading.Thread(target=self._realtime_loop, name="sim_loop", daemon=True)

        # -------------------------------------------------------------- publishing
        def _publish_state(self) -> bool:
            """Publish the state of this step; True when a command for it is awaited (every
            state topic was published), False after a dropout (faults)."""
            sim = self.sim
            s = sim.sensors()
            dropped = ()
            if self.faults is not None:  # the arrays of a fresh sample are ours to change
                dropped = self.faults.apply_state(sim.steps, {"q": s.q, "dq": s.dq, "theta": s.theta,
                                                              "dtheta": s.dtheta, "tau_s": s.tau_s,
                                                              "wrench": s.wrench})
            ns = sec_to_ns(sim.time)
            js, ms, ws = self.JS(), self.JS(), self.WS()
            for m in (js, ms, ws):
                set_stamp_ns(m.header.stamp, ns)
            fill_joint_state(js, self.names, s.q, s.dq, s.tau_s)
            fill_joint_state(ms, self.names, s.theta, s.dtheta, sim.tau_applied if hasattr(sim, "tau_applied") else None)
            wrench_fill(ws, s.wrench)
            c = self.Clock()
            set_stamp_ns(c.clock, ns)
            self.pub_clock.publish(c)
            self.published[T.CLOCK.name] += 1
            ev = sim.events()
            ej = json.dumps(ev, sort_keys=True, default=float)
            if ej != self._events_json:
                self._events_json = ej
                m = self.String()
                m.data = json.dumps({"time": sim.time, **ev}, sort_keys=True, default=float)
                self.pub_ev.publish(m)
                self.published[T.SIM_EVENTS.name] += 1
            if self.truth_decimation > 0 and self.counts["steps"] % self.truth_decimation == 0:
                tv = self.F64()
                fill_float64_array(tv, truth_vector(sim.truth()), label="TRUTH_LAYOUT")
                self.pub_truth.publish(tv)
                self.published[T.SIM_TRUTH.name] += 1
            self.pending_stamp = None if dropped else ns  # before publishing: the answer may come at once
            for pub, m, topic in ((self.pub_ms, ms, T.MOTOR_STATES), (self.pub_wr, ws, T.WRENCH),
                                  (self.pub_js, js, T.JOINT_STATES)):  # js last: a controller stepping on it has the rest
                if topic.name not in dropped:
                    pub.publish(m)
                    self.published[topic.name] += 1
            return not dropped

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
            m = self.min_subscribers
            if (self.pub_js.get_subscription_count() >= m and self.pub_ms.get_subscription_count() >= m
                    and self.pub_wr.get_subscription_count() >= m
                    and self.count_publishers(T.TORQUE_COMMAND_STAMPED.name) > 0):
                self._start_timer.cancel()
                time.sleep(0.2)  # let the remaining discovery (other topics) settle
                self.wall0 = time.monotonic()
                with self.lock:
                    self._advance()

        def _command_from_stamped(self, msg) -> np.ndarray | None:
            try:
                (tau,) = self.matcher.take(msg.name, {"effort": msg.effort}, ("effort",))
                return tau
            except InputError as e:
                self.last_error = str(e)
                return None

        def _on_stamped(self, msg):
            if self.mode != T.LOCKSTEP:
                with self.lock:
                    tau = self._command_from_stamped(msg)
                    if tau is not None:
                        self.tau = tau
                        self.counts["commands"] += 1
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
                self.counts["commands"] += 1

        def start(self):
            if self.thread is not None:
                self.thread.start()

        def _realtime_loop(self):
            period = int(round(1e9 / self.rate_hz))
            self.wall0 = time.monotonic()
            with self.lock:
                self._publish_state()
            deadline = time.monotonic_ns() + period
            while not self.done.is_set() and not self.stopped:
                now = time.monotonic_ns()
                if now < deadline:
                    rem = deadline - now
                    if rem > 150_000:
                        time.sleep((rem - 100_000) * 1e-9)
                    while time.monotonic_ns() < deadline:
                        pass
                with self.lock:
                    self._apply(self.tau.copy())
                    if self._finished():
                        break
                    self._publish_state()
                deadline += period
                late = time.monotonic_ns() - deadline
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
            with self.lock:  # the realtime thread changes the counts
                kv = {**{k: str(v) for k, v in self.counts.items()}, "sim_time": f"{self.sim.time:.4f}",
                      "steps_per_wall_s": f"{self.rate():.1f}", "world_hash": self.sim.world_hash,
                      "clamp_count": str(self.sim.clamp_count.tolist()), "last_error": self.last_error,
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

    from umvic_ros.nodes.controller_node import _executor

    rclpy.init(args=args)
    node = None
    try:
        node = make_node()
        ex = _executor()
        ex.add_node(node)
        node.start()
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
            if node.thread is not None and node.thread.is_alive():
                node.thread.join(timeout=2.0)
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
