"""The controller runs any serial SEA arm its parameters describe, not only Baxter's left arm.

The second arm is a 3-joint SEA arm written for the test (test/data/sea3_arm.urdf and
sea3_arm.yaml: a yaw joint and two pitch joints, other masses, stiffnesses and limits).

* In process: the ControlLoop built from ``urdf_file`` / ``sea_params_file`` / ``joints``
  brings the arm, simulated by the reference integrator (test/plant.py, the same URDF), from a
  resting pose to its homing pose and holds it there.
* A whole-robot description (Baxter's left arm plus a copy as a right arm, given as the
  ``robot_description`` string) reduced to the left joints has exactly the left arm's gravity.
* Over DDS: the umvic_controller process on that arm, in lockstep with the same plant in the
  test process, commands bit-identically to the in-process loop on the same states.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from plant import SpongPlant
from umvic_ros.model import ArmModel
from umvic_ros.nodes.msgs import joint_sample, wrench_sample
from umvic_ros.params import ConfigError, nest
from umvic_ros.params.robot import over_base, robot_model
from umvic_ros.paths import urdf_path
from umvic_ros.runtime.loop import ControlLoop

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(__file__).resolve().parent / "data"
JOINTS = ["a1", "a2", "a3"]
Q0 = np.array([0.3, 0.2, 0.6])  # resting pose at start
HOME = np.array([0.0, 0.5, 0.9])  # rad, the homing target
PARAMS = {
    "urdf_file": str(DATA / "sea3_arm.urdf"),
    "sea_params_file": str(DATA / "sea3_arm.yaml"),
    "joints": JOINTS,
    "gains": {"K_PM": [150.0, 150.0, 30.0], "K_DM": [8.0, 8.0, 1.5], "K_PJ": [250.0, 250.0, 60.0],
              "K_DJ": [4.0, 4.0, 0.8], "ramp_time": 0.3},
    "umvic": {"p_d": [8.0, 8.0, 2.4]},
    "trigger": {"joints": ["a3"], "K_PJ_contact": [20.0]},
    "trajectory": {"home": HOME.tolist(), "home_time": 1.0, "settle_time": 0.2, "pattern": ["hold"] * 3,
                   "gravity_budget_joint": "a2", "gravity_budget": 30.0},
    "loop": {"stale_timeout": 5.0, "require_wrench": False},
}


@pytest.fixture(scope="module")
def arm():
    model, where = robot_model(PARAMS)
    assert model.joint_names == tuple(JOINTS) and "sea3_arm.urdf" in where
    return model


def _states(model, x, stamp_ns):
    from nodes_support import state_msgs

    return state_msgs(stamp_ns, x, model.sea.K, names=JOINTS, order=np.arange(3))


def run_in_process(model, steps: int):
    """The loop on the plant in lockstep: (stamps, states, commands)."""
    plant = SpongPlant(model, substeps=2)  # h = 0.25 ms against sqrt(K / J) = 115 rad/s on a3
    x = plant.at_rest(Q0)
    loop = ControlLoop.from_params(model, PARAMS, use_sim_time=True)
    rec = []
    for k in range(steps):
        js, ms, ws = _states(model, x, k * 500_000)
        loop.on_motor_state(joint_sample(ms), 0)
        loop.on_wrench(wrench_sample(ws), 0)
        out = loop.on_joint_state(joint_sample(js), 0)
        assert out is not None and out.publish, (k, loop.last_error)
        rec.append((x, out.tau.copy()))
        x = plant.step(x, out.tau)
    return loop, rec, x


def test_the_loop_homes_and_holds_a_3_joint_arm(arm):
    loop, rec, x = run_in_process(arm, 6000)  # 1 s homing, 0.2 s settle, then hold: 3 s
    tau = np.array([t for _, t in rec])
    assert np.isfinite(tau).all()
    assert (np.abs(tau) <= arm.sea.tau_max + 1e-12).all()
    mid = np.abs(rec[2000][0].q - HOME)  # 1 s: the homing move has arrived
    assert mid.max() < 6e-3, mid
    err = np.abs(x.q - HOME)
    assert err.max() < 2e-5, err  # rad: settled at home (measured 6e-6 at 3 s)
    assert np.abs(x.dq).max() < 1e-3, x.dq  # rad/s: at rest
    # at rest the motors carry this arm's gravity through its springs: tau = K (th - q) = g(q)
    np.testing.assert_allclose(tau[-1], arm.gravity(x.q), atol=0.01)  # Nm (measured 2.6e-3 at 3 s)
    assert abs(arm.gravity(HOME)[1]) > 5.0  # and that is not a trivial load
    assert loop.state == "run" and loop.counts.get("state.invalid", 0) == 0


def _two_arm_urdf() -> str:
    """Baxter's left arm plus a renamed copy mounted at the mirrored shoulder: a whole-robot URDF."""
    text = urdf_path().read_text()
    body = text[text.index('<link name="left_arm_mount">'):text.index("</robot>")]
    right = body.replace("left_", "right_").replace('xyz="0.024645 0.219645 0.118588" rpy="0.0 0.0 0.7854"',
                                                    'xyz="0.024645 -0.219645 0.118588" rpy="0.0 0.0 -0.7854"')
    return text.replace("</robot>", right + "</robot>")


def test_a_whole_robot_description_is_reduced_to_the_arm(tmp_path):
    text = _two_arm_urdf()
    full = ArmModel(urdf_string=text, tip_frame="", joints=None, sea=_sea_file(tmp_path))
    assert full.n == 14
    left = ArmModel()
    model, where = robot_model({"robot_description": text, "joints": list(left.joint_names)})
    assert model.joint_names == left.joint_names and where.startswith("robot_description")
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.uniform(left.q_min, left.q_max)
        np.testing.assert_array_equal(model.gravity(q), left.gravity(q))
        np.testing.assert_allclose(model.mass_matrix(q), left.mass_matrix(q), rtol=0, atol=1e-12)
    with pytest.raises(ConfigError, match=r"robot_description: joints \['elbow'\] are not in the URDF"):
        robot_model({"robot_description": text, "joints": ["left_s0", "elbow"]})
    with pytest.raises(ConfigError, match="robot_description, urdf_file: give one"):
        robot_model({"robot_description": text, "urdf_file": str(urdf_path())})
    with pytest.raises(ConfigError, match="urdf_file: no file 'nope.urdf'"):
        robot_model({"urdf_file": "nope.urdf"})


def _sea_file(tmp_path) -> Path:
    data = yaml.safe_load((ROOT / "config" / "sea_arm.yaml").read_text())
    for j in list(data["joints"]):
        data["joints"][j.replace("left_", "right_")] = data["joints"][j]
    data.pop("joint_order")
    data.pop("link_friction")
    p = tmp_path / "sea_both.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_the_shipped_baxter_values_are_not_the_base_of_another_arm():
    shipped = {"joints": ["left_s0"], "gains": {"K_PM": [1.0]}, "torque_scale": 0.5}
    flat, note = over_base(shipped, PARAMS)
    assert "gains.K_PM" in flat and flat["gains.K_PM"] == PARAMS["gains"]["K_PM"] and "torque_scale" not in flat
    assert "not used" in note
    flat, note = over_base(shipped, {"torque_scale": 0.3})
    assert flat["torque_scale"] == 0.3 and flat["gains.K_PM"] == [1.0] and note == ""


@pytest.mark.timeout(180)
def test_the_node_runs_the_3_joint_arm_over_dds_as_in_process(arm, ros_context, tmp_path):
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState

    from nodes_support import NodeSpinner, stop
    from umvic_ros.nodes.msgs import qos_profile, stamp_to_ns
    from umvic_ros.runtime import topics as T

    steps = 1200
    f = tmp_path / "sea3.yaml"
    f.write_text(yaml.safe_dump({"umvic_controller": {"ros__parameters": nest(dict(PARAMS))}}))
    sp = NodeSpinner(ros_context, "test_sea3_plant")
    q = qos_profile(T.JOINT_STATES, T.LOCKSTEP)
    pubs = [sp.node.create_publisher(JointState, "joint_states", q),
            sp.node.create_publisher(JointState, "motor_states", q),
            sp.node.create_publisher(WrenchStamped, "wrench", q)]
    got: dict[int, np.ndarray] = {}
    cond = threading.Condition()

    def on_cmd(m):
        with cond:
            got[stamp_to_ns(m.header.stamp)] = np.array(m.effort)
            cond.notify_all()

    sub = sp.node.create_subscription(JointState, "torque_command_stamped", on_cmd, q)
    sp.start()
    log = open(tmp_path / "controller.log", "w")
    ctl = subprocess.Popen([sys.executable, "-m", "umvic_ros.nodes.controller_node", "--ros-args", "--params-file",
                            str(f), "-p", "autostart:=true", "-p", "use_sim_time:=false"],
                           cwd=ROOT, env=dict(os.environ), stdout=log, stderr=subprocess.STDOUT)
    plant = SpongPlant(arm, substeps=2)
    x = plant.at_rest(Q0)
    sent = []
    try:
        t0 = time.monotonic()
        while not (sub.get_publisher_count() >= 1 and all(p.get_subscription_count() >= 1 for p in pubs)):
            assert ctl.poll() is None, (tmp_path / "controller.log").read_text()[-3000:]
            assert time.monotonic() - t0 < 60, "the controller never matched the plant's topics"
            time.sleep(0.05)
        for k in range(steps):
            stamp = k * 500_000
            js, ms, ws = _states(arm, x, stamp)
            pubs[1].publish(ms)
            pubs[2].publish(ws)
            pubs[0].publish(js)
            with cond:
                assert cond.wait_for(lambda: stamp in got, timeout=30.0), \
                    f"no command for state {k}:\n" + (tmp_path / "controller.log").read_text()[-3000:]
            sent.append(x)
            x = plant.step(x, got[stamp])
    finally:
        stop(ctl)
        log.close()
        sp.close()
    _, rec, _ = run_in_process(arm, steps)
    for k, (xk, tau) in enumerate(rec):
        assert np.array_equal(sent[k].q, xk.q), k  # the same states, hence ...
        assert got[k * 500_000].tolist() == tau.tolist(), k  # ... the same commands, bit for bit
    text = (tmp_path / "controller.log").read_text()
    assert re.search(r"robot: .*sea3_arm\.urdf with SEA parameters from .*sea3_arm\.yaml; joints \['a1', 'a2', 'a3'\]",
                     text), text[:2000]
    assert "config/umvic.yaml is for the joints" in text
