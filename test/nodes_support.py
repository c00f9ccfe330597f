"""Helpers for the node tests: messages from a plant state, a per-process ROS domain, processes,
a test-side node and driver, the console scripts of setup.py."""

from __future__ import annotations

import subprocess
import threading

import numpy as np
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState

from umvic_ros.params import set_dotted
from umvic_ros.nodes.msgs import fill_joint_state, joint_sample, reference_sample, set_stamp_ns, wrench_fill, wrench_sample

JOINTS = ("left_s0", "left_s1", "left_e0", "left_e1", "left_w0", "left_w1", "left_w2")
HOME = np.array([0.0, 0.3, 0.0, 1.7, 0.0, 0.3, 0.0])


def short_params(base: dict, **over) -> dict:
    """config/umvic.yaml with a short trajectory (homing 1 s, settle 0.5 s, then the pattern)."""
    import copy

    p = copy.deepcopy(base)
    p["trajectory"].update({"home_time": 1.0, "settle_time": 0.5, "fade_in": 0.5})
    p.setdefault("loop", {})["stale_timeout"] = 5.0
    for k, v in over.items():
        set_dotted(p, k, v)
    return p


def state_msgs(stamp_ns, x, K, wrench=None, names=JOINTS, order=None, extra=None):
    """(joint_states, motor_states, wrench) messages of plant state x (model order)."""
    idx = np.arange(len(JOINTS)) if order is None else np.asarray(order)
    nm = [names[i] for i in idx]
    q, dq, th, dth = x.q[idx], x.dq[idx], x.theta[idx], x.dtheta[idx]
    tau_s = (K * (x.theta - x.q))[idx]
    if extra:
        nm = nm + list(extra)
        pad = [0.123] * len(extra)
        q, dq, th, dth, tau_s = (np.r_[a, pad] for a in (q, dq, th, dth, tau_s))
    js, ms, ws = JointState(), JointState(), WrenchStamped()
    for m in (js, ms, ws):
        set_stamp_ns(m.header.stamp, stamp_ns)
    fill_joint_state(js, nm, q, dq, tau_s)
    fill_joint_state(ms, nm, th, dth, np.zeros(len(nm)))
    wrench_fill(ws, np.zeros(6) if wrench is None else wrench)
    return js, ms, ws


def as_sample(msg):
    """A JointState, WrenchStamped or JointTrajectory message as the runtime's sample (nodes/msgs.py)."""
    kind = type(msg).__name__
    if kind == "WrenchStamped":
        return wrench_sample(msg)
    if kind == "JointTrajectory":
        return reference_sample(msg)
    return joint_sample(msg)


def feed(loop, js, ms, ws, recv_ns=0):
    """Deliver one state set (messages, as samples); returns the Output of the state-triggered step."""
    outs = [loop.on_joint_state(joint_sample(js), recv_ns), loop.on_motor_state(joint_sample(ms), recv_ns),
            loop.on_wrench(wrench_sample(ws), recv_ns)]
    outs = [o for o in outs if o is not None]
    assert len(outs) <= 1
    return outs[0] if outs else None


def stop(p: subprocess.Popen) -> None:
    """Terminate a node process (SIGTERM, then SIGKILL after 5 s) and reap it."""
    if p.poll() is None:
        p.terminate()
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


class NodeSpinner:
    """A test-side node in the process's one Context (fixture ``ros_context``), spun by a
    SingleThreadedExecutor in a thread; ``close()`` destroys the node and leaves the Context."""

    def __init__(self, ctx, name: str):
        import rclpy

        self.ctx = ctx
        self.node = rclpy.create_node(name, context=ctx)
        self.ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self._clients: dict = {}
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, name=f"{name}_spin", daemon=True)

    def start(self) -> "NodeSpinner":
        self.thread.start()
        return self

    def _spin(self) -> None:
        while not self._stop.is_set() and self.ctx.ok():
            self.ex.spin_once(timeout_sec=0.05)

    def call(self, srv_type, name: str, request, timeout: float = 20.0, resend: float | None = 5.0):
        """Call service ``name`` from this node (spun by its thread) and return the response;
        fails the test when the service is not there or does not answer within ``timeout`` s.
        The client is kept for later calls. ``resend``: send the request again after this many
        s without an answer (None: never; only for requests that may be repeated): a server
        that has not yet matched a new client's reply reader drops the reply (seen under load)."""
        import time

        key = (srv_type, name)
        cli = self._clients.get(key)
        if cli is None:
            cli = self._clients[key] = self.node.create_client(srv_type, name)
        assert cli.wait_for_service(timeout_sec=timeout), f"service {name} not available"
        t0 = time.monotonic()
        while True:
            fut, sent = cli.call_async(request), time.monotonic()
            while not fut.done() and time.monotonic() - t0 < timeout and \
                    (resend is None or time.monotonic() - sent < resend):
                time.sleep(0.01)
            if fut.done():
                return fut.result()
            cli.remove_pending_request(fut)
            assert time.monotonic() - t0 < timeout, f"service {name}: no answer in {timeout} s"

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=5.0)
        self.ex.remove_node(self.node)
        self.ex.shutdown(timeout_sec=1.0)
        self.node.destroy_node()


class FakeDriver:
    """A robot driver stand-in in the test process: publishes the state ``x`` (a PlantState, model
    order, names ``names``) at ``rate_hz`` of wall time, stamped with the wall clock, from its own
    thread: joint_states always, motor_states and wrench unless ``joint_states_only``.
    ``wrench_offset_ns`` shifts the wrench stamp (a driver that stamps its topics separately);
    ``qos``: the publishers' rclpy QoS. Every published state is kept in ``sent`` (stamp_ns -> x)."""

    def __init__(self, node, x, K, names=JOINTS, rate_hz=500.0, qos=None, joint_states_only=False,
                 wrench_offset_ns=0, prefix=""):
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        qos = qos or QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.node, self.x, self.K, self.names = node, x, np.asarray(K), tuple(names)
        self.period = 1.0 / rate_hz
        self.only_js, self.offset = joint_states_only, int(wrench_offset_ns)
        self.pub_js = node.create_publisher(JointState, prefix + "joint_states", qos)
        self.pub_ms = None if joint_states_only else node.create_publisher(JointState, prefix + "motor_states", qos)
        self.pub_wr = None if joint_states_only else node.create_publisher(WrenchStamped, prefix + "wrench", qos)
        self.sent: dict[int, object] = {}
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="fake_driver", daemon=True)

    def start(self) -> "FakeDriver":
        self.thread.start()
        return self

    def _run(self):
        import time

        nxt = time.monotonic()
        while not self._stop.is_set():
            stamp = time.time_ns()
            with self.lock:
                x = self.x
                self.sent[stamp] = x
            js, ms, ws = state_msgs(stamp, x, self.K, names=self.names, order=np.arange(len(self.names)))
            if not self.only_js:
                set_stamp_ns(ws.header.stamp, stamp + self.offset)
                self.pub_ms.publish(ms)
                self.pub_wr.publish(ws)
            self.pub_js.publish(js)
            nxt += self.period
            time.sleep(max(nxt - time.monotonic(), 0.0))

    def stop(self):
        self._stop.set()
        self.thread.join(timeout=5.0)


def console_scripts() -> dict[str, str]:
    """setup.py's console scripts, name -> 'module:function', read without running setuptools."""
    import ast
    from pathlib import Path

    tree = ast.parse((Path(__file__).resolve().parents[1] / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for k, v in zip(node.keys, node.values):
                if isinstance(k, ast.Constant) and k.value == "console_scripts":
                    return dict((s.split("=")[0].strip(), s.split("=")[1].strip()) for s in ast.literal_eval(v))
    raise AssertionError("no console_scripts in setup.py")
