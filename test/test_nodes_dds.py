"""Integration over real DDS: sea_arm_sim and umvic_controller as separate processes in lockstep.

The test process is a third participant: it records what the controller receives and sends,
and relays every state topic from the sim to the controller (``joint_states``, ``motor_states``
and ``wrench``, remapped to ``test/...``), adding a scripted push to the wrench and, in the
second run, permuting the joint order and adding joints of other limbs. The relay holds each
message until the controller has matched it: the sim starts once ITS subscribers are matched,
and with the controller reading ``motor_states`` straight from the sim, the relay's match alone
let the first motor state go out before the controller's reader was matched (volatile: lost;
the lockstep run then waited forever for the command of state 0: seen in about one run in
four). Both runs go through
the same relay, so they are comparable step by step (lockstep is deterministic).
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

from nodes_support import JOINTS, NodeSpinner, as_sample, stop

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters, SetParametersAtomically  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from umvic_ros.control.interface import MeasuredState
from umvic_ros.params import build_controller  # noqa: E402
from umvic_ros.control.trajectory import make_trajectory  # noqa: E402
from umvic_ros.model import ArmModel  # noqa: E402
from umvic_ros.runtime import topics as T  # noqa: E402
from umvic_ros.nodes.controller_node import default_params
from umvic_ros.params import flatten, nest
from umvic_ros.runtime.loop import ControlLoop  # noqa: E402
from umvic_ros.nodes.msgs import msg_class, qos_profile, stamp_to_ns  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable
START = np.array([0.0, 0.9, 0.0, 0.8, 0.0, 0.0, 0.0])  # the free world's start pose
# a small homing move: the free world's wrench is the joint-torque estimate, which sees the
# homing accelerations (0.15 rad on e1 in 1 s reached 8.5 N window-averaged: a false contact)
HOME = START + np.array([0.0, -0.05, 0.0, 0.08, 0.0, 0.05, 0.0])
PUSH = (1.6, 1.9)  # s of sim time: 20 N along x added to the wrench the controller sees
PUSH_FORCE = 20.0
T_PARAM = 2.6  # s of sim time after which the parameter updates are sent
DURATION_A = 3.2
DURATION_B = 1.0
STALL_S = 30.0  # s of wall time without a state: the run has stalled
PERM = [6, 2, 0, 5, 1, 3, 4]
EXTRA = ["right_s0", "head_pan", "torso_t0"]

OVERRIDES = {
    "trajectory": {"home": HOME.tolist(), "home_time": 1.0, "settle_time": 0.2,
                   "pattern": ["hold"] * 7},
    "gains": {"ramp_time": 0.3},
    # the push is added to the wrench topic: the topic as the trigger's source, and a contact set
    # that drops K_PJ alone (K_PM at its nominal 200 / 40), so that K_PJ shows the trigger
    "trigger": {"hold_time": 0.1, "wrench_source": "topic", "contact": {"K_PM": [200.0, 40.0], "K_PJ": [50.0, 10.0]}},
    "loop": {"stale_timeout": 5.0},
}


def params_file(tmp: Path) -> Path:
    p = tmp / "controller.yaml"
    p.write_text(yaml.safe_dump({"umvic_controller": {"ros__parameters": OVERRIDES}}))
    return p


def full_params() -> dict:
    flat = flatten(default_params())
    flat.update(flatten(OVERRIDES))
    return nest(flat)


class Harness:
    """Relay + recorder in the test process."""

    def __init__(self, ctx, permute: bool):
        self.spinner = NodeSpinner(ctx, "test_harness")
        self.node = n = self.spinner.node
        q = qos_profile(T.JOINT_STATES, T.LOCKSTEP)
        self.permute = permute
        self.lock = threading.Lock()
        self.rec = {k: [] for k in ("js_in", "ms", "wr_in", "cmd", "gains")}
        self.sim_time = 0.0
        self.n_js = 0
        self.pub_js = n.create_publisher(JointState, "test/joint_states", q)
        self.pub_wr = n.create_publisher(WrenchStamped, "test/wrench", q)
        self.pub_ms = n.create_publisher(JointState, "test/motor_states", q)
        self.queue: list = []
        n.create_subscription(JointState, "joint_states", self._on_js, q)
        n.create_subscription(WrenchStamped, "wrench", self._on_wr, q)
        n.create_subscription(JointState, "motor_states", self._on_ms, q)
        n.create_subscription(JointState, "torque_command_stamped", lambda m: self._keep("cmd", m), q)
        n.create_subscription(JointState, "umvic_controller/gains", lambda m: self._keep("gains", m), q)
        n.create_timer(0.01, self._flush)
        self.spinner.start()

    def wait_progress(self, sim, until=lambda: False, stall_s: float = STALL_S):
        """Wait until the sim exits or ``until()``; fail, saying where the run stopped, when no
        state came for ``stall_s`` s of wall time."""
        last, t_last = -1, time.monotonic()
        while sim.poll() is None and not until():
            if self.n_js != last:
                last, t_last = self.n_js, time.monotonic()
            elif time.monotonic() - t_last > stall_s:
                n = self.node
                with self.lock:
                    stamps = {k: (stamp_to_ns(v[-1].header.stamp) / 1e6 if v else None) for k, v in self.rec.items()}
                graph = {t: (n.count_publishers(t), n.count_subscribers(t)) for t in
                         ("joint_states", "motor_states", "wrench", "test/joint_states", "test/motor_states",
                          "test/wrench", "torque_command_stamped")}
                pytest.fail(f"lockstep run stalled: {self.n_js} states relayed, {len(self.queue)} queued, last "
                            f"stamps (ms of sim time) {stamps}, (publishers, subscribers) seen {graph}")
            time.sleep(0.02)

    def _keep(self, key, m):
        with self.lock:
            self.rec[key].append(m)

    def _send(self, pub, m):
        # hold messages until the controller's subscription is matched (else the first is lost)
        if pub.get_subscription_count() and not self.queue:
            pub.publish(m)
        else:
            self.queue.append((pub, m))

    def _flush(self):
        while self.queue and self.queue[0][0].get_subscription_count():
            pub, m = self.queue.pop(0)
            pub.publish(m)

    def _on_js(self, m):
        self.sim_time = stamp_to_ns(m.header.stamp) * 1e-9
        self.n_js += 1
        if self.permute:
            out = JointState()
            out.header = m.header
            out.name = [m.name[i] for i in PERM] + EXTRA
            for f in ("position", "velocity", "effort"):
                a = list(getattr(m, f))
                setattr(out, f, [a[i] for i in PERM] + [0.5] * len(EXTRA))
            m = out
        self._keep("js_in", m)
        self._send(self.pub_js, m)

    def matched(self) -> bool:
        """The controller has matched each of the relay's publishers."""
        return all(p.get_subscription_count() >= 1 for p in (self.pub_js, self.pub_ms, self.pub_wr))

    def _on_ms(self, m):
        self._keep("ms", m)
        self._send(self.pub_ms, m)

    def _on_wr(self, m):
        t = stamp_to_ns(m.header.stamp) * 1e-9
        if PUSH[0] <= t < PUSH[1]:
            m.wrench.force.x += PUSH_FORCE
        self._keep("wr_in", m)
        self._send(self.pub_wr, m)

    def call(self, srv_type, name, request, timeout=20.0):
        return self.spinner.call(srv_type, name, request, timeout)

    def close(self):
        self.spinner.close()


def double_array(name, values):
    return ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                                                        double_array_value=[float(v) for v in values]))


def start(cmd, log):
    env = dict(os.environ)
    return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)


def run(ctx, tmp: Path, permute: bool, duration: float, with_params: bool):
    """One lockstep run: controller, then the sim once the controller matched the relay."""
    tmp.mkdir(parents=True, exist_ok=True)
    h = Harness(ctx, permute)
    logs = {k: open(tmp / f"{k}.log", "w") for k in ("controller", "sim")}
    ctl = start([PY, "-m", "umvic_ros.nodes.controller_node", "--ros-args",
                 "--params-file", str(params_file(tmp)), "-p", "autostart:=true",
                 "-p", "use_sim_time:=true", "-r", "joint_states:=test/joint_states", "-r", "wrench:=test/wrench",
                 "-r", "motor_states:=test/motor_states"],
                logs["controller"])
    # the relay republishes each state once (volatile): start the sim only when the controller
    # has matched the relay's publishers, or a first state relayed before that is lost and the
    # lockstep sim waits for its command forever (seen under load)
    t_match = time.monotonic()
    while not h.matched() and ctl.poll() is None and time.monotonic() - t_match < 60:
        time.sleep(0.02)
    if not h.matched():
        stop(ctl)
        h.close()
        pytest.fail(f"the controller never matched the relay in 60 s (controller exit {ctl.returncode})")
    sim = start([PY, "-m", "umvic_ros.nodes.sim_node", "--ros-args", "-p", f"duration:={duration}",
                 "-p", "truth_decimation:=0"], logs["sim"])
    out = {"refused": None, "accepted": None, "t_sent": None}
    try:
        t0 = time.monotonic()
        if with_params:
            h.wait_progress(sim, until=lambda: h.sim_time >= T_PARAM)
            out["t_sent"] = h.sim_time
            name = "/umvic_controller/set_parameters_atomically"
            # K_PM = K_PJ = 1 on s1: the hold equilibrium is unstable against gravity (refused)
            bad = SetParametersAtomically.Request(parameters=[
                double_array("gains.K_PM", [200.0, 1.0, 200.0, 200.0, 40.0, 40.0, 40.0]),
                double_array("gains.K_PJ", [300.0, 1.0, 300.0, 300.0, 80.0, 80.0, 80.0])])
            out["refused"] = h.call(SetParametersAtomically, name, bad).result
            good = SetParameters.Request(parameters=[
                double_array("gains.K_PJ", [300.0, 300.0, 300.0, 350.0, 80.0, 80.0, 80.0])])
            out["accepted"] = h.call(SetParameters, "/umvic_controller/set_parameters", good).results[0]
        h.wait_progress(sim)
        out["wall"] = time.monotonic() - t0
        time.sleep(0.3)  # the last messages
    finally:
        stop(sim)
        stop(ctl)
        h.close()
        for f in logs.values():
            f.close()
    out["sim_log"] = (tmp / "sim.log").read_text()
    out["ctl_log"] = (tmp / "controller.log").read_text()
    out["rec"] = h.rec
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory, ros_context):
    pytest.importorskip("mujoco")  # sea_arm_sim: the simulator is optional on a robot PC
    a = run(ros_context, tmp_path_factory.mktemp("run_a"), permute=False, duration=DURATION_A, with_params=True)
    b = run(ros_context, tmp_path_factory.mktemp("run_b"), permute=True, duration=DURATION_B, with_params=False)
    for r in (a, b):
        print(r["sim_log"].strip().splitlines()[-1:] if r["sim_log"].strip() else "(no sim output)")
    return a, b


def by_stamp(msgs):
    return {stamp_to_ns(m.header.stamp): m for m in msgs}


def arrays(m, fields=("position", "velocity", "effort")):
    idx = [list(m.name).index(j) for j in JOINTS]
    return [np.asarray(getattr(m, f))[idx] for f in fields]


@pytest.mark.timeout(300)
def test_lockstep_runs_every_step(runs):
    a, b = runs
    for r, dur in ((a, DURATION_A), (b, DURATION_B)):
        n = int(round(dur / 5e-4))
        assert "steps" in r["sim_log"], r["sim_log"] + r["ctl_log"]
        assert f"{n} steps" in r["sim_log"], r["sim_log"]
        # one stamped command per state, each for its own state
        cmd = by_stamp(r["rec"]["cmd"])
        assert len(cmd) == len(r["rec"]["cmd"]) >= n - 1
        js = {stamp_to_ns(m.header.stamp) for m in r["rec"]["js_in"]}
        assert set(cmd) <= js


@pytest.mark.timeout(300)
def test_free_tracking_converges(runs):
    a, _ = runs
    cmd = sorted(a["rec"]["cmd"], key=lambda m: stamp_to_ns(m.header.stamp))
    t = np.array([stamp_to_ns(m.header.stamp) * 1e-9 for m in cmd])
    q = np.array([arrays(m, ("position",))[0] for m in cmd])
    err = np.abs(q - HOME).max(axis=1)
    assert err[0] > 0.079  # starts 0.08 rad away (e1)
    settled = (t > 1.3) & (t < PUSH[0])
    assert settled.any() and err[settled].max() < 2e-3, err[settled].max()


@pytest.mark.timeout(300)
def test_scripted_push_fires_the_trigger_and_gains_come_back(runs):
    a, _ = runs
    g = sorted(a["rec"]["gains"], key=lambda m: stamp_to_ns(m.header.stamp))
    t = np.array([stamp_to_ns(m.header.stamp) * 1e-9 for m in g])
    names = list(g[0].name)
    e1, w1, s1 = (names.index(f"{j}/K_PJ") for j in ("left_e1", "left_w1", "left_s1"))
    K = np.array([[m.position[e1], m.position[w1], m.position[s1]] for m in g])
    before = (t > 1.0) & (t < PUSH[0])
    np.testing.assert_allclose(K[before], [[300.0, 80.0, 300.0]] * int(before.sum()))
    fired = np.flatnonzero((t >= PUSH[0]) & (K[:, 0] < 299.0))
    assert fired.size, "trigger never fired"
    t_fire = t[fired[0]]
    # 60-sample window: the mean passes 8 N after 25 samples of 20 N (12.5 ms)
    assert PUSH[0] + 0.010 < t_fire < PUSH[0] + 0.015, t_fire
    during = (t > t_fire + 0.001) & (t < PUSH[1])
    np.testing.assert_allclose(K[during, :2], [[50.0, 10.0]] * int(during.sum()))
    assert np.all(K[during, 2] == 300.0)  # s1 untouched
    # restored: window clears ~41 samples after the push, + hold 0.1 s, then a 0.3 s ramp
    restored = (t > PUSH[1] + 0.5) & (t < T_PARAM)
    np.testing.assert_allclose(K[restored, :2], [[300.0, 80.0]] * int(restored.sum()), atol=1e-9)
    rising = t[(t > PUSH[1]) & (np.r_[0.0, np.diff(K[:, 0])] > 0)]
    assert rising.size > 10 and rising[0] > PUSH[1] + 0.1


@pytest.mark.timeout(300)
def test_parameter_service_refuses_unsafe_gains_and_applies_valid_ones(runs):
    a, _ = runs
    bad, good = a["refused"], a["accepted"]
    assert bad is not None and not bad.successful
    assert "hold equilibrium" in bad.reason and "left_s1" in bad.reason, bad.reason
    assert good.successful, good.reason
    g = sorted(a["rec"]["gains"], key=lambda m: stamp_to_ns(m.header.stamp))
    names = list(g[0].name)
    e1 = names.index("left_e1/K_PJ")
    targets = np.array([m.effort[e1] for m in g])
    values = np.array([m.position[e1] for m in g])
    after = np.flatnonzero(targets == 350.0)
    assert after.size, "the accepted K_PJ never reached the law"
    k = after[0]
    assert np.all(targets[:k][-100:] == 300.0)
    # an increase ramps (0.3 s): strictly between old and new for a while, then 350
    assert values[k] < 350.0 and values[-1] == pytest.approx(350.0, abs=1e-9)
    assert np.sum((values[k:] > 300.5) & (values[k:] < 349.5)) > 100
    kpm = names.index("left_s1/K_PM")
    assert all(m.position[kpm] == 200.0 for m in g[-50:])  # the refused update changed nothing


def replay(rec, model, params, until_ns):
    """The recorded controller inputs through an in-process ControlLoop."""
    lp = ControlLoop.from_params(model, params)
    js, ms, wr = by_stamp(rec["js_in"]), by_stamp(rec["ms"]), by_stamp(rec["wr_in"])
    outs = {}
    for s in sorted(js):
        if s > until_ns:
            break
        o = None
        for cb, m in ((lp.on_motor_state, ms.get(s)), (lp.on_wrench, wr.get(s)), (lp.on_joint_state, js[s])):
            if m is not None:
                o = cb(as_sample(m), 0) or o
        if o is not None:
            outs[s] = o
    return outs


@pytest.mark.timeout(300)
def test_published_torque_equals_the_core_output(runs):
    a, _ = runs
    model = ArmModel()
    params = full_params()
    until = int((a["t_sent"] - 0.01) * 1e9)
    outs = replay(a["rec"], model, params, until)
    cmd = by_stamp(a["rec"]["cmd"])
    common = [s for s in sorted(outs) if s in cmd]
    assert len(common) > 0.9 * until / 500_000
    worst = max(float(np.abs(outs[s].tau - np.asarray(cmd[s].effort)).max()) for s in common)
    assert worst <= 1e-9, worst
    # and, before the push, the bare core on the same states (no trigger, no clamp in this run)
    js, ms, wr = by_stamp(a["rec"]["js_in"]), by_stamp(a["rec"]["ms"]), by_stamp(a["rec"]["wr_in"])
    from umvic_ros.params import load_config

    core = build_controller("umvic", model, params)
    lim = np.asarray(model.sea.tau_max)
    worst, n = 0.0, 0
    traj = None
    for s in common:
        t = s * 1e-9
        if t >= PUSH[0]:
            break
        q, dq, _ = arrays(js[s])
        th, dth = arrays(ms[s], ("position", "velocity"))
        w = wr[s].wrench
        st = MeasuredState(q, dq, th, dth, np.array([w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y,
                                                     w.torque.z]))
        if traj is None:
            core.reset(t, st)
            traj = make_trajectory(load_config(params, model).trajectory, model, q, t, check="homing")
        tau = core.step(t, st, traj.sample(t)).tau
        worst = max(worst, float(np.abs(np.clip(tau, -lim, lim) - np.asarray(cmd[s].effort)).max()))
        n += 1
    assert n > 3000 and worst <= 1e-9, (n, worst)


@pytest.mark.timeout(300)
def test_permuted_and_extra_joint_names_give_the_same_torques(runs):
    a, b = runs
    ca, cb = by_stamp(a["rec"]["cmd"]), by_stamp(b["rec"]["cmd"])
    common = sorted(set(ca) & set(cb))
    assert len(common) >= DURATION_B / 5e-4 - 1
    assert list(b["rec"]["js_in"][0].name[-3:]) == EXTRA
    for s in common:
        assert list(ca[s].effort) == list(cb[s].effort), s * 1e-9


@pytest.mark.timeout(120)
@pytest.mark.parametrize("section, reason", [
    ({"gains": {"K_PJ": [300.0, 300.0, 300.0, -1.0, 80.0, 80.0, 80.0]}}, "gains.K_PJ of left_e1"),
    ({"trigger": {"forse_threshold": 3.0}}, "forse_threshold"),
])
def test_controller_refuses_to_start_on_an_invalid_file(tmp_path, ros_domain, section, reason):
    f = tmp_path / "bad.yaml"
    f.write_text(yaml.safe_dump({"umvic_controller": {"ros__parameters": section}}))
    r = subprocess.run([PY, "-m", "umvic_ros.nodes.controller_node", "--ros-args", "--params-file", str(f),
                        "-p", "autostart:=true"],
                       cwd=ROOT, capture_output=True, text=True, timeout=100)
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert "not starting" in r.stderr and reason in r.stderr, r.stderr[-2000:]
