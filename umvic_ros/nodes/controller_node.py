"""``umvic_controller``: the UMVIC controller (or a baseline) as a ROS 2 node.

    ros2 run umvic_ros umvic_controller --ros-args --params-file config/umvic.yaml
    .venv/bin/umvic_controller --ros-args -p use_sim_time:=true -p loop.mode:=timer

The node is a thin wrapper: it declares the parameters of ``umvic_ros/params/schema.yaml``,
turns messages into samples (``nodes/msgs.py``), hands them to the ROS-free
``runtime.loop.ControlLoop`` and publishes what it returns. Topic names, types and QoS:
``umvic_ros/runtime/topics.py``.

Inputs (relative names, remappable): ``joint_states`` (link q, q'; effort = K (th - q)),
``motor_states`` (th, th'; unless ``motor_state_source: spring_torque``), ``wrench``
(WrenchStamped, for the contact trigger), ``reference`` (JointTrajectory, optional).

Outputs: ``torque_command_stamped`` (JointState: effort = the torques, position/velocity = the
q, q' used, stamp = the state's) then ``torque_command`` (Float64MultiArray, ``joints`` order);
the signals ``~/q_d ~/theta_d ~/tau_pss ~/gains ~/energy ~/contact ~/timing ~/tau`` every
``loop.signal_decimation``-th step; ``/diagnostics`` at ``loop.diagnostics_rate`` Hz.

Services (std_srvs/Trigger): ``~/hold``, ``~/resume``, ``~/reset_trigger``, ``~/tare_wrench``.

Modes: ``loop.mode: state_triggered`` steps in the executor's callbacks, one step per state, with
a staleness watchdog every ``WATCHDOG_PERIOD``; ``timer`` runs its own thread on absolute
deadlines at ``loop.rate_hz``. ``loop.fifo_priority`` / ``loop.cpu`` set up the thread that
computes the steps. Runtime parameter updates are validated by the loader and refused with the
reason (``runtime.loop.ControlLoop.try_update``).
"""

from __future__ import annotations

import json
import sys
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from std_srvs.srv import Trigger

from umvic_ros.model import ArmModel
from umvic_ros.nodes import msgs
from umvic_ros.nodes.declare import from_ros_value, ros_parameter
from umvic_ros.nodes.spin import run_node, set_realtime, spin_until_shutdown
from umvic_ros.params.loader import ConfigError, flatten, load_config, load_params_file, nest
from umvic_ros.params.schema import descriptors
from umvic_ros.paths import config_path
from umvic_ros.runtime import topics as T
from umvic_ros.runtime.loop import WATCHDOG_PERIOD, ControlLoop, Output
from umvic_ros.runtime.safety import HOLD, TERMINAL

NODE_NAME = "umvic_controller"


def default_params() -> dict:
    """config/umvic.yaml of the package (the defaults a parameter file overrides), if present."""
    try:
        p = config_path("umvic.yaml")
    except FileNotFoundError:
        return {}
    return load_params_file(p) if p.exists() else {}


class ControllerNode(Node):
    """The controller node (module docstring). Raises SystemExit on invalid parameters."""

    def __init__(self, **node_kwargs):
        """Declare the parameters, build the loop, create the publishers, subscriptions, services
        (``node_kwargs``: rclpy Node keywords, e.g. ``context``)."""
        super().__init__(NODE_NAME, automatically_declare_parameters_from_overrides=False, **node_kwargs)
        overrides = {n: from_ros_value(p.value) for n, p in self._parameter_overrides.items()}
        use_sim_time = bool(overrides.pop("use_sim_time", False))
        base = flatten(default_params())
        base.update(overrides)
        self.model = ArmModel()
        try:
            cfg = load_config(nest(base), self.model)
            self.loop = ControlLoop(self.model, cfg, use_sim_time=use_sim_time)
        except (ValueError, KeyError, TypeError) as e:
            raise SystemExit(f"{NODE_NAME}: invalid parameters, not starting: {e}") from None
        given = cfg.flat
        for d in descriptors(self.model.n):
            self._parameter_overrides.pop(d.name, None)
            self.declare_parameter(d.name, *ros_parameter(d, given.get(d.name, d.default)))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.rt_status = "not requested"
        self._build_io()

    # -------------------------------------------------------------- io
    def _build_io(self):
        lp = self.loop
        mode = self.io_mode = lp.qos_mode
        pub = lambda spec: self.create_publisher(msgs.msg_class(spec), spec.name, msgs.qos_profile(spec, mode))  # noqa: E731
        self.pub_cmd = pub(T.TORQUE_COMMAND)
        self.pub_cmd_stamped = pub(T.TORQUE_COMMAND_STAMPED)
        self.pub_sig = {s.name[2:]: pub(s) for s in T.CONTROLLER_SIGNALS}
        self.pub_diag = pub(T.DIAGNOSTICS)
        self.JointState = msgs.msg_class(T.JOINT_STATE)
        self._zeros = np.zeros(len(lp.joints))
        self._msg_cmd = msgs.msg_class(T.FLOAT64_ARRAY)()
        self._msg_stamped = msgs.fill_joint_state(self.JointState(), lp.joints)
        self._sig_msgs: dict = {}
        self._gain_names: dict = {}
        qos = lambda spec: msgs.qos_profile(spec, mode, control=True)  # noqa: E731
        mono = time.monotonic_ns
        inputs = ((T.JOINT_STATES, lp.on_joint_state), (T.MOTOR_STATES, lp.on_motor_state), (T.WRENCH, lp.on_wrench))
        if lp.cfg.loop.raw_inputs:  # CDR bytes, read by RawReader
            rd = self.raw_reader = msgs.RawReader()
            read = {T.JOINT_STATES: rd.joint_state, T.MOTOR_STATES: rd.joint_state, T.WRENCH: rd.wrench_stamped}
            for spec, feed in inputs:
                self.create_subscription(msgs.msg_class(spec), spec.name, self._feeder(feed, read[spec], mono),
                                         qos(spec), raw=True)
        else:
            self.raw_reader = None
            read = {T.JOINT_STATES: msgs.joint_sample, T.MOTOR_STATES: msgs.joint_sample, T.WRENCH: msgs.wrench_sample}
            for spec, feed in inputs:
                self.create_subscription(msgs.msg_class(spec), spec.name, self._feeder(feed, read[spec], mono),
                                         qos(spec))
        self.create_subscription(msgs.msg_class(T.REFERENCE), T.REFERENCE.name,
                                 lambda m: lp.on_reference(msgs.reference_sample(m), mono()), qos(T.REFERENCE))
        for srv, fn in (("~/hold", lp.hold), ("~/resume", lp.resume), ("~/reset_trigger", lp.reset_trigger),
                        ("~/tare_wrench", lp.tare_wrench)):
            self.create_service(Trigger, srv, self._service(fn))
        self.create_timer(1.0 / lp.cfg.loop.diagnostics_rate, self._publish_diagnostics)
        self._stop = threading.Event()
        self.loop_thread = None
        if lp.cfg.loop.mode == "state_triggered":
            self.create_timer(WATCHDOG_PERIOD, self._watchdog)
        else:
            self.loop_thread = threading.Thread(target=self._timer_loop, name="umvic_loop", daemon=True)

    def _feeder(self, feed, read, mono):
        """A subscription callback: message (or bytes) -> sample -> loop -> publish."""
        publish = self._publish

        def cb(m):
            publish(feed(read(m), mono()))
        return cb

    def start(self):
        """Start the timer-mode loop thread (no-op in state-triggered mode)."""
        if self.loop_thread is not None:
            self.loop_thread.start()

    def stop(self):
        """Stop the timer-mode loop thread."""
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
        tel = lp.telemetry
        self.rt_status = set_realtime(lp.cfg.loop.fifo_priority, lp.cfg.loop.cpu)
        period = int(round(1e9 / lp.cfg.loop.rate_hz))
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
            tel.cycles += 1
            try:
                self._publish(lp.timer_step(clock.now().nanoseconds, time.monotonic_ns()))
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
                tel.missed += int(missed)
                deadline += missed * period

    # -------------------------------------------------------------- publishing
    def _publish(self, out: Output | None):
        """Publish one step's output into the messages built once (rclpy copies on publish)."""
        if out is None:
            return
        if out.publish:
            if out.stamped:  # first: the simulator steps on this one
                js = self._msg_stamped
                msgs.set_stamp_ns(js.header.stamp, out.stamp_ns)
                idx = self.loop.cmd_from_model
                msgs.set_joint_arrays(js, self._zeros if out.q is None else out.q[idx],
                                      self._zeros if out.dq is None else out.dq[idx], out.tau)
                self.pub_cmd_stamped.publish(js)
            m = self._msg_cmd
            m.data = msgs.f64_array(out.tau)
            self.pub_cmd.publish(m)
            self.loop.prepare_next(out.stamp_ns)  # the next state's reference part, while the sim steps
        if out.signals:
            self._publish_signals(out)

    def _signal_msg(self, key: str, names):
        m = self._sig_msgs.get(key)
        if m is None or m[0] != names:
            m = self._sig_msgs[key] = (names, msgs.fill_joint_state(self.JointState(), names))
        return m[1]

    def _publish_signals(self, out: Output):
        s = out.signals
        idx = self.loop.cmd_from_model
        names = self.loop.joints
        st = out.stamp_ns

        def send(key, names, p, v, e):
            m = self._signal_msg(key, names)
            msgs.set_stamp_ns(m.header.stamp, st)
            msgs.set_joint_arrays(m, p, v, e)
            self.pub_sig[key].publish(m)

        for key in ("q_d", "theta_d", "tau_pss", "tau"):
            if key in s:
                p, v, e = s[key]
                send(key, names, p[idx], v[idx], e[idx])
        if "gains" in s:
            gn = self._gain_names.get(names)
            if gn is None:
                gn = self._gain_names[names] = [f"{j}/{g}" for g in T.GAIN_NAMES for j in names]
            send("gains", gn, *[np.concatenate([x[i][idx] for x in s["gains"]]) for i in range(3)])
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
        reason = self.loop.try_update({p.name: from_ros_value(p.value) for p in params})
        if reason is not None:
            self.get_logger().warn(f"parameter update refused: {reason}")
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)


def _run(node: ControllerNode, executor) -> None:
    lp = node.loop.cfg.loop
    if lp.mode == "state_triggered" and (lp.fifo_priority > 0 or lp.cpu >= 0):
        # the steps run in the executor's callbacks: this thread gets the loop's set-up
        node.rt_status = "executor: " + set_realtime(lp.fifo_priority, lp.cpu)
        print(f"{NODE_NAME}: realtime {node.rt_status}", file=sys.stderr, flush=True)
    node.start()
    spin_until_shutdown(executor)


def _finish(node: ControllerNode) -> None:
    node.stop()
    try:  # the loop's own statistics, once at exit (umvic_bench loop reads them)
        print(f"{NODE_NAME}: loop {json.dumps(node.loop.diagnostics()['loop'], sort_keys=True)}",
              file=sys.stderr, flush=True)
    except Exception:  # noqa: BLE001 - a report at exit must not mask the exit
        pass


def main(args=None) -> int:
    """The ``umvic_controller`` console script."""
    return run_node(ControllerNode, args, run=_run, finish=_finish)


__all__ = ["ConfigError", "ControllerNode", "NODE_NAME", "default_params", "main"]

if __name__ == "__main__":
    sys.exit(main())
