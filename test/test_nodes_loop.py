"""The controller node's logic (ControlLoop) fed with real messages, without a ROS graph:
equality with the core, joint matching, input guards, safe behaviour, trigger, parameter updates.
The same path runs inside the node (its subscription callbacks call these methods)."""

import math

import numpy as np
import pytest

from nodes_support import HOME, JOINTS, as_sample, feed, short_params, state_msgs
from plant import SpongPlant
from umvic_ros.params import load_config
from umvic_ros.params import build_controller
from umvic_ros.control.trajectory import make_trajectory
from umvic_ros.model import ArmModel
from umvic_ros.nodes.controller_node import default_params
from umvic_ros.runtime.loop import ControlLoop
from umvic_ros.runtime.safety import HOLD, RUN, TERMINAL

DT_NS = 500_000
OFFSET = np.array([0.05, -0.05, 0.05, 0.1, 0.05, 0.1, 0.05])


@pytest.fixture(scope="module")
def model():
    return ArmModel()


@pytest.fixture(scope="module")
def base():
    return default_params()


def closed_loop(model, params, steps, order=None, extra=None, x0=None, hook=None):
    lp = ControlLoop.from_params(model, params)
    pl = SpongPlant(model, dt=5e-4, substeps=1)
    x = pl.at_rest(HOME + OFFSET) if x0 is None else x0
    K = np.asarray(model.sea.K)
    outs, states = [], []
    for k in range(steps):
        js, ms, ws = state_msgs(k * DT_NS, x, K, order=order, extra=extra)
        if hook is not None:
            js, ms, ws = hook(k, js, ms, ws)
        o = feed(lp, js, ms, ws)
        states.append(x)
        outs.append(o)
        tau = np.empty(model.n)
        tau[lp.cmd_from_model] = o.tau  # command (joints) order -> model order
        x = pl.step(x, tau)
    return lp, outs, states


def test_published_torque_equals_the_core_output(model, base):
    params = short_params(base)
    lp, outs, states = closed_loop(model, params, 1200)
    # the core, driven directly with the same states and times
    cfg = load_config(params, model)
    core = build_controller("umvic", model, params)
    x0 = states[0].measured()
    core.reset(0.0, x0)
    traj = make_trajectory(cfg.trajectory, cfg.model, x0.q, 0.0, check="homing")
    lim = np.asarray(model.sea.tau_max)
    worst = 0.0
    for k, (o, x) in enumerate(zip(outs, states)):
        t = k * 5e-4
        s = x.measured()
        s.wrench = np.zeros(6)
        tau = core.step(t, s, traj.sample(t)).tau
        law = o.signals["tau"][2]
        worst = max(worst, float(np.abs(law - tau).max()))
        # the command is the clamp of the law (no rate limiting happened, checked below)
        np.testing.assert_allclose(o.tau, np.clip(tau, -lim, lim), rtol=0, atol=1e-9)
    assert worst <= 1e-9
    assert lp.limiter.rate_limited == 0 and lp.counts == {}


def test_permuted_and_extra_joint_names_give_the_same_torques(model, base):
    params = short_params(base)
    _, ref, _ = closed_loop(model, params, 300)
    perm = [6, 2, 0, 5, 1, 3, 4]
    _, o1, _ = closed_loop(model, params, 300, order=perm)
    _, o2, _ = closed_loop(model, params, 300, order=perm, extra=["right_s0", "head_pan", "torso_t0"])
    for a, b, c in zip(ref, o1, o2):
        assert np.array_equal(a.tau, b.tau) and np.array_equal(a.tau, c.tau)


def test_command_order_follows_the_joints_parameter(model, base):
    order = list(reversed(JOINTS))
    params = short_params(base)
    p2 = short_params(base, joints=order)
    for key in ("K_PM", "K_DM", "K_PJ", "K_DJ"):
        p2["gains"][key] = list(reversed(base["gains"][key]))
    for key in ("home", "pattern", "amplitude", "period", "phase", "ramp_to", "ramp_duration"):
        p2["trajectory"][key] = list(reversed(params["trajectory"][key]))
    p2["umvic"]["p_d"] = list(reversed(base["umvic"]["p_d"]))
    _, a, _ = closed_loop(model, params, 400)
    _, b, _ = closed_loop(model, p2, 400)
    assert max(float(np.abs(x.tau - y.tau[::-1]).max()) for x, y in zip(a, b)) < 1e-9
    assert max(float(np.abs(x.tau).max()) for x in a) > 1.0


def test_invalid_state_holds_gravity_then_terminal_then_recovers(model, base):
    params = short_params(base, **{"safety.hold_time": 0.05, "safety.recovery_samples": 10})
    bad = range(400, 600)  # 0.1 s of NaN positions, from t = 0.2 s

    def hook(k, js, ms, ws):
        if k in bad:
            js.position = [math.nan] + list(js.position[1:])
        return js, ms, ws

    lp, outs, states = closed_loop(model, params, 800, hook=hook)
    lim = np.asarray(model.sea.tau_max)
    for o in outs:
        assert np.all(np.isfinite(o.tau)) and np.all(np.abs(o.tau) <= lim + 1e-12)
    assert lp.counts["joint_states.nonfinite"] == 200
    g_last = model.gravity(states[399].q)
    # within the hold: g(q_last) (reached through the rate limit in a few steps)
    np.testing.assert_allclose(outs[420].tau, g_last, atol=1e-9)
    # hold_time 0.05 s = 100 samples after the first bad one, then down to zero at the rate limit
    # (50000 Nm/s: 25 Nm per sample)
    assert np.all(outs[400 + 103].tau == 0.0) and np.any(outs[400 + 99].tau != 0.0)
    assert np.all(outs[599].tau == 0.0)
    # recovery: after 10 valid samples the law runs again (restarted from the measured pose)
    assert lp.counts["safety.holds"] == 1 and lp.counts["safety.terminal"] == 1
    assert lp.counts["safety.recoveries"] == 1
    assert lp.state == RUN
    assert np.any(outs[620].tau != 0.0)


@pytest.mark.parametrize("field, value, kind", [
    ("position", 3.5, "state.position_out_of_limits"),   # left_s0 limit is about +-1.7 rad
    ("velocity", 50.0, "state.velocity_out_of_limits"),
    ("effort", 120.0, "state.deflection_too_large"),      # 120/843 rad > 1.5 x 50/843
])
def test_range_guards(model, base, field, value, kind):
    params = short_params(base)

    def hook(k, js, ms, ws):
        if k == 50:
            a = list(getattr(js, field))
            a[0] = value
            setattr(js, field, a)
            if field == "effort":  # keep motor_states consistent with the deflection
                p = list(ms.position)
                p[0] = js.position[0] + value / 843.0
                ms.position = p
        return js, ms, ws

    lp, outs, _ = closed_loop(model, params, 60, hook=hook)
    assert lp.counts.get(kind) == 1 and lp.counts["state.invalid"] == 1
    assert lp.state == HOLD


def test_stamp_backwards_and_names_are_counted(model, base):
    lp = ControlLoop.from_params(model, short_params(base))
    pl = SpongPlant(model, dt=5e-4, substeps=1)
    x = pl.at_rest(HOME)
    K = np.asarray(model.sea.K)
    assert feed(lp, *state_msgs(10 * DT_NS, x, K)) is not None
    assert feed(lp, *state_msgs(9 * DT_NS, x, K)) is None          # older: all three dropped
    assert lp.counts["joint_states.stamp_backwards"] == 1
    js, ms, ws = state_msgs(11 * DT_NS, x, K)
    js.name = list(js.name[:-1]) + ["left_e1"]                     # w2 missing, e1 twice
    o = feed(lp, js, ms, ws)
    assert lp.counts["joint_states.duplicate_joint"] == 1 and lp.state == HOLD
    assert np.all(np.isfinite(o.tau))


def test_stale_state_reaches_hold_then_terminal_on_wall_time(model, base):
    params = short_params(base, **{"loop.stale_timeout": 0.01, "safety.hold_time": 0.05})
    lp, outs, states = closed_loop(model, params, 100)
    recv = 0  # the closed loop delivered everything at wall time 0
    assert lp.watchdog(0, recv + 5_000_000) is None                # 5 ms: fresh
    o = lp.watchdog(0, recv + 12_000_000)                          # 12 ms: stale
    assert lp.state == HOLD and o is not None and not o.stamped
    g = model.gravity(states[-1].q)
    o = lp.watchdog(0, recv + 40_000_000)
    np.testing.assert_allclose(o.tau, g, atol=1e-9)                 # rate limit reached g(q_last)
    assert lp.state == HOLD
    o = lp.watchdog(0, recv + 63_000_000)                          # hold 0.05 s elapsed
    assert lp.state == TERMINAL
    o = lp.watchdog(0, recv + 100_000_000)
    assert np.all(o.tau == 0.0)


def test_terminal_stop_publishes_nothing(model, base):
    params = short_params(base, **{"safety.hold_time": 0.0, "safety.terminal_action": "stop"})

    def hook(k, js, ms, ws):
        if k >= 20:
            ms.velocity = [math.inf] * 7
        return js, ms, ws

    lp, outs, _ = closed_loop(model, params, 40, hook=hook)
    assert outs[19].publish and not outs[25].publish
    assert lp.counts["motor_states.nonfinite"] == 20


def test_trigger_drops_and_restores_K_PJ(model, base):
    # the wrench topic as the source and a K_PJ-only contact set (the older key), stated here
    # (config/umvic.yaml ships the observer and a contact set with K_PM too: the test below)
    params = short_params(base, **{"trigger.hold_time": 0.1, "gains.ramp_time": 0.2, "trigger.wrench_source": "topic",
                                   "trigger.contact": {}, "trigger.K_PJ_contact": [50.0, 10.0]})
    push = range(1500, 1700)  # 0.1 s of 20 N along x from t = 0.75 s (bring-up ramp done)
    lp = ControlLoop.from_params(model, params)
    pl = SpongPlant(model, dt=5e-4, substeps=1)
    x = pl.at_rest(HOME)
    K = np.asarray(model.sea.K)
    kpj = []
    for k in range(3000):
        w = np.array([20.0, 0, 0, 0, 0, 0]) if k in push else np.zeros(6)
        o = feed(lp, *state_msgs(k * DT_NS, x, K, wrench=w))
        kpj.append(o.signals["gains"][2][0].copy())
        x = pl.step(x, o.tau)
    kpj = np.array(kpj)
    e1, w1 = JOINTS.index("left_e1"), JOINTS.index("left_w1")
    assert lp.trigger.events == 1
    # fired once the 60-sample mean passed 8 N: 25 samples into the push (20 * 25/60 = 8.33 > 8)
    assert kpj[1499, e1] == pytest.approx(300.0) and kpj[1499, w1] == pytest.approx(80.0)
    fire = 1500 + int(np.argmax(kpj[1500:, e1] < 299.0))
    assert fire in (1500 + 24, 1500 + 25)  # the step that consumed the sample, or the next
    assert kpj[fire + 1, e1] == pytest.approx(50.0) and kpj[fire + 1, w1] == pytest.approx(10.0)
    assert kpj[fire + 1, 0] == pytest.approx(300.0)   # s0 untouched
    # restore: mean below 6.4 N after the push ends (+~41 samples), hold 0.1 s, then a ramp up
    assert kpj[2999, e1] == pytest.approx(300.0, abs=1e-6) and kpj[2999, w1] == pytest.approx(80.0, abs=1e-6)
    rising = 1500 + np.flatnonzero(np.diff(kpj[1500:, e1]) > 0)
    # mean under 6.4 N ~41 samples after the push, + hold 0.1 s = 200 samples, then a ramp
    assert rising[0] >= 1700 + 41 + 200 - 2 and rising.size > 100
    assert np.all(kpj[fire + 1:rising[0] + 1, e1] == pytest.approx(50.0))


def test_parameter_updates_refused_with_reason_and_valid_one_ramps(model, base):
    params = short_params(base)
    lp, _, _ = closed_loop(model, params, 10)
    r = lp.try_update({"gains.K_PJ": [300.0, 300.0, 300.0, 300.0, 80.0, -1.0, 80.0]})
    assert r is not None and "K_PJ" in r and "left_w1" in r
    r = lp.try_update({"gains.K_PM": [200.0] * 6})
    assert r is not None and "7 joints" in r
    r = lp.try_update({"controller": "esp"})
    assert r is not None and "read-only" in r
    r = lp.try_update({"torque_scale": 1.5})
    assert r is not None and "torque_scale" in r
    assert lp.try_update({"gains.K_PJ": [250.0, 250.0, 250.0, 250.0, 70.0, 70.0, 70.0]}) is None
    assert lp.cfg.gains.K_PJ[0] == 250.0 and lp.trigger.nominal["K_PJ"][0] == 250.0
    assert lp.try_update({"torque_scale": 0.5}) is None
    assert lp.cfg.torque_scale == 0.5


def test_spring_torque_source_tracks_like_motor_states(model, base):
    # Baxter-style input: no motor_states; th = q + tau_s / K, th' filtered (nodes/conversions.py)
    params = short_params(base, motor_state_source="spring_torque")
    lp, outs, states = closed_loop(model, params, 3000)
    assert lp.counts == {} and lp.state == RUN
    q = np.array([x.q for x in states])
    qd = np.array([o.signals["q_d"][0] for o in outs])
    ref = short_params(base)
    _, outs_m, states_m = closed_loop(model, ref, 3000)
    err_s = np.abs(q - qd)[2000:].max()
    err_m = np.abs(np.array([x.q for x in states_m]) - np.array([o.signals["q_d"][0] for o in outs_m]))[2000:].max()
    assert err_s < 2.0 * err_m + 1e-3, (err_s, err_m)


def test_hold_service_freezes_the_reference_and_resume_restarts(model, base):
    params = short_params(base)
    lp = ControlLoop.from_params(model, params)
    pl = SpongPlant(model, dt=5e-4, substeps=1)
    x = pl.at_rest(HOME + OFFSET)
    K = np.asarray(model.sea.K)
    qd = []
    for k in range(1600):
        if k == 800:
            assert lp.hold().startswith("holding")
        if k == 1200:
            assert "restarted" in lp.resume()
        o = feed(lp, *state_msgs(k * DT_NS, x, K))
        qd.append(o.signals["q_d"][0].copy())
        x = pl.step(x, np.asarray(o.tau))
    qd = np.array(qd)
    assert np.abs(qd[801:1200] - qd[801]).max() == 0.0            # frozen while held
    assert np.abs(qd[799] - qd[700]).max() > 1e-3                 # it was moving (homing)
    np.testing.assert_allclose(qd[1200], x.q, atol=0.05)           # resumed from the measured pose


def test_refused_trajectory_does_not_crash_and_commands_stay_safe(model, base):
    # a start pose from which the configured reference leaves the joint limits: refused, safe state
    # (no home: the pattern is centred on the measured pose; s1 at 0.95 + 0.2 rad leaves the limit)
    params = short_params(base, **{"trajectory.home": []})
    pl = SpongPlant(model, dt=5e-4, substeps=1)
    lp, outs, states = closed_loop(model, params, 50, x0=pl.at_rest(np.array([0.0, 0.95, 0.0, 1.7, 0.0, 0.3, 0.0])))
    assert lp.counts.get("trajectory.refused", 0) >= 1 and lp.state != RUN
    assert "restart refused" in lp.last_error
    for o in outs:
        assert np.all(np.isfinite(o.tau)) and np.all(np.abs(o.tau) <= np.asarray(model.sea.tau_max))


def test_refused_second_task_trajectory_keeps_the_first_and_the_loop_running(model, base):
    """The bar rule holds at once (a bar behind the arm) and trajectory 2 asks for a move too fast
    for the velocity limits: the switch is refused (counted, said), trajectory 1 goes on, no step fails."""
    home = [0.0, 0.3, 0.0, 1.7, 0.0, 0.3, 0.0]
    params = short_params(base, **{
        "task.enabled": True, "task.bar_center": [-10.0, 0.0, 0.0], "task.bar_normal": [1.0, 0.0, 0.0],
        "task.bar_radius": 0.02, "task.then.waypoints": [0.0, -1.0, 0.0, 0.5, 0.0, 1.5, 0.0],
        "task.then.waypoint_times": [0.05], "task.then.blend_time": 0.5})
    pl = SpongPlant(model, dt=5e-4, substeps=1)
    lp, outs, _ = closed_loop(model, params, 400, x0=pl.at_rest(np.array(home)))
    assert lp.counts.get("task.refused") == 1, lp.counts
    assert "second trajectory refused" in lp.last_error and lp.state == RUN
    assert not hasattr(lp.traj, "observe")  # trajectory 1 alone from then on
    for o in outs:
        assert o.publish and np.all(np.isfinite(o.tau)) and np.all(np.abs(o.tau) <= np.asarray(model.sea.tau_max))


def test_reference_topic_replaces_the_trajectory_and_bad_ones_are_refused(model, base):
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    params = short_params(base)
    lp = ControlLoop.from_params(model, params)
    pl = SpongPlant(model, dt=5e-4, substeps=1)
    x = pl.at_rest(HOME + OFFSET)
    K = np.asarray(model.sea.K)
    target = HOME + np.array([0.0, 0.05, 0.0, -0.1, 0.0, 0.05, 0.0])
    perm = [3, 0, 6, 1, 5, 2, 4]

    def traj_msg(pos):
        m = JointTrajectory()
        m.joint_names = [JOINTS[i] for i in perm] + ["head_pan"]
        p = JointTrajectoryPoint()
        p.positions = [float(pos[i]) for i in perm] + [0.0]
        p.time_from_start = Duration(sec=0, nanosec=500_000_000)
        m.points = [p]
        return m

    qd = []
    for k in range(3400):
        if k == 1000:
            bad = target.copy()
            bad[2] = math.nan
            lp.on_reference(as_sample(traj_msg(bad)), 0)
            assert lp.counts["reference.reference_nonfinite"] == 1 and lp.ext_traj is None
            lp.on_reference(as_sample(traj_msg(target + np.r_[0, 5.0, 0, 0, 0, 0, 0])), 0)  # s1 beyond its limit
            assert lp.counts["reference.reference_out_of_limits"] == 1 and lp.ext_traj is None
            lp.on_reference(as_sample(traj_msg(target)), 0)
            assert lp.counts["reference.accepted"] == 1
        o = feed(lp, *state_msgs(k * DT_NS, x, K))
        qd.append(o.signals["q_d"][0].copy())
        x = pl.step(x, np.asarray(o.tau))
    qd = np.array(qd)
    # continuous at the switch (starts from the reference in use), reaches the target at +0.5 s, holds
    assert np.abs(qd[1000] - qd[999]).max() < 1e-3
    np.testing.assert_allclose(qd[1999 + 1:], np.tile(target, (qd.shape[0] - 2000, 1)), atol=1e-12)
    assert np.abs(x.q - target).max() < 5e-3


def test_timer_mode_steps_on_the_clock_and_goes_stale(model, base):
    params = short_params(base, **{"loop.mode": "timer", "loop.stale_timeout": 0.004, "safety.hold_time": 0.01})
    lp = ControlLoop.from_params(model, params)
    pl = SpongPlant(model, dt=5e-4, substeps=1)
    x = pl.at_rest(HOME + OFFSET)
    K = np.asarray(model.sea.K)
    assert lp.timer_step(0, 0) is None  # no state yet
    outs = []
    for k in range(200):  # state and timer in step, wall = ROS clock here
        now = k * DT_NS
        assert feed(lp, *state_msgs(now, x, K), recv_ns=now) is None  # timer mode: callbacks do not step
        o = lp.timer_step(now, now)
        outs.append(o)
        x = pl.step(x, np.asarray(o.tau))
    assert lp.state == RUN and lp.steps == 200 and lp.counts == {}
    # the state stops; the timer goes on: stale after 4 ms, hold g(q_last), terminal 10 ms later
    last = 199 * DT_NS
    states = []
    for k in range(1, 60):
        now = last + k * DT_NS
        o = lp.timer_step(now, now)
        states.append(lp.state)
        assert np.all(np.isfinite(o.tau))
    assert states[6] == RUN and states[9] == HOLD and states[-1] == TERMINAL
    assert np.all(o.tau == 0.0)


def test_sim_export_mjcf_needs_no_ros(tmp_path):
    import subprocess
    import sys

    pytest.importorskip("mujoco")  # the simulator is optional on a robot PC

    out = tmp_path / "arm.xml"
    r = subprocess.run([sys.executable, "-m", "umvic_ros.nodes.sim_node", "--export-mjcf", str(out), "--world", "bar"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "<mujoco" in out.read_text()


def test_prepare_ahead_gives_the_same_torques_and_is_used(model, base):
    """The node prepares the law's reference part for the next state after publishing
    (ControlLoop.prepare_next): the torques are bit-identical to a loop that does not, the
    prepared values are used on schedule, and a state that comes late (one skipped) or a
    prepare for the wrong time only costs a recomputation."""
    params = short_params(base)
    skip = 700  # the state of this step never comes: the next one is 1 ms after the last

    def run(ahead):
        lp = ControlLoop.from_params(model, params)
        pl = SpongPlant(model, dt=5e-4, substeps=1)
        x = pl.at_rest(HOME + OFFSET)
        K = np.asarray(model.sea.K)
        taus = []
        for k in range(1000):
            tau = np.empty(model.n)
            if k != skip:
                o = feed(lp, *state_msgs(k * DT_NS, x, K))
                taus.append(o.tau.copy())
                if ahead:
                    lp.prepare_next(k * DT_NS)
                tau[lp.cmd_from_model] = o.tau
            else:
                tau[lp.cmd_from_model] = taus[-1]
            x = pl.step(x, tau)
        return lp, np.array(taus)

    plain, tau_plain = run(False)
    ahead, tau_ahead = run(True)
    assert np.array_equal(tau_plain, tau_ahead)
    conv = ahead.controller.conversion
    assert plain.controller.conversion.n_prepared_hits == 0
    # every step in RUN but the first and the one after the skipped state used the prepared part
    assert conv.n_prepared_hits == 999 - 2, conv.n_prepared_hits
    assert ahead.counts["prepare.ahead"] == 999 and "prepare.failed" not in ahead.counts


@pytest.mark.parametrize("source", ["topic", "observer"])
def test_the_contact_decision_on_a_state_shapes_the_gains_from_the_next_step(model, base, source):
    """Sensing runs after the command (ControlLoop._settle): the law's K_PJ of e1 first drops at
    the step after the one whose state made the trigger fire, with the wrench topic and with the
    observer as the source; and the commands are the same bit for bit whether the caller settles
    each step after publishing (prepare_next), by reading the signals, or not at all (the next
    step does it first)."""
    params = short_params(base, **{"trigger.hold_time": 0.02, "trigger.wrench_source": source,
                                   "trigger.contact": {"K_PJ": [20.0, 4.0]}})
    e1 = JOINTS.index("left_e1")
    F = np.array([20.0, 0.0, 0.0])

    def run(mode):
        lp = ControlLoop.from_params(model, params)
        pl = SpongPlant(model, dt=5e-4, substeps=1)
        x = pl.at_rest(HOME)
        K = np.asarray(model.sea.K)
        taus, active, kpj = [], [], []
        for k in range(1800):
            push = 1500 <= k < 1700
            w = np.concatenate([F, np.zeros(3)]) if push and source == "topic" else np.zeros(6)
            o = feed(lp, *state_msgs(k * DT_NS, x, K, wrench=w))
            taus.append(o.tau.copy())
            if mode == "prepare":
                lp.prepare_next(o.stamp_ns)
            if mode != "none":
                kpj.append(o.signals["gains"][2][0][e1])
                active.append(lp.trigger.active)
            tau_e = model.frame_jacobian(x.q, "left_hand")[:3].T @ F if push and source == "observer" else None
            x = pl.step(x, o.tau, tau_e)
        return np.array(taus), np.array(active), np.array(kpj)

    tau_p, active, kpj = run("prepare")
    k_c = int(np.argmax(active))
    assert active[k_c] and 1500 <= k_c < 1560, k_c
    k_g = 1400 + int(np.argmax(kpj[1400:] < kpj[1400] - 1e-9))  # nominal from the end of the bring-up
    assert k_g == k_c + 1, (k_c, k_g)
    tau_s, active_s, kpj_s = run("signals")
    assert np.array_equal(tau_p, tau_s) and np.array_equal(active, active_s) and np.array_equal(kpj, kpj_s)
    assert np.array_equal(tau_p, run("none")[0])


@pytest.mark.parametrize("shadow", [False, True])
def test_the_command_sent_goes_back_to_the_law(model, base, shadow):
    """torque_scale 0.9: every command sent differs from the law's torque, and the loop hands each
    one back to the law (``applied``: UMVIC's tank charges what was sent, control/umvic/tank.py);
    in shadow mode nothing is sent and nothing is handed back."""
    params = short_params(base, torque_scale=0.9, shadow=shadow)
    lp, outs, _ = closed_loop(model, params, 200)
    tank = lp.controller.tank  # the record lags by one: it is written in the step, before its command goes back
    run_steps = sum(1 for o in outs if o is not None and o.signals and "tau" in o.signals)
    assert run_steps > 150
    assert tank.applied_changed_steps == (0 if shadow else run_steps)


def test_observer_source_drops_the_contact_set_on_a_plant_push(model, base):
    """``trigger.wrench_source: observer``: the trigger acts on the momentum observer's hand
    wrench, not on the wrench topic (50 N on the topic before the push: no event), fires once on
    a 20 N hand push applied to the plant, and the contact set drops K_PM and K_PJ of e1 / w1 (not
    K_DM, which it does not state); after the push they ramp back to nominal."""
    params = short_params(base, **{"trigger.hold_time": 0.1, "gains.ramp_time": 0.2, "trigger.K_PJ_contact": [],
                                   "trigger.wrench_source": "observer",
                                   "trigger.contact": {"K_PM": [10.0, 2.0], "K_PJ": [20.0, 4.0]}})
    lp = ControlLoop.from_params(model, params)
    pl = SpongPlant(model, dt=5e-4, substeps=1)
    x = pl.at_rest(HOME)
    K = np.asarray(model.sea.K)
    e1, w1 = JOINTS.index("left_e1"), JOINTS.index("left_w1")
    F = np.array([20.0, 0.0, 0.0])
    kpm, kdm, fired_at = [], [], None
    for k in range(3000):
        w = np.array([50.0, 0, 0, 0, 0, 0]) if k < 1400 else np.zeros(6)
        o = feed(lp, *state_msgs(k * DT_NS, x, K, wrench=w))
        kpm.append(o.signals["gains"][0][0].copy())
        kdm.append(o.signals["gains"][1][0].copy())
        if fired_at is None and lp.trigger.active:
            fired_at = k
        tau_e = model.frame_jacobian(x.q, "left_hand")[:3].T @ F if 1500 <= k < 1700 else None
        x = pl.step(x, o.tau, tau_e)
    kpm, kdm = np.array(kpm), np.array(kdm)
    assert lp.trigger.events == 1 and 1500 < fired_at < 1500 + 60, fired_at
    assert kpm[fired_at + 1, e1] == pytest.approx(10.0) and kpm[fired_at + 1, w1] == pytest.approx(2.0)
    assert kpm[fired_at + 1, 0] == pytest.approx(200.0)
    np.testing.assert_array_equal(kdm[fired_at + 1], kdm[1400])
    assert kpm[2999, e1] == pytest.approx(200.0, abs=1e-6) and kpm[2999, w1] == pytest.approx(40.0, abs=1e-6)
    d = lp.diagnostics()["trigger"]
    assert d["wrench_source"] == "observer" and d["observer_restarts"] == "0" and float(d["observer_us_p50"]) > 0
