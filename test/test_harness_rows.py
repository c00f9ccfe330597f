"""The in-process harness records into preallocated rows and prepares ahead as the node does; it
must record what the plain message-by-message loop records, bit for bit: every series of the
run (states, wrench, commands, signals, truth, events) and metrics.json, except the wall-clock
columns of ~/timing and the counters of the prepare-ahead (``prepare.ahead``), which the plain
loop does not call (the law's prepare cache changes time, never a torque)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("mujoco")  # the simulator
pytest.importorskip("rosbags")  # the run's series types

from umvic_ros.bags.reader import JointStateSeries  # noqa: E402
from umvic_ros.experiments.config import controller_parameters, load_experiment  # noqa: E402
from umvic_ros.experiments.harness import run_harness  # noqa: E402
from umvic_ros.model import ArmModel  # noqa: E402
from umvic_ros.runtime import topics as T  # noqa: E402
from umvic_ros.runtime.inputs import JointSample, WrenchSample  # noqa: E402
from umvic_ros.runtime.loop import ControlLoop  # noqa: E402
from umvic_ros.sim import SeaArmSim  # noqa: E402
from umvic_ros.sim.lockstep import SimCycle  # noqa: E402


@pytest.fixture(scope="module")
def model():
    return ArmModel()


def plain_loop(exp, model) -> dict:
    """The lockstep cycle written out message by message, lists of copies, no prepare-ahead:
    {series key: list of rows} in the harness's series layout (command order)."""
    params = controller_parameters(exp)
    sim = SeaArmSim(world=exp.world, seed=exp.seed, control_dt=5e-4, model=model)
    sim.reset()
    sim.sensors()  # the sim node's start-up sample (harness.py)
    loop = ControlLoop.from_params(model, params, use_sim_time=True)
    cycle = SimCycle(sim, truth_decimation=int(exp.sim.get("truth_decimation", 1)))
    names = tuple(sim.joint_names)
    idx = loop.cmd_from_model
    back = np.argsort(idx)
    rec: dict[str, list] = {}

    def add(key, t, *rows):
        rec.setdefault(key, []).append((t,) + tuple(np.array(r, dtype=float) for r in rows))

    for _ in range(int(round(exp.duration / 5e-4))):
        st = cycle.state()
        s, t, ns = st.sensors, st.time, st.stamp_ns
        if st.events is not None:
            rec.setdefault("events", []).append((t, st.events))
        add("joint_states", t, s.q, s.dq, s.tau_s)
        add("motor_states", t, s.theta, s.dtheta, st.tau_applied)
        add("wrench", t, s.wrench)
        loop.on_motor_state(JointSample(ns, names, s.theta.copy(), s.dtheta.copy(), st.tau_applied.copy()), 0)
        loop.on_wrench(WrenchSample(ns, s.wrench.copy()), 0)
        o = loop.on_joint_state(JointSample(ns, names, s.q.copy(), s.dq.copy(), s.tau_s.copy()), 0)
        if cycle.truth_due():
            add("truth", t, cycle.truth())
        tau = None
        if o is not None and o.publish:
            tau = np.asarray(o.tau)[back]
            add("cmd", t, o.q[idx], o.dq[idx], o.tau)
        for key, v in (o.signals or {}).items():
            if key == "gains":
                add(key, t, *[np.concatenate([g[i][idx] for g in v]) for i in range(3)])
            elif isinstance(v, tuple):
                add(key, t, *[a[idx] for a in v])
            else:
                add(key, t, v, np.zeros(len(v)), np.zeros(len(v)))
        cycle.apply(tau)
    return rec


def _rows(series: JointStateSeries):
    return [series.stamp, series.position, series.velocity, series.effort]


@pytest.mark.parametrize("name, duration", [("smoke", 0.4), ("hbi4", 0.2)])
def test_harness_rows_equal_the_plain_loop_bit_for_bit(model, name, duration):
    exp = load_experiment(name).with_options(duration=duration)
    res = run_harness(exp, model=model)
    plain = plain_loop(exp, model)
    run = res.run
    got = {"joint_states": _rows(run.joint_states(T.JOINT_STATES)), "motor_states": _rows(run.joint_states(T.MOTOR_STATES)),
           "cmd": _rows(run.joint_states(T.TORQUE_COMMAND_STAMPED))}
    for key, spec in (("q_d", T.SIG_Q_D), ("theta_d", T.SIG_THETA_D), ("tau_pss", T.SIG_TAU_PSS), ("tau", T.SIG_TAU),
                      ("gains", T.SIG_GAINS), ("energy", T.SIG_ENERGY), ("contact", T.SIG_CONTACT),
                      ("timing", T.SIG_TIMING)):
        got[key] = _rows(run.joint_states(spec))
    assert len(plain["joint_states"]) == res.metrics["sim_steps"] == round(duration / 5e-4)
    for key, cols in got.items():
        want = plain[key]
        assert len(cols[0]) == len(want), key
        for j, col in enumerate(cols):
            ref = np.array([r[j] for r in want])
            if key == "timing" and j == 1:  # period, compute, state age, stamp age: wall clock
                col, ref = col[:, 4:], ref[:, 4:]
            assert col.shape == ref.shape and col.tobytes() == ref.tobytes(), (key, j)
    tr = run.arrays(T.SIM_TRUTH)
    assert tr.data.tobytes() == np.array([r[1] for r in plain["truth"]]).tobytes()
    assert tr.log_time.tobytes() == np.array([r[0] for r in plain["truth"]]).tobytes()
    ws = run.get(T.WRENCH)
    assert np.c_[ws.force, ws.torque].tobytes() == np.array([r[1] for r in plain["wrench"]]).tobytes()
    assert run.get(T.SIM_EVENTS) == plain.get("events", [])
    counts = json.loads(res.metrics["diagnostics"]["harness"]["counts"])
    # UMVIC prepares ahead after every command (ESP has no prepare step); nothing else is counted
    assert counts.pop("prepare.ahead", 0) == (len(plain["cmd"]) if name == "smoke" else 0) and not counts
