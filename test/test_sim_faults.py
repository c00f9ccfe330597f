"""umvic_ros.sim.faults (ROS-free): spec validation, windows in steps, each fault kind's effect,
determinism given the seed, random event rates; and an in-process lockstep loop (SeaArmSim ->
faults -> the controller node's ControlLoop through real messages -> faults -> SeaArmSim) that
stays bounded."""

import math

import numpy as np
import pytest

pytest.importorskip("mujoco")  # the simulator: pip only (no rosdep key); skipped on a robot PC without it

from umvic_ros.sim.faults import FaultInjector, FaultSpecError

JOINTS = ("left_s0", "left_s1", "left_e0", "left_e1", "left_w0", "left_w1", "left_w2")
DT = 5e-4


def sample():
    s = {k: np.arange(7, dtype=float) + i for i, k in enumerate(("q", "dq", "theta", "dtheta", "tau_s"))}
    s["wrench"] = np.arange(6, dtype=float)
    return s


@pytest.mark.parametrize("spec, words", [
    ({"evnts": []}, ["evnts", "unknown"]),
    ({"events": [{"kind": "dropot", "start": 1.0}]}, ["events[0].kind", "dropot"]),
    ({"events": [{"kind": "dropout"}]}, ["events[0]", "start"]),
    ({"events": [{"kind": "dropout", "start": -1.0}]}, ["events[0].start", "-1"]),
    ({"events": [{"kind": "dropout", "start": 1.0, "topics": ["joint_state"]}]}, ["topics", "joint_state"]),
    ({"events": [{"kind": "nan", "start": 1.0, "joint": "left_e9"}]}, ["events[0].joint", "left_e9"]),
    ({"events": [{"kind": "nan", "start": 1.0, "signal": "force", "joint": 3}]}, ["joint", "[0, 3)"]),
    ({"events": [{"kind": "noise_burst", "start": 1.0, "std": {"q": [0.1] * 6}}]}, ["std.q", "6 values"]),
    ({"events": [{"kind": "wrench_spike", "start": 1.0, "force": [1.0, math.nan, 0.0]}]}, ["force[1]", "finite"]),
    ({"events": [{"kind": "command_delay", "start": 1.0, "steps": 0}]}, ["steps", "outside"]),
    ({"random": {"dropout": {"rate": 1.0, "duration": [0.1, 0.01]}}}, ["random.dropout.duration"]),
    ({"random": {"nan": {"rate": -1.0}}}, ["random.nan.rate"]),
    ({"command_timeout": "long"}, ["command_timeout", "number"]),
])
def test_invalid_specs_are_refused_naming_the_key(spec, words):
    with pytest.raises(FaultSpecError) as e:
        FaultInjector(spec, JOINTS, DT)
    for w in words:
        assert w in str(e.value), str(e.value)


def test_yaml_text_file_and_empty(tmp_path):
    assert not FaultInjector(None, JOINTS, DT).enabled and not FaultInjector("", JOINTS, DT).enabled
    text = "events:\n  - {kind: dropout, start: 0.01, duration: 0.002}\n"
    f = tmp_path / "f.yaml"
    f.write_text("faults:\n" + "".join("  " + ln + "\n" for ln in text.splitlines()))
    for spec in (text, f, str(f)):
        fi = FaultInjector(spec, JOINTS, DT)
        assert fi.enabled and fi.fixed[0].first == 20 and fi.fixed[0].steps_n == 4


def test_each_kind_changes_exactly_what_it_says():
    spec = {"command_timeout": 0.002, "events": [
        {"kind": "dropout", "start": 0.010, "duration": 0.002, "topics": ["wrench"]},      # steps 20-23
        {"kind": "wrench_spike", "start": 0.015, "duration": 0.0005, "force": [0, 0, 300], "torque": 2.0},  # 30
        {"kind": "nan", "start": 0.020, "signal": "theta", "joint": "left_e1"},            # 40
        {"kind": "nan", "start": 0.0205, "signal": "torque", "joint": 2, "value": "-inf"},   # 41
        {"kind": "noise_burst", "start": 0.025, "duration": 0.0005, "std": {"dq": 0.5}},   # 50
        {"kind": "command_drop", "start": 0.030, "duration": 0.001},                       # 60-61
        {"kind": "command_delay", "start": 0.035, "duration": 0.0015, "steps": 2},         # 70-72
    ]}
    fi = FaultInjector(spec, JOINTS, DT)
    ref = sample()
    for k in range(100):
        s = sample()
        dropped = fi.apply_state(k, s)
        tau = np.full(7, float(k))
        out = fi.apply_command(k, tau)
        assert dropped == ({"wrench"} if 20 <= k <= 23 else set()), k
        changed = {key for key in s if not np.array_equal(s[key], ref[key], equal_nan=False)}
        expect = {30: {"wrench"}, 40: {"theta"}, 41: {"wrench"}, 50: {"dq"}}.get(k, set())
        assert changed == expect, (k, changed)
        if k == 30:
            np.testing.assert_allclose(s["wrench"][:3] - ref["wrench"][:3], [0, 0, 300])
            assert np.linalg.norm(s["wrench"][3:] - ref["wrench"][3:]) == pytest.approx(2.0)
        if k == 40:
            assert math.isnan(s["theta"][3]) and np.array_equal(np.delete(s["theta"], 3), np.delete(ref["theta"], 3))
        if k == 41:
            assert s["wrench"][5] == -math.inf
        if k in (60, 61):  # dropped: the last applied command (59) is held, within command_timeout
            np.testing.assert_array_equal(out, np.full(7, 59.0))
        elif 70 <= k <= 72:  # the command received two steps earlier
            np.testing.assert_array_equal(out, np.full(7, float(k - 2)))
        else:
            np.testing.assert_array_equal(out, tau)
    assert fi.counts == {"dropout": 4, "dropped_states": 4, "wrench_spike": 1, "nan": 2, "noise_burst": 1,
                         "command_drop": 2, "missing_command": 2, "command_delay": 3}


def test_missing_commands_hold_for_the_timeout_then_zero():
    fi = FaultInjector({"command_timeout": 0.002, "events": [{"kind": "command_drop", "start": 0.0}]}, JOINTS, DT)
    assert fi.apply_command(0, np.ones(7)) is None  # nothing was ever applied: the caller's zero
    assert fi.apply_command(1, np.ones(7)) is not None
    outs = [fi.apply_command(k, None) for k in range(2, 10)]  # e.g. states dropped
    # held for 0.002 s = 4 steps after the last command (step 1), then None (zero torque)
    assert all(np.array_equal(o, np.ones(7)) for o in outs[:4]) and all(o is None for o in outs[4:])
    assert fi.counts["zero_command"] == 5


RANDOM = {"seed": 5, "random": {
    "start": 0.5,
    "dropout": {"rate": 2.0, "duration": [0.001, 0.01]},
    "wrench_spike": {"rate": 3.0, "duration": [0.0005, 0.002], "force": 300.0},
    "command_drop": {"rate": 1.0, "duration": [0.0005, 0.005]},
    "command_delay": {"rate": 1.0, "duration": [0.005, 0.02], "steps": [1, 4]},
    "noise_burst": {"rate": 1.0, "duration": [0.005, 0.02], "std": {"q": 0.01, "force": 2.0}},
    "nan": {"rate": 2.0, "duration": [0.0005, 0.001]},
}}


def trace(spec, steps, dt=DT):
    fi = FaultInjector(spec, JOINTS, dt)
    rows = []
    for k in range(steps):
        s = sample()
        d = fi.apply_state(k, s)
        c = fi.apply_command(k, np.full(7, float(k)) if not d else None)
        rows.append((tuple(sorted(d)), np.concatenate([s[x] for x in sorted(s)]), None if c is None else c.copy()))
    return fi, rows


def same(a, b):
    return all(x[0] == y[0] and np.array_equal(x[1], y[1], equal_nan=True)
               and ((x[2] is None and y[2] is None) or (x[2] is not None and y[2] is not None
                                                         and np.array_equal(x[2], y[2]))) for x, y in zip(a, b))


def test_random_faults_are_deterministic_given_the_seed_and_start_late():
    fa, a = trace(RANDOM, 8000)
    fb, b = trace(RANDOM, 8000)
    assert same(a, b) and fa.counts == fb.counts
    _, c = trace({**RANDOM, "seed": 6}, 8000)
    assert not same(a, c)
    # nothing before random.start = 0.5 s (step 1000): no drop, the sample untouched, the command as sent
    assert same(a[:1000], trace({}, 1000)[1])
    assert any(r[0] for r in a[1000:])
    assert set(fa.counts) >= {"dropout", "wrench_spike", "command_drop", "command_delay", "noise_burst", "nan"}


def test_random_event_rates_and_spike_magnitudes():
    dt = 0.01  # long horizon, cheap: 200 s of sim time
    spec = {"seed": 1, "random": {"wrench_spike": {"rate": 2.0, "duration": [0.01, 0.01], "force": 300.0}}}
    fi = FaultInjector(spec, JOINTS, dt)
    starts, norms, dirs = 0, [], set()
    for k in range(20000):
        s = sample()
        fi.apply_state(k, s)
        act = fi.advance(k)
        starts += sum(f.first == k for f in act)
        if len(act) == 1:
            d = s["wrench"][:3] - sample()["wrench"][:3]
            norms.append(np.linalg.norm(d))
            dirs.add(tuple(np.round(d, 6)))
    # Poisson, 400 expected: +-3 sigma = +-60
    assert 340 <= starts <= 460, starts
    np.testing.assert_allclose(norms, 300.0, rtol=1e-12)  # the magnitude, in a random direction
    assert len(dirs) > 300


def test_noise_burst_has_the_given_standard_deviation():
    fi = FaultInjector({"events": [{"kind": "noise_burst", "start": 0.0, "duration": 10.0,
                                    "std": {"q": [0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07], "torque": 0.5}}]},
                       JOINTS, DT)
    z, zt = [], []
    for k in range(4000):
        s = sample()
        fi.apply_state(k, s)
        z.append(s["q"] - sample()["q"])
        zt.append(s["wrench"][3:] - sample()["wrench"][3:])
    np.testing.assert_allclose(np.std(z, axis=0), [0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07], rtol=0.06)
    np.testing.assert_allclose(np.std(zt, axis=0), [0.5] * 3, rtol=0.06)


# ------------------------------------------------------------------ in-process lockstep loop
FAULTS_INPROCESS = {"seed": 2, "command_timeout": 0.2, "events": [
    {"kind": "dropout", "start": 1.0, "duration": 0.03},
    {"kind": "wrench_spike", "start": 1.1, "duration": 0.003, "force": [0.0, 0.0, 900.0]},  # > wrench_max
    {"kind": "nan", "start": 1.2, "duration": 0.002, "signal": "dq", "joint": "left_w1"},
    {"kind": "command_delay", "start": 1.3, "duration": 0.05, "steps": 3},
    {"kind": "command_drop", "start": 1.4, "duration": 0.01},
    {"kind": "noise_burst", "start": 1.45, "duration": 0.05, "std": {"q": 0.005, "dq": 0.2, "force": 5.0}},
], "random": {"start": 1.6, "end": 1.95, "dropout": {"rate": 10.0, "duration": [0.0005, 0.02]},
              "nan": {"rate": 10.0, "duration": [0.0005, 0.002]},
              "wrench_spike": {"rate": 10.0, "duration": [0.0005, 0.003], "force": 300.0}}}


@pytest.mark.timeout(300)
def test_in_process_lockstep_with_faults_stays_bounded():
    """SeaArmSim -> FaultInjector -> messages -> ControlLoop -> FaultInjector -> SeaArmSim, as the
    sim node does it (a step whose state was dropped gets no command)."""
    from nodes_support import short_params
    from umvic_ros.model import ArmModel
    from umvic_ros.nodes.controller_node import default_params
    from umvic_ros.runtime.loop import ControlLoop
    from umvic_ros.runtime.safety import RUN
    from umvic_ros.nodes.msgs import fill_joint_state, joint_sample, set_stamp_ns, wrench_fill, wrench_sample
    from umvic_ros.sim import SeaArmSim
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState

    model = ArmModel()
    sim = SeaArmSim(world="free", seed=0, control_dt=DT)
    sim.reset()
    start = np.asarray(sim.world.start_pose, dtype=float)
    lp = ControlLoop.from_params(model, short_params(default_params(), **{
        "safety.recovery_samples": 10, "trajectory.home": (start + [0.0, -0.05, 0.0, 0.08, 0.0, 0.05, 0.0]).tolist(),
        "trajectory.settle_time": 0.2, "trajectory.pattern": ["hold"] * 7, "gains.ramp_time": 0.3}))
    fi = FaultInjector(FAULTS_INPROCESS, sim.joint_names, DT, seed=0)
    lim = np.asarray(model.sea.tau_max)
    prev, prev_k = None, None
    steps = 4400  # 2.2 s
    for k in range(steps):
        s = sim.sensors()
        dropped = fi.apply_state(k, {"q": s.q, "dq": s.dq, "theta": s.theta, "dtheta": s.dtheta,
                                     "tau_s": s.tau_s, "wrench": s.wrench})
        js, ms, ws = JointState(), JointState(), WrenchStamped()
        for m in (js, ms, ws):
            set_stamp_ns(m.header.stamp, k * 500_000)
        fill_joint_state(js, sim.joint_names, s.q, s.dq, s.tau_s)
        fill_joint_state(ms, sim.joint_names, s.theta, s.dtheta, np.zeros(7))
        wrench_fill(ws, s.wrench)
        out = None
        for topic, cb, m in (("motor_states", lp.on_motor_state, joint_sample(ms)),
                             ("wrench", lp.on_wrench, wrench_sample(ws)), ("joint_states", lp.on_joint_state, joint_sample(js))):
            if topic not in dropped:
                out = cb(m, k * 500_000) or out
        tau = None
        if not dropped:
            assert out is not None and out.publish, k  # every complete state gets its command
            tau = np.empty(7)
            tau[lp.cmd_from_model] = out.tau
            assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= lim + 1e-12), (k, tau)
            if prev is not None:
                gap = (k - prev_k) * DT
                assert np.all(np.abs(tau - prev) <= 50000.0 * gap + 1e-9), k
            prev, prev_k = tau, k
        applied = fi.apply_command(k, tau)
        sim.step(np.zeros(7) if applied is None else applied)
        q = sim.sensors().q
        assert np.all(q >= model.q_min - 0.02) and np.all(q <= model.q_max + 0.02), (k, q)
    assert np.all(np.abs(sim.truth()["dq"]) < np.asarray(model.dq_max))
    c = lp.counts
    assert fi.counts["dropped_states"] > 60 and fi.counts["nan"] >= 4 and fi.counts["wrench_spike"] >= 3
    assert c["wrench.wrench_too_large"] >= 6 and c["state.invalid"] >= 4 and c["safety.holds"] >= 2
    # the faults end at 1.95 s: every hold was recovered from, the law runs again
    assert lp.state == RUN and c["safety.recoveries"] == c["safety.holds"], c
