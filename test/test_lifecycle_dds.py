"""The managed controller node over DDS, driven through its lifecycle services only.

A node process started without autostart; the test process is the robot driver (a resting arm
published at 500 Hz, wall-clock stamps) and the operator (``~/change_state``, ``~/get_state``,
``~/set_parameters``). Checked: configure refuses an invalid set (ERROR with the key, stays
unconfigured) and accepts it once fixed with a parameter set; inactive commands nothing;
activate commands from the measured pose (the first command is bit-identical to a fresh loop's
on that state); deactivate ramps the command to zero within the rate limit (``zero``) or stops
(``stop``); cleanup removes the command publisher; shutdown finalizes. The transitions seen on
``~/transition_event`` are printed (``pytest -s``) and compared with the sequence requested.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from nodes_support import HOME, FakeDriver, NodeSpinner, stop
from plant import SpongPlant

rclpy = pytest.importorskip("rclpy")

from lifecycle_msgs.msg import TransitionEvent  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from umvic_ros.model import ArmModel  # noqa: E402
from umvic_ros.nodes.controller_node import default_params  # noqa: E402
from umvic_ros.nodes.msgs import joint_sample, qos_profile, stamp_to_ns, wrench_sample  # noqa: E402
from umvic_ros.params import flatten, nest  # noqa: E402
from umvic_ros.runtime import topics as T  # noqa: E402
from umvic_ros.runtime.loop import ControlLoop  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable
NODE = "/umvic_controller"
RATE_MAX = 2000.0  # Nm/s: 1 Nm per 0.5 ms step, so the ramp to zero takes tens of commands
#: the state each transition ends in when it succeeds
GOAL = {"configure": "inactive", "activate": "active", "deactivate": "inactive", "cleanup": "unconfigured",
        "shutdown": "finalized"}
BAD_K_PJ = [300.0, 300.0, 300.0, -1.0, 80.0, 80.0, 80.0]
# a stale timeout far above any pause of the test's driver thread under load: no watchdog output
OVERRIDES = {"trajectory": {"home": HOME.tolist(), "pattern": ["hold"] * 7},
             "safety": {"torque_rate_max": RATE_MAX}, "gains": {"K_PJ": BAD_K_PJ}, "loop": {"stale_timeout": 5.0}}


def double_array(name, values):
    return ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                                                        double_array_value=[float(v) for v in values]))


def string(name, value):
    return ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value))


class Operator:
    """The test's node: driver, command and transition recorder, lifecycle client."""

    def __init__(self, ctx, model):
        self.spinner = NodeSpinner(ctx, "test_operator")
        n = self.node = self.spinner.node
        self.lock = threading.Lock()
        self.cmd: list[tuple[float, np.ndarray]] = []  # (receive wall time, torques)
        self.stamped: list[JointState] = []
        self.events: list[tuple[str, str]] = []
        q = qos_profile(T.TORQUE_COMMAND, T.LOCKSTEP)
        n.create_subscription(Float64MultiArray, "torque_command", self._on_cmd, q)
        n.create_subscription(JointState, "torque_command_stamped", self._on_stamped, q)
        n.create_subscription(TransitionEvent, f"{NODE}/transition_event", self._on_event, 10)
        self.driver = FakeDriver(n, SpongPlant(model).at_rest(HOME), model.sea.K, qos=qos_profile(T.JOINT_STATES,
                                                                                              T.LOCKSTEP))
        self.spinner.start()
        self.driver.start()

    def _on_cmd(self, m):
        with self.lock:
            self.cmd.append((time.monotonic(), np.array(m.data)))

    def _on_stamped(self, m):
        with self.lock:
            self.stamped.append(m)

    def _on_event(self, m):
        with self.lock:
            self.events.append((m.start_state.label, m.goal_state.label))

    def call(self, srv_type, name, request, timeout=30.0):
        return self.spinner.call(srv_type, name, request, timeout)

    def change(self, label: str) -> bool:
        """Request a transition (sent once: a transition is not repeatable). If its answer is
        lost, its outcome is read back from ~/get_state."""
        req = ChangeState.Request()
        req.transition.label = label
        try:
            return self.spinner.call(ChangeState, f"{NODE}/change_state", req, timeout=15.0, resend=None).success
        except AssertionError:
            return self.state() == GOAL[label]

    def state(self) -> str:
        return self.call(GetState, f"{NODE}/get_state", GetState.Request()).current_state.label

    def n_cmd(self) -> int:
        with self.lock:
            return len(self.cmd)

    def wait(self, cond, timeout: float, what: str):
        t0 = time.monotonic()
        while not cond():
            assert time.monotonic() - t0 < timeout, f"no {what} in {timeout} s"
            time.sleep(0.01)

    def close(self):
        self.driver.stop()
        self.spinner.close()


def first_command_of_a_fresh_loop(model, params, stamp_ns, x) -> np.ndarray:
    """What a new ControlLoop with ``params`` commands on its first state (stamp, plant state):
    the law started from that measured pose."""
    from nodes_support import state_msgs

    loop = ControlLoop.from_params(model, params, use_sim_time=False)
    js, ms, ws = state_msgs(stamp_ns, x, model.sea.K)
    loop.on_motor_state(joint_sample(ms), 0)
    loop.on_wrench(wrench_sample(ws), 0)
    out = loop.on_joint_state(joint_sample(js), 0)
    assert out is not None and out.publish
    return out.tau


@pytest.mark.timeout(240)
def test_lifecycle_transitions_through_the_services(ros_context, tmp_path):
    model = ArmModel()
    f = tmp_path / "controller.yaml"
    f.write_text(yaml.safe_dump({"umvic_controller": {"ros__parameters": OVERRIDES}}))
    log_path = tmp_path / "controller.log"
    op = Operator(ros_context, model)
    log = open(log_path, "w")
    ctl = subprocess.Popen([PY, "-m", "umvic_ros.nodes.controller_node", "--ros-args", "--params-file", str(f)],
                           cwd=ROOT, env=dict(os.environ), stdout=log, stderr=subprocess.STDOUT)
    try:
        assert op.state() == "unconfigured"
        assert op.node.count_publishers("/torque_command") == 0
        # configure refuses the negative K_PJ: logged at ERROR with the key, still unconfigured
        assert op.change("configure") is False
        assert op.state() == "unconfigured"
        text = log_path.read_text()
        assert "[ERROR]" in text and "configure refused: gains.K_PJ of left_e1" in text, text[-2000:]
        # fixed with a parameter set, configure passes
        good = [300.0, 300.0, 300.0, 300.0, 80.0, 80.0, 80.0]
        res = op.call(SetParameters, f"{NODE}/set_parameters",
                      SetParameters.Request(parameters=[double_array("gains.K_PJ", good)])).results[0]
        assert res.successful, res.reason
        assert op.change("configure") and op.state() == "inactive"
        op.wait(lambda: op.node.count_publishers("/torque_command") == 1, 10.0, "command publisher")
        time.sleep(0.5)  # inactive: the states flow, nothing is commanded
        assert op.n_cmd() == 0
        assert "configured: robot:" in log_path.read_text()

        params = nest({**flatten(default_params()), **flatten(OVERRIDES), "gains.K_PJ": good})
        ramps = 0  # torque_command messages without a stamped twin so far: the deactivation ramps
        for round_ in range(2):  # activate twice: each activation starts afresh from the measured pose
            with op.lock:
                s0 = len(op.stamped)
            assert op.change("activate") and op.state() == "active"
            op.wait(lambda: len(op.stamped) >= s0 + 200, 20.0, "200 commands after activate")
            with op.lock:
                first = op.stamped[s0]
            stamp = stamp_to_ns(first.header.stamp)
            with op.driver.lock:
                x = op.driver.sent[stamp]
            expect = first_command_of_a_fresh_loop(model, params, stamp, x)
            assert np.abs(expect).max() > 1.0  # it holds the arm against gravity
            assert list(first.effort) == expect.tolist(), (round_, list(first.effort), expect.tolist())
            assert op.change("deactivate") and op.state() == "inactive"
            time.sleep(0.5)  # inactive: nothing more after the ramp
            with op.lock:
                cmd = [c for _, c in op.cmd]
                last_active = np.array(op.stamped[-1].effort)
                r = len(cmd) - len(op.stamped) - ramps
            ramps += r  # every command of a step has its stamped twin: the others are the ramp
            ramp = np.array(cmd[len(cmd) - r:])
            assert np.array_equal(cmd[len(cmd) - r - 1], last_active)  # it follows the last step's command
            assert np.all(ramp[-1] == 0.0), ramp[-1]  # terminal_action zero
            steps = np.abs(np.diff(np.vstack([last_active, ramp]), axis=0)).max(axis=1)
            assert steps.max() <= RATE_MAX * 5e-4 + 1e-9, steps.max()  # rate limited all the way down
            assert r >= np.abs(last_active).max() / (RATE_MAX * 5e-4), r  # a ramp, not a jump
        # terminal_action stop: deactivate publishes nothing more
        res = op.call(SetParameters, f"{NODE}/set_parameters",
                      SetParameters.Request(parameters=[string("safety.terminal_action", "stop")])).results[0]
        assert res.successful, res.reason
        with op.lock:
            s0 = len(op.stamped)
        assert op.change("activate")
        op.wait(lambda: len(op.stamped) >= s0 + 100, 20.0, "commands after the third activate")
        assert op.change("deactivate")
        time.sleep(0.5)
        with op.lock:
            assert len(op.cmd) - len(op.stamped) == ramps  # no ramp: every command has its stamped twin
        assert op.change("cleanup") and op.state() == "unconfigured"
        op.wait(lambda: op.node.count_publishers("/torque_command") == 0, 10.0, "command publisher gone")
        assert op.change("shutdown") and op.state() == "finalized"
        time.sleep(0.3)
        with op.lock:
            events = list(op.events)
        print("\ntransitions seen on /umvic_controller/transition_event:")
        for a, b in events:
            print(f"  {a} -> {b}")
        expected = [("unconfigured", "configuring"), ("configuring", "unconfigured"),
                    ("unconfigured", "configuring"), ("configuring", "inactive")] + \
            [("inactive", "activating"), ("activating", "active"),
             ("active", "deactivating"), ("deactivating", "inactive")] * 3 + \
            [("inactive", "cleaningup"), ("cleaningup", "unconfigured"),
             ("unconfigured", "shuttingdown"), ("shuttingdown", "finalized")]
        assert events == expected
    finally:
        stop(ctl)
        log.close()
        op.close()
