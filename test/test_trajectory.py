"""control/trajectory.py: C4 references from the measured pose, limits, gravity budget."""

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from umvic_ros.params import load_config, load_config_file
from umvic_ros.control.trajectory import (
    PatternTrajectory,
    TrajectoryError,
    WaypointTrajectory,
    check_gravity_budget,
    make_trajectory,
    smoothstep9,
)
from umvic_ros.model import ArmModel
from umvic_ros.paths import config_path

START = np.array([0.0, 0.7, 0.0, 1.0, 0.0, 0.0, 0.0])  # the worlds' "hanging forearm" start pose


@pytest.fixture(scope="module")
def model():
    return ArmModel()


@pytest.fixture(scope="module")
def cfg(model):
    return load_config_file(config_path("umvic.yaml"), model)


def _D(traj, t):
    r = traj.sample(t)
    return np.array([r.q, r.dq, r.ddq, r.d3q, r.d4q])


def _fd_check(traj, ts, h=1e-4):
    """Each derivative k+1 against a 4th-order central difference of derivative k."""
    worst = 0.0
    for t in ts:
        D = _D(traj, t)
        Dm2, Dm1, Dp1, Dp2 = (_D(traj, t + s * h) for s in (-2, -1, 1, 2))
        fd = (Dm2 - 8 * Dm1 + 8 * Dp1 - Dp2) / (12 * h)  # d/dt of orders 0..4
        for k in range(4):
            scale = 1.0 + np.abs(D[k + 1]).max()
            err = np.abs(fd[k] - D[k + 1]).max() / scale
            worst = max(worst, err)
    return worst


def test_smoothstep9_ends_and_values():
    assert np.allclose(smoothstep9(0.0), 0.0)
    assert np.allclose(smoothstep9(1.0), [1, 0, 0, 0, 0])
    h = smoothstep9(0.5)
    assert h[0] == pytest.approx(0.5)
    assert h[1] == pytest.approx(630.0 / 256.0)  # 630 x^4 (1 - x)^4 at 1/2
    # derivatives 1..4 vanish at both ends like x^(5-k) (h = 126 x^5 + ...): C4 joins
    import math
    x = 1e-4
    for k in range(1, 5):
        bound = 1.01 * 126 * math.factorial(5) / math.factorial(5 - k) * x ** (5 - k) + 1e-9  # + round-off
        assert abs(smoothstep9(x)[k]) <= bound and abs(smoothstep9(1 - x)[k]) <= bound
    assert abs(smoothstep9(x)[4]) == pytest.approx(15120 * x, rel=1e-2)


def test_default_starts_at_q0_and_reaches_home(cfg, model):
    traj = make_trajectory(cfg.trajectory, cfg.model, START, 3.0, check="homing")
    D0 = _D(traj, 3.0)
    assert np.array_equal(D0[0], START)
    assert np.all(D0[1:] == 0.0)
    home = cfg.trajectory.home
    Dh = _D(traj, 3.0 + cfg.trajectory.home_time + 0.5 * cfg.trajectory.settle_time)
    assert np.allclose(Dh[0], home, atol=1e-15) and np.all(Dh[1:] == 0.0)
    assert traj.sample(3.0) is traj.sample(4.0)  # one preallocated Reference


def test_default_derivatives_by_finite_differences(cfg):
    traj = make_trajectory(cfg.trajectory, cfg.model, START, 0.0, check="homing")
    tp = traj.t_pattern
    ts = [0.7, 2.5, 4.3,  # homing
          tp + 0.3, tp + 1.1, tp + 1.9,  # fade-in with the ramp
          tp + 3.0, tp + 4.7, tp + 13.3]  # ramp end, steady sinusoids
    assert _fd_check(traj, ts) < 2e-6


def test_default_continuity_at_joins(cfg):
    """q_d..q_d'''' continuous (C4) at homing end, pattern start, fade/ramp ends."""
    traj = make_trajectory(cfg.trajectory, cfg.model, START, 0.0, check="homing")
    tp = traj.t_pattern
    eps = 1e-7
    for tj in (0.0, traj.home_time, tp, tp + traj.fade_in, tp + traj.ramp_duration.max()):
        a, b = _D(traj, tj - eps), _D(traj, tj + eps)
        scale = 1.0 + np.abs(_D(traj, tj)).max(axis=1)
        assert np.all(np.abs(a - b).max(axis=1) <= 1e-4 * scale), tj
    # and the orders really are non-trivial around the joins (the test above can fail)
    assert np.abs(_D(traj, tp + 0.5 * traj.fade_in)[4]).max() > 1e-2


def test_pattern_without_home_centred_on_q0(model):
    q0 = START.copy()
    traj = PatternTrajectory(q0, 1.0, pattern=["hold", "sinusoid", "hold", "hold", "hold", "ramp", "hold"],
                             amplitude=[0, 0.1, 0, 0, 0, 0, 0], period=[1, 4.0, 1, 1, 1, 1, 1],
                             ramp_to=q0 + 0.2, ramp_duration=[1, 1, 1, 1, 1, 3.0, 1], fade_in=1.5,
                             settle_time=0.5)
    assert np.array_equal(_D(traj, 1.0)[0], q0)
    assert _fd_check(traj, [1.2, 1.9, 2.6, 3.3, 5.0, 9.1]) < 2e-6
    D = _D(traj, 100.0)
    assert D[0][5] == pytest.approx(q0[5] + 0.2)
    assert abs(D[0][1] - q0[1]) <= 0.1 + 1e-12 and abs(D[0][1] - q0[1]) > 0.0


def test_waypoints_c4_rest_to_rest(model):
    pts = np.array([START + [0, -0.2, 0, 0.3, 0, 0.2, 0], START + [0.1, -0.1, 0.1, 0.5, 0.1, 0.4, 0.1]])
    traj = WaypointTrajectory(START, 2.0, times=[3.0, 5.0], waypoints=pts)
    assert np.array_equal(_D(traj, 2.0)[0], START)
    assert np.allclose(_D(traj, 5.0)[0], pts[0]) and np.allclose(_D(traj, 7.0)[0], pts[1])
    assert _fd_check(traj, [2.4, 3.3, 4.1, 5.5, 6.6]) < 2e-6
    for tj in (2.0, 5.0, 7.0):
        a, b = _D(traj, tj - 1e-7), _D(traj, tj + 1e-7)
        assert np.abs(a - b).max() < 1e-4


def test_waypoints_from_config(model, cfg):
    m = yaml.safe_load(config_path("umvic.yaml").read_text())["umvic_controller"]["ros__parameters"]
    w = np.array([[0.0, 0.5, 0.0, 1.3, 0.0, 0.2, 0.0], [0.0, 0.3, 0.1, 1.7, 0.0, 0.5, 0.0]])
    m["trajectory"] = {"type": "waypoints", "waypoint_times": [4.0, 8.0], "waypoints": w.ravel().tolist()}
    c = load_config(m, model)
    traj = make_trajectory(c.trajectory, c.model, START, 0.0, check="homing")
    assert np.allclose(traj.sample(100.0).q, w[1])


def test_refused_references(cfg, model):
    tc = cfg.trajectory
    with pytest.raises(TrajectoryError, match="not finite"):
        make_trajectory(cfg.trajectory, cfg.model, START * np.nan, 0.0, check="homing")
    base = yaml.safe_load(config_path("umvic.yaml").read_text())["umvic_controller"]["ros__parameters"]

    def build(**kw):
        m = {**base, "trajectory": {**base["trajectory"], **kw}}
        return make_trajectory(load_config(m, model).trajectory, model, START, 0.0, check="homing")

    # e1 sinusoid beyond its upper limit 2.618 (1.7 + 1.0)
    with pytest.raises(Exception, match="left_e1.*joint limits"):
        build(amplitude=[0.0, 0.2, 0.0, 1.0, 0.0, 0.0, 0.0])
    # velocity limit: s1 amplitude 0.3 at period 1 s needs 1.9 rad/s > 1.5
    with pytest.raises(Exception, match="left_s1.*velocity limit"):
        build(period=[10.0, 1.0, 10.0, 8.0, 10.0, 10.0, 10.0], amplitude=[0.0, 0.3, 0.0, 0.3, 0.0, 0.0, 0.0])
    # the stretched-out arm needs ~53 Nm on s1: over the 40 Nm budget
    with pytest.raises(Exception, match="gravity budget"):
        build(home=[0.0, 0.0, 0.0, 0.05, 0.0, 0.0, 0.0], amplitude=[0.0] * 7, pattern=["hold"] * 7)
    assert tc.gravity_budget == 40.0


def _trajectory_sections(node, where=""):
    """Every mapping found under a key ``trajectory`` anywhere in a YAML document."""
    if isinstance(node, dict):
        for k, v in node.items():
            if k == "trajectory" and isinstance(v, dict):
                yield where + "trajectory", v
            else:
                yield from _trajectory_sections(v, f"{where}{k}.")
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _trajectory_sections(v, f"{where}{i}.")


def _shipped_parameter_sets():
    """(file:key, controller parameters) for every trajectory shipped in config/: the section
    applied over config/umvic.yaml's parameters (experiment files may override only some keys)."""
    base = yaml.safe_load(config_path("umvic.yaml").read_text())["umvic_controller"]["ros__parameters"]
    out = []
    for p in sorted(Path(config_path()).rglob("*.yaml")):
        for where, sec in _trajectory_sections(yaml.safe_load(p.read_text())):
            params = copy.deepcopy(base)
            params["trajectory"] = {**base["trajectory"], **sec}
            out.append((f"{p.relative_to(config_path())}:{where}", params))
    return out


@pytest.mark.parametrize("name,params", _shipped_parameter_sets(), ids=lambda x: x if isinstance(x, str) else "")
def test_every_shipped_trajectory_keeps_gravity_budget(name, params, model):
    c = load_config(params, model)
    starts = [START] + [np.array([w["start_pose"][j] for j in model.joint_names])
                        for w in (yaml.safe_load(p.read_text()) for p in sorted(config_path("worlds").glob("*.yaml")))
                        if isinstance(w, dict) and "start_pose" in w]
    assert len(starts) > 1
    for q0 in starts + ([c.trajectory.home] if c.trajectory.home is not None else []):
        traj = make_trajectory(c.trajectory, c.model, q0, 0.0, check="none")
        rep = check_gravity_budget(traj, model, 40.0, "left_s1")
        assert rep.max_abs_after_homing <= 40.0, (name, rep)
        assert rep.max_abs <= 40.0, (name, rep)


def test_shipped_sets_found():
    assert any(n.startswith("umvic.yaml:") for n, _ in _shipped_parameter_sets())


def test_homing_path_from_the_measured_pose_is_checked(cfg, model):
    """From the arm raised straight up (|g_s1| = 3 Nm) the joint-space homing path sweeps
    through a stretched-out arm (48 Nm on s1): refused; from the stretched-out pose itself
    (53 Nm, where the arm already is) homing only lowers the torque: accepted."""
    with pytest.raises(TrajectoryError, match=r"homing path reaches \|g_left_s1\| = 48\.\d+ Nm"):
        make_trajectory(cfg.trajectory, cfg.model, [0.0, -1.6, 0.0, 0.0, 0.0, 0.0, 0.0], 0.0, check="homing")
    traj = make_trajectory(cfg.trajectory, cfg.model, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0.0, check="homing")
    rep = check_gravity_budget(traj, model)
    assert rep.g_q0 == pytest.approx(52.88, abs=0.01) and rep.max_abs == pytest.approx(rep.g_q0)
    assert rep.max_abs_after_homing <= 40.0
