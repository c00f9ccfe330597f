"""``umvic_controller``: the UMVIC controller (or a baseline) as a managed (lifecycle) ROS 2 node.

    ros2 run umvic_ros umvic_controller --ros-args --params-file config/umvic.yaml
    ros2 lifecycle set /umvic_controller configure    # load and validate; commands nothing
    ros2 lifecycle set /umvic_controller activate     # command from the next valid state's pose
    ros2 lifecycle set /umvic_controller deactivate | cleanup | shutdown
    umvic_controller --ros-args -p autostart:=true -r joint_states:=/robot/joint_states
    parameter files: config/umvic.yaml (shipped values), config/ros2_control.yaml,
    config/baxter_hardware.yaml; every parameter: docs/parameters.md

Lifecycle (``rclpy.lifecycle``). Unconfigured: parameters are declared (from the file and
``-p``, over config/umvic.yaml), nothing else. ``configure``: builds the arm
(``params/robot.py``: ``robot_description`` / ``urdf_file``, ``sea_params_file``, ``joints``),
validates the whole parameter set and builds the loop; a refusal is logged at ERROR with the key
and the reason and the node stays unconfigured (fix it with ``ros2 param set`` or a new file).
Inactive: inputs are counted, not used; no command. ``activate``: a fresh loop; the first valid
state starts the law at its measured pose (gains ramp in). ``deactivate``: the terminal action
(``zero``: the command ramps to zero at ``safety.torque_rate_max``; ``stop``: nothing more),
published before the command publishers are disabled. ``cleanup`` / ``shutdown``: everything
of configure is destroyed (shutdown while active deactivates first). ``autostart: true``
configures and activates at start (invalid parameters then end the process, exit 2).

Thin: messages become samples (``nodes/msgs.py``) for the ROS-free ``runtime.loop.ControlLoop``;
its output goes out through ``nodes/outputs.py``; what the node says (start-up summary, why no
step runs, RUN -> HOLD -> TERMINAL; /diagnostics WARN in HOLD, ERROR in TERMINAL) comes from
``runtime/status.py``. Topics, types, QoS: ``runtime/topics.py``. Inputs (remappable):
``joint_states`` (q, q'; effort = K (th - q)), ``motor_states`` (th, th'; unless
``motor_state_source: spring_torque``), ``wrench``, ``reference`` (JointTrajectory, optional).
Outputs: ``torque_command_stamped``, ``torque_command`` (``joints`` order), the ``~/`` signals,
``/diagnostics`` (every state). The command publishers and state subscriptions take rclpy's QoS
overrides (``qos_overrides.<topic after remapping>.publisher.reliability``, ...); a peer with an
incompatible QoS is logged (WARN). Services once configured (std_srvs/Trigger): ``~/hold``,
``~/resume``, ``~/reset_trigger``, ``~/tare_wrench``; and the lifecycle services.

Modes: ``loop.mode: state_triggered`` steps in the executor's callbacks, one step per state, with
a staleness watchdog every ``WATCHDOG_PERIOD``; ``timer`` runs its own thread on absolute
deadlines at ``loop.rate_hz``. ``loop.fifo_priority`` / ``loop.cpu`` set up the thread that
computes the steps. Runtime parameter updates are validated by the loader and refused with the
reason (``runtime.loop.ControlLoop.try_update``).
"""

from __future__ import annotations

import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.publisher import Publisher
from rclpy.service import Service
from rclpy.timer import Timer
from std_srvs.srv import Trigger

from umvic_ros.nodes import msgs
from umvic_ros.nodes.declare import from_ros_value, ros_parameter
from umvic_ros.nodes.outputs import Outputs, qos_overriding
from umvic_ros.nodes.spin import run_node, set_realtime, wants_help
from umvic_ros.params.loader import ConfigError, load_config, load_params_file, nest
from umvic_ros.params.robot import over_base, robot_model
from umvic_ros.params.schema import RESERVED_PREFIXES, descriptors, help_text
from umvic_ros.paths import config_path
from umvic_ros.runtime import status
from umvic_ros.runtime import topics as T
from umvic_ros.runtime.deadline import run_on_deadlines
from umvic_ros.runtime.loop import WATCHDOG_PERIOD, ControlLoop
from umvic_ros.runtime.safety import START, ramp_to_zero

NODE_NAME = "umvic_controller"
#: s between two looks at the loop for the log (transitions, stalls)
STATUS_PERIOD = 0.2
_OK, _FAIL = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE


def default_params() -> dict:
    """config/umvic.yaml of the package (the defaults a parameter file overrides), if present."""
    try:
        p = config_path("umvic.yaml")
    except FileNotFoundError:
        return {}
    return load_params_file(p) if p.exists() else {}


class ControllerNode(LifecycleNode):
    """The managed controller node (module docstring)."""

    def __init__(self, **node_kwargs):
        """Declare the parameters (``node_kwargs``: rclpy Node keywords, e.g. ``context``);
        the node starts unconfigured."""
        super().__init__(NODE_NAME, automatically_declare_parameters_from_overrides=False, **node_kwargs)
        ov = {n: from_ros_value(p.value) for n, p in self._parameter_overrides.items()
              if not n.startswith(RESERVED_PREFIXES)}
        self.use_sim_time = bool(ov.pop("use_sim_time", False))
        # what configure validates: config/umvic.yaml (for its joints) under the file, -p, runtime sets
        self.given, base_note = over_base(default_params(), ov)
        joints = self.given.get("joints")
        for d in descriptors(len(joints) if isinstance(joints, list) and joints else None):
            self._parameter_overrides.pop(d.name, None)
            try:
                self.declare_parameter(d.name, *ros_parameter(d, self.given.get(d.name, d.default)))
            except Exception:  # noqa: BLE001 - a wrong type or range: declared by type, configure refuses it
                self.declare_parameter(d.name, *ros_parameter(d, None))
        self.autostart = self.given.get("autostart", False) is True
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.loop: ControlLoop | None = None
        self.model, self.robot, self.refusal, self.rt_status = None, "", "", "not requested"
        self.active, self.loop_thread, self._io, self._ticks, self._seen = False, None, [], 0, 0
        self.received = dict.fromkeys(status.INPUTS, 0)
        self._stall = status.StallWatch()
        self.pub_diag = self.create_publisher(DiagnosticArray, T.DIAGNOSTICS.name,
                                              msgs.qos_profile(T.DIAGNOSTICS, T.REALTIME))
        self.create_timer(STATUS_PERIOD, self._status)
        if base_note:
            self.get_logger().info(base_note)
        if not self.autostart:
            fq = self.get_fully_qualified_name()
            self.get_logger().info(f"unconfigured (autostart: false): ros2 lifecycle set {fq} configure, then "
                                   f"ros2 lifecycle set {fq} activate")

    # -------------------------------------------------------------- lifecycle
    def on_configure(self, state):
        """Build the arm, validate the parameters, build the loop and the IO; FAILURE (logged at
        ERROR with the key and the reason) leaves the node unconfigured."""
        try:
            self.model, self.robot = robot_model(self.given)
            cfg = load_config(nest(self.given), self.model)
            self.loop = ControlLoop(self.model, cfg, use_sim_time=self.use_sim_time)
        except (ValueError, KeyError, TypeError) as e:
            self.loop, self.refusal = None, str(e)
            self.get_logger().error(f"configure refused: {e}")
            return _FAIL
        self._build_io()
        self.get_logger().info("configured: " + status.summary(self.loop, self.robot))
        for w in status.config_notes(cfg.warnings):
            self.get_logger().warn(w)
        return _OK

    def on_activate(self, state):
        """A fresh loop (the first valid state starts the law at its pose), the publishers
        enabled, then the inputs used (and the timer-mode thread started)."""
        lp = self.loop
        if lp.steps or lp.state != START:
            self.loop = ControlLoop(self.model, lp.cfg, use_sim_time=self.use_sim_time)
        self.out.loop = self.loop
        ret = super().on_activate(state)
        self._stall.reset()
        self._seen = self.loop.safety.transition_count
        self.active = True
        lpc = self.loop.cfg.loop
        if lpc.mode == "timer":
            self._stop = threading.Event()
            self.loop_thread = threading.Thread(target=self._timer_loop, name="umvic_loop", daemon=True)
            self.loop_thread.start()
        elif (lpc.fifo_priority > 0 or lpc.cpu >= 0) and self.rt_status == "not requested":
            # the steps run in the executor's callbacks, and so does this one (with autostart: the
            # main thread, which then spins): this thread gets the loop's set-up, once
            self.rt_status = "executor: " + set_realtime(lpc.fifo_priority, lpc.cpu)
            print(f"{NODE_NAME}: realtime {self.rt_status}", file=sys.stderr, flush=True)  # umvic_bench loop reads it
        self.get_logger().info(f"active: commanding from the measured pose of the first valid state; a step waits "
                               f"for {status.waits_for(self.loop.cfg)}")
        return ret

    def on_deactivate(self, state):
        """Stop using the inputs, then the terminal action, then disable the publishers."""
        self._terminal()
        self.get_logger().info("inactive: commanding nothing")
        return super().on_deactivate(state)

    def on_cleanup(self, state):
        """Destroy what configure built."""
        self._destroy_io()
        return _OK

    def on_shutdown(self, state):
        """The terminal action if active, then destroy what configure built."""
        if self.active:
            self._terminal()
        self._destroy_io()
        return _OK

    def on_error(self, state):
        """Back to unconfigured (commanding nothing): the timer-mode thread joined first."""
        self._stop_loop()
        self._destroy_io()
        return _OK

    def _stop_loop(self):
        """Inputs off, the timer-mode thread joined."""
        self.active = False
        if self.loop_thread is not None:
            self._stop.set()
            self.loop_thread.join(timeout=2.0)
            self.loop_thread = None

    def _terminal(self):
        """``_stop_loop``, then ``safety.terminal_action``: ``zero`` ramps the last command to
        zero at the rate limit (one command per control period); ``stop``, shadow or no command
        yet: nothing."""
        self._stop_loop()
        lp = self.loop
        if lp is None or lp.cfg.shadow or lp.cfg.safety.terminal_action != "zero" or lp.state == START:
            return
        dt = 1.0 / lp.cfg.loop.rate_hz
        with lp.lock:
            ramp = ramp_to_zero(lp.limiter, dt)
        for k, tau in enumerate(ramp):
            if k:
                time.sleep(dt)
            self.out.command(tau[lp.cmd_from_model])

    # -------------------------------------------------------------- io
    def _build_io(self):
        lp = self.loop
        mode = lp.qos_mode
        qos_opts = qos_overriding()
        self.out = Outputs(self, lp, qos_opts, self._incompatible)
        self._io += self.out.entities
        self.received = dict.fromkeys(status.INPUTS, 0)
        mono = time.monotonic_ns
        raw = lp.cfg.loop.raw_inputs
        rd = self.raw_reader = msgs.RawReader() if raw else None
        js, wr = (rd.joint_state, rd.wrench_stamped) if raw else (msgs.joint_sample, msgs.wrench_sample)
        used = status.inputs_used(lp.cfg)
        for spec, fn, read in ((T.JOINT_STATES, "on_joint_state", js), (T.MOTOR_STATES, "on_motor_state", js),
                               (T.WRENCH, "on_wrench", wr)):
            if spec.name not in used:
                continue
            self._io.append(self.create_subscription(
                msgs.msg_class(spec), spec.name, self._feeder(spec.name, fn, read, mono),
                msgs.qos_profile(spec, mode, control=True), raw=raw, qos_overriding_options=qos_opts,
                event_callbacks=SubscriptionEventCallbacks(incompatible_qos=self._incompatible(spec.name,
                                                                                               "subscription"))))
        self._io.append(self.create_subscription(
            msgs.msg_class(T.REFERENCE), T.REFERENCE.name,
            lambda m: self.loop.on_reference(msgs.reference_sample(m), mono()),
            msgs.qos_profile(T.REFERENCE, mode, control=True)))
        for srv, fn in (("~/hold", "hold"), ("~/resume", "resume"), ("~/reset_trigger", "reset_trigger"),
                        ("~/tare_wrench", "tare_wrench")):
            self._io.append(self.create_service(Trigger, srv, self._service(fn)))
        self._io.append(self.create_timer(1.0 / lp.cfg.loop.diagnostics_rate, self._publish_diagnostics))
        if lp.cfg.loop.mode == "state_triggered":
            self._io.append(self.create_timer(WATCHDOG_PERIOD, self._watchdog))

    def _destroy_io(self):
        for e in self._io:
            if isinstance(e, Publisher):
                self.destroy_lifecycle_publisher(e)
            elif isinstance(e, Service):
                self.destroy_service(e)
            elif isinstance(e, Timer):
                self.destroy_timer(e)
            else:
                self.destroy_subscription(e)
        self._io = []
        self.loop = None

    def _incompatible(self, topic: str, side: str):
        def cb(info):
            self.get_logger().warn(status.incompatible_qos(
                self.resolve_topic_name(topic), side, getattr(info.last_policy_kind, "name", info.last_policy_kind),
                info.total_count, self.loop.qos_mode if self.loop else "?"), throttle_duration_sec=5.0)
        return cb

    def _feeder(self, topic: str, fn: str, read, mono):
        """A subscription callback: count, and while active: message (or bytes) -> sample ->
        loop -> publish."""
        received = self.received

        def cb(m):
            received[topic] += 1
            if self.active:
                self.out.publish(getattr(self.loop, fn)(read(m), mono()))
        return cb

    def _service(self, fn: str):
        def cb(req, resp):
            resp.message = getattr(self.loop, fn)() if self.loop is not None else "not configured"
            resp.success = not resp.message.startswith(("no valid", "not configured"))
            return resp
        return cb

    def _watchdog(self):
        if self.active and self.context.ok():  # (a timer may still fire while SIGINT shuts rclpy down)
            self.out.retry_unsent()
            self.out.publish(self.loop.watchdog(self.get_clock().now().nanoseconds, time.monotonic_ns()))

    def _timer_loop(self):
        lp = self.loop
        self.rt_status = set_realtime(lp.cfg.loop.fifo_priority, lp.cfg.loop.cpu)
        clock, log = self.get_clock(), self.get_logger()

        def step():
            try:
                self.out.publish(lp.timer_step(clock.now().nanoseconds, time.monotonic_ns()))
            except Exception as e:  # never let the loop thread die silently
                if self.context.ok():  # not shutting down
                    lp.count("loop.exceptions")
                    lp.last_error = f"loop: {type(e).__name__}: {e}"
                    log.error(lp.last_error, throttle_duration_sec=1.0)

        run_on_deadlines(int(round(1e9 / lp.cfg.loop.rate_hz)),
                         lambda: not self._stop.is_set() and self.context.ok(), step, lp.telemetry)

    # -------------------------------------------------------------- status
    def _status(self):
        """The log: new safety transitions (INFO / WARN / ERROR) and, while active, why no
        step runs (throttled WARN)."""
        lp = self.loop
        self._ticks += 1
        if not self.context.ok():
            return
        if lp is None or not self.active:
            if lp is None and self._ticks % round(1.0 / STATUS_PERIOD) == 0:  # 1 Hz while unconfigured
                self._publish_diagnostics()
            return
        with lp.lock:
            lines, self._seen = status.transition_lines(lp, self._seen)
            stall = self._stall.check(lp, self.received, time.monotonic(), self.resolve_topic_name("joint_states"))
        log = self.get_logger()
        for level, text in lines + ([(status.WARN, stall)] if stall else []):
            if level == status.ERROR:  # one call site per severity (rclpy's logger insists)
                log.error(text)
            elif level == status.WARN:
                log.warn(text)
            else:
                log.info(text)

    def _publish_diagnostics(self):
        lc = self.lifecycle_state()
        extra = {"realtime_thread": self.rt_status, "lifecycle": lc}
        inputs = {f"received.{k}": v for k, v in self.received.items()}
        if self.loop is not None and self.raw_reader is not None:
            inputs["raw_fallbacks"] = self.raw_reader.fallbacks
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        for part, level, message, kv in status.diagnostic_parts(self.loop, lc, extra, inputs):
            arr.status.append(DiagnosticStatus(name=f"{self.get_name()}: {part}", hardware_id="umvic_ros", level=level,
                                               message=message,
                                               values=[KeyValue(key=k, value=str(v)) for k, v in kv.items()]))
        self.pub_diag.publish(arr)

    # -------------------------------------------------------------- parameters
    def lifecycle_state(self) -> str:
        """The lifecycle state's label (``unconfigured``, ``inactive``, ``active``, ...)."""
        try:
            return str(self._state_machine.current_state[1])
        except (AttributeError, IndexError, TypeError):  # rclpy keeps it in a private member
            return "unknown"

    def _on_set_parameters(self, params):
        changes = {p.name: from_ros_value(p.value) for p in params
                   if not p.name.startswith(RESERVED_PREFIXES) and p.name != "use_sim_time"}  # rclpy's own
        if not changes:
            return SetParametersResult(successful=True)
        if self.loop is not None:
            reason = self.loop.try_update(changes)
            if reason is not None:
                self.get_logger().warn(f"parameter update refused: {reason}")
                return SetParametersResult(successful=False, reason=reason)
        self.given.update(changes)  # unconfigured: validated as a whole at configure
        return SetParametersResult(successful=True)


def _make_node() -> ControllerNode:
    """The node, configured and activated with ``autostart``; raises SystemExit when that
    configure is refused."""
    node = ControllerNode()
    if node.autostart:
        if node.trigger_configure() != _OK:
            reason = node.refusal
            node.destroy_node()
            raise SystemExit(f"{NODE_NAME}: invalid parameters, not starting: {reason}")
        node.trigger_activate()
    return node


def _finish(node: ControllerNode) -> None:
    node._stop_loop()
    try:  # the loop's own statistics, once at exit (umvic_bench loop reads them), if it ever stepped
        print(f"{NODE_NAME}: {status.exit_line(node.loop, node.received)}", file=sys.stderr, flush=True)
    except Exception:  # noqa: BLE001 - a report at exit must not mask the exit
        pass


def main(args=None) -> int:
    """The ``umvic_controller`` console script (``-h`` / ``--help``: the parameters, from the schema)."""
    if wants_help(sys.argv[1:] if args is None else args):
        print(help_text(NODE_NAME, "\n\n".join(__doc__.split("\n\n")[:2]), descriptors()), end="")
        return 0
    return run_node(_make_node, args, finish=_finish)


__all__ = ["ConfigError", "ControllerNode", "NODE_NAME", "default_params", "main"]

if __name__ == "__main__":
    sys.exit(main())
