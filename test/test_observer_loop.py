"""The momentum observer as the trigger's source, through the runtime (ControlLoop) and the
simulator in lockstep (``trigger.wrench_source: observer``; config/umvic.yaml otherwise).

* free motion: track_fast (the faster reference, the in-process harness, world ``free``):
  0 trigger events, the window-averaged force stays below 1 N (the threshold is 8 N);
* a 15 N hand push (a constant force at the left_hand origin along the worlds' push direction,
  ``SeaArmSim.set_external_load``, from t = 2 s at the hold pose) fires the trigger within
  30 ms, and the observer's steady hand force (mean over 1.5-2.5 s after the step) is within
  10 % of the true one (the contact set drops the gains meanwhile: the force stays 15 N);
  before it, at rest, the window-averaged force stays below 1 N.
"""

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("rosbags")  # the harness records through the bag layer

from umvic_ros.bench.stiffness import hold_pose_and_push  # noqa: E402
from umvic_ros.experiments.config import load_experiment, merge  # noqa: E402
from umvic_ros.experiments.harness import run_harness  # noqa: E402
from umvic_ros.model import ArmModel  # noqa: E402
from umvic_ros.params.loader import load_params_file  # noqa: E402
from umvic_ros.paths import config_path  # noqa: E402
from umvic_ros.runtime import topics as T  # noqa: E402
from umvic_ros.runtime.inputs import JointSample, WrenchSample  # noqa: E402
from umvic_ros.runtime.loop import ControlLoop  # noqa: E402
from umvic_ros.sim import SeaArmSim  # noqa: E402
from umvic_ros.sim.lockstep import SimCycle  # noqa: E402

OBSERVER = {"trigger": {"wrench_source": "observer"}}
DT = 5e-4


@pytest.fixture(scope="module")
def model():
    return ArmModel()


@pytest.mark.timeout(300)
def test_no_trigger_event_in_free_motion_tracking(model):
    res = run_harness(load_experiment("track_fast"), controller_overrides=OBSERVER, model=model)
    assert res.metrics["trigger_events"] == 0
    c = res.run.joint_states(T.SIG_CONTACT)
    norm = c.position[:, list(c.names).index("force_norm")]
    assert norm[c.stamp >= 0.05].max() < 1.0, norm.max()


def _push(model, t_push=2.0, T_end=4.5, F=15.0, over=None):
    """Hold at the pHRI contact pose, a constant hand force F along the push direction from t_push;
    returns (times, fired time, the observer's hand force (N, 3) and the trigger's window-averaged
    force norm (N) per step, the true force (3,), the loop). ``over``: parameters merged over."""
    q_h, u = hold_pose_and_push(model)
    params = merge(load_params_file(config_path("umvic.yaml")), merge({
        **OBSERVER, "gains": {"initial_scale": 1.0},
        "trajectory": {"type": "pattern", "home": q_h.tolist(), "home_time": 0.5, "settle_time": 0.0,
                       "pattern": ["hold"] * 7}}, over or {}))
    sim = SeaArmSim(world="free", seed=0, control_dt=DT, model=model)
    sim.reset(q_h)
    loop = ControlLoop.from_params(model, params, use_sim_time=True)
    cycle = SimCycle(sim, truth_decimation=0)
    names = tuple(sim.joint_names)
    assert names == tuple(loop.joints)  # the model order is the command order here
    t, w, avg, fired, pushed = [], [], [], None, False
    for k in range(int(round(T_end / DT))):
        st = cycle.state()
        s, ns = st.sensors, st.stamp_ns
        if st.time >= t_push and not pushed:
            sim.set_external_load(hand_force=F * u)
            pushed = True
        loop.on_motor_state(JointSample(ns, names, s.theta, s.dtheta, st.tau_applied), 0)
        loop.on_wrench(WrenchSample(ns, s.wrench), 0)
        o = loop.on_joint_state(JointSample(ns, names, s.q, s.dq, s.tau_s), 0)
        if fired is None and loop.trigger.active:
            fired = st.time
        t.append(st.time)
        w.append(loop.sensing.observer.wrench[:3].copy())
        avg.append(loop.trigger.force_norm)
        cycle.apply(np.asarray(o.tau, float))
    return np.array(t), fired, np.array(w), np.array(avg), F * u, loop


def test_a_15_N_push_is_detected_within_30_ms_and_measured_within_10_percent(model):
    t, fired, w, avg, F_true, loop = _push(model)
    assert loop.trigger.events == 1 and fired is not None
    assert 2.0 < fired <= 2.0 + 0.030, fired
    steady = (t >= 3.5) & (t <= 4.5)  # 1.5-2.5 s after the step
    err = np.linalg.norm(w[steady].mean(0) - F_true) / np.linalg.norm(F_true)
    assert err <= 0.10, err
    before = (t >= 0.05) & (t < 2.0)  # at rest: sensor noise through p, averaged over the window
    assert avg[before].max() < 1.0, avg[before].max()
