"""The robot description and the model module: kinematics, gravity and its derivatives.

Reference numbers are the derived checks of ../shared/reference/baxter_left_arm.yaml.
"""

import subprocess
import sys

import numpy as np
import pytest
import yaml

from umvic_ros.model import ArmModel, DescriptionError, SeaParameters
from umvic_ros.paths import config_path, urdf_path

JOINTS = ("left_s0", "left_s1", "left_e0", "left_e1", "left_w0", "left_w1", "left_w2")


@pytest.fixture(scope="module")
def arm():
    return ArmModel()


def random_poses(arm, n, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.uniform(arm.q_min, arm.q_max) for _ in range(n)]


def test_joint_names_and_limits(arm):
    assert arm.joint_names == JOINTS
    assert arm.sea.joint_names == JOINTS
    np.testing.assert_array_equal(arm.sea.tau_max, [50, 50, 50, 50, 15, 15, 15])
    np.testing.assert_array_equal(arm.sea.K, [843, 843, 843, 843, 250, 250, 250])
    assert arm.q_min[3] == pytest.approx(-0.05) and arm.q_max[3] == pytest.approx(2.618)
    np.testing.assert_array_equal(arm.dq_max, [1.5] * 4 + [4.0] * 3)


def test_fk_left_hand_at_zero_matches_reference(arm):
    p, R = arm.frame_pose(np.zeros(7), "left_hand")
    np.testing.assert_allclose(p, [0.797462, 0.992465, 0.320976], atol=1e-5)
    assert np.allclose(R @ R.T, np.eye(3))


def test_gravity_at_zero_matches_reference(arm):
    g = arm.gravity(np.zeros(7))
    # holding torques (pinocchio's sign: M q'' + C q' + g = tau); the arm stretched out
    # horizontally pulls s1, e1, w1 down, i.e. negative about their axes
    assert abs(g[1]) == pytest.approx(52.88, abs=0.01)
    assert abs(g[3]) == pytest.approx(15.61, abs=0.01)
    assert abs(g[5]) == pytest.approx(1.82, abs=0.01)
    assert g[0] == pytest.approx(0.0, abs=1e-9)  # s0 axis is vertical
    # the potential energy's gradient is g: a check of the sign convention
    h = 1e-6
    e = np.eye(7)
    grad = [(arm.potential_energy(h * e[i]) - arm.potential_energy(-h * e[i])) / (2 * h) for i in range(7)]
    np.testing.assert_allclose(grad, g, atol=1e-5)


def test_urdf_loads_unchanged_in_mujoco_and_agrees_with_pinocchio(arm):
    """Same URDF file, no edits: gravity and mass matrix equal at 100 random poses (1e-9 rel)."""
    mujoco = pytest.importorskip("mujoco")  # the simulator is optional on a robot PC
    m = mujoco.MjModel.from_xml_path(str(urdf_path()))
    assert m.nv == 7
    assert [m.joint(i).name for i in range(m.njnt)] == list(JOINTS)
    # no hidden joint damping / friction / armature imported from the URDF
    assert not m.dof_damping.any() and not m.dof_frictionloss.any() and not m.dof_armature.any()
    d = mujoco.MjData(m)
    M = np.zeros((7, 7))
    for q in random_poses(arm, 100):
        d.qpos[:] = q
        d.qvel[:] = 0
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M)
        Mp = arm.mass_matrix(q)
        g = arm.gravity(q)
        assert np.abs(M - Mp).max() <= 1e-9 * np.abs(Mp).max()
        assert np.abs(d.qfrc_bias - g).max() <= 1e-9 * max(np.abs(g).max(), 1.0)
        # the hand frame agrees too
        np.testing.assert_allclose(d.xpos[m.body("left_hand").id], arm.frame_pose(q)[0], atol=1e-12)


def test_gravity_jacobian_matches_finite_differences(arm):
    h = 1e-6
    for q in random_poses(arm, 20, seed=1):
        G = arm.gravity_jacobian(q)
        Gfd = np.column_stack(
            [(arm.gravity(q + h * e) - arm.gravity(q - h * e)) / (2 * h) for e in np.eye(7)]
        )
        np.testing.assert_allclose(G, Gfd, atol=1e-6 * max(1.0, np.abs(G).max()))
        np.testing.assert_allclose(G, G.T, atol=1e-9)  # conservative field


def test_gravity_rates_match_finite_differences_along_a_trajectory(arm):
    """d/dt g(q(t)) and d2/dt2 g(q(t)) against differences of g along q(t) (Richardson)."""
    rng = np.random.default_rng(2)
    a, w, ph = rng.uniform(0.2, 0.6, 7), rng.uniform(0.5, 3.0, 7), rng.uniform(0, 6, 7)
    c = 0.5 * (arm.q_min + arm.q_max)

    def q_of(t):
        return c + a * np.sin(w * t + ph)

    def derivs(t):
        return q_of(t), a * w * np.cos(w * t + ph), -a * w**2 * np.sin(w * t + ph)

    for t in np.linspace(0.0, 3.0, 7):
        q, dq, ddq = derivs(t)
        g, g_dot, g_ddot = arm.gravity_rates(q, dq, ddq)
        np.testing.assert_allclose(g, arm.gravity(q), atol=1e-12)

        def d1(h):
            return (arm.gravity(q_of(t + h)) - arm.gravity(q_of(t - h))) / (2 * h)

        def d2(h):
            return (arm.gravity(q_of(t + h)) - 2 * arm.gravity(q_of(t)) + arm.gravity(q_of(t - h))) / h**2

        h = 2e-3
        fd1 = (4 * d1(h / 2) - d1(h)) / 3
        fd2 = (4 * d2(h / 2) - d2(h)) / 3
        scale = max(1.0, np.abs(g).max())
        np.testing.assert_allclose(g_dot, fd1, atol=1e-7 * scale)
        np.testing.assert_allclose(g_ddot, fd2, atol=1e-5 * scale)


TWO_LINK = """<?xml version="1.0"?>
<robot name="two_link">
  <link name="base"/>
  <link name="l1">
    <inertial><origin xyz="{lc1} 0 0"/><mass value="{m1}"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="{I1}"/></inertial>
  </link>
  <link name="l2">
    <inertial><origin xyz="{lc2} 0 0"/><mass value="{m2}"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="{I2}"/></inertial>
  </link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="2" effort="50"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="{l1} 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="2" effort="50"/></joint>
</robot>
"""


def test_gravity_rates_against_closed_form_two_link_arm():
    """A vertical 2-link arm, whose g, G and d2/dt2 g are known in closed form."""
    m1, m2, l1, lc1, lc2, g0 = 2.0, 1.5, 0.5, 0.25, 0.2, 9.81
    urdf = TWO_LINK.format(m1=m1, m2=m2, l1=l1, lc1=lc1, lc2=lc2, I1=0.02, I2=0.01)
    sea = SeaParameters(joint_names=("j1", "j2"), K=[200, 200], D=[0.5, 0.5], J=[0.1, 0.1], tau_max=[50, 50])
    arm = ArmModel(urdf_string=urdf, sea=sea, tip_frame="")
    # the link x axes lie in the vertical plane; angle from the horizontal
    a1 = (m1 * lc1 + m2 * l1) * g0
    a2 = m2 * lc2 * g0

    def g_cf(q):
        return np.array([a1 * np.cos(q[0]) + a2 * np.cos(q[0] + q[1]), a2 * np.cos(q[0] + q[1])])

    q, dq, ddq = np.array([0.3, -0.7]), np.array([1.1, -0.4]), np.array([-0.5, 2.0])
    g = arm.gravity(q)
    # orientation of the plane fixes the overall sign; compare with the matching one
    sign = np.sign(g[0] / g_cf(q)[0])
    np.testing.assert_allclose(g, sign * g_cf(q), rtol=1e-12, atol=1e-12)
    s1, s12 = np.sin(q[0]), np.sin(q[0] + q[1])
    c1, c12 = np.cos(q[0]), np.cos(q[0] + q[1])
    G_cf = np.array([[-a1 * s1 - a2 * s12, -a2 * s12], [-a2 * s12, -a2 * s12]])
    np.testing.assert_allclose(arm.gravity_jacobian(q), sign * G_cf, atol=1e-12)
    w1, w12 = dq[0], dq[0] + dq[1]
    dd1, dd12 = ddq[0], ddq[0] + ddq[1]
    # d2/dt2 of cos(phi(t)) = -sin(phi) phi'' - cos(phi) phi'^2
    gdd_cf = np.array(
        [
            a1 * (-s1 * dd1 - c1 * w1**2) + a2 * (-s12 * dd12 - c12 * w12**2),
            a2 * (-s12 * dd12 - c12 * w12**2),
        ]
    )
    gd_cf = np.array([a1 * (-s1 * w1) + a2 * (-s12 * w12), a2 * (-s12 * w12)])
    _, g_dot, g_ddot = arm.gravity_rates(q, dq, ddq)
    np.testing.assert_allclose(g_dot, sign * gd_cf, atol=1e-12)
    np.testing.assert_allclose(g_ddot, sign * gdd_cf, atol=1e-8)


def test_mass_and_coriolis_satisfy_skew_symmetry(arm):
    """M' - 2C is skew-symmetric (C from Christoffel symbols), with M' by differences."""
    h = 1e-6
    for q in random_poses(arm, 5, seed=3):
        dq = np.random.default_rng(4).normal(size=7)
        Mdot = (arm.mass_matrix(q + h * dq) - arm.mass_matrix(q - h * dq)) / (2 * h)
        S = Mdot - 2 * arm.coriolis_matrix(q, dq)
        np.testing.assert_allclose(S, -S.T, atol=1e-6)
        np.testing.assert_allclose(
            arm.inverse_dynamics(q, dq, np.zeros(7)), arm.coriolis_matrix(q, dq) @ dq + arm.gravity(q), atol=1e-10
        )


def load_sea_yaml():
    with open(config_path("sea_arm.yaml")) as f:
        return yaml.safe_load(f)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d["joints"].pop("left_e1"), "no parameters for joints"),
        (lambda d: d["joints"]["left_w1"].__setitem__("K", -250.0), "K of left_w1"),
        (lambda d: d["joints"]["left_w1"].__setitem__("J", float("nan")), "J of left_w1"),
        (lambda d: d["joints"]["left_w1"].__setitem__("stiffness", 1.0), "unknown keys"),
        (lambda d: d["joints"]["left_s0"].pop("tau_max"), "left_s0 has no tau_max"),
        (lambda d: d["joints"]["left_s0"].__setitem__("D", "stiff"), "not a number"),
        (lambda d: d["link_friction"]["coulomb"].__setitem__("left_s0", -1.0), "link_coulomb of left_s0"),
    ],
)
def test_sea_file_errors_name_the_joint_and_key(edit, message):
    data = load_sea_yaml()
    edit(data)
    with pytest.raises(DescriptionError, match=message):
        SeaParameters.from_mapping(data, JOINTS)


def test_sea_torque_limits_must_match_urdf(tmp_path):
    data = load_sea_yaml()
    data["joints"]["left_w2"]["tau_max"] = 20.0
    p = tmp_path / "sea.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(DescriptionError, match="effort limits"):
        ArmModel(sea=p)


def test_controller_side_does_not_import_mujoco():
    """A robot PC need not have MuJoCo: model (and control) must not pull it in."""
    code = (
        "import sys, importlib, pkgutil, umvic_ros\n"
        "import umvic_ros.model\n"
        "for sub in ('control',):\n"
        "    try: importlib.import_module('umvic_ros.' + sub)\n"
        "    except ModuleNotFoundError as e:\n"
        "        if e.name != 'umvic_ros.' + sub: raise\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('mujoco', 'rclpy')]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
