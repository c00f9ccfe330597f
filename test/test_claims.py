"""Claims logic (umvic_ros/experiments/claims.py, robustness.py), the experiment files' rules
and the bar-then-button switch (control/task.py). No simulation here except one FK check."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rosbags")  # bags: pip only (no rosdep key); skipped on a robot PC without it

import yaml

from umvic_ros.params import ConfigError, load_config
from umvic_ros.control.task import SwitchedTrajectory, with_task
from umvic_ros.control.trajectory import WaypointTrajectory
from umvic_ros.experiments import claims as C
from umvic_ros.experiments import robustness as R
from umvic_ros.experiments.config import controller_parameters, load_experiment
from umvic_ros.paths import config_path


@pytest.fixture(scope="module")
def arm():
    from umvic_ros.model import ArmModel

    return ArmModel()


# ----------------------------------------------------------------------------- helpers
def test_contact_intervals_merge_short_gaps_and_close_at_the_end():
    ev = [{"time": 0.0, "contact": False}, {"time": 1.0, "contact": True}, {"time": 1.5, "contact": False},
          {"time": 1.6, "contact": True}, {"time": 2.0, "contact": False}, {"time": 3.0, "contact": True}]
    assert C.contact_intervals(ev, 4.0) == [[1.0, 2.0], [3.0, 4.0]]  # 0.1 s gap < MERGE_GAP_S merged


def test_recovery_time_is_measured_from_contact_end_and_needs_the_hold():
    t = np.arange(0.0, 6.0, 0.001)
    err = np.zeros((t.size, 1))
    err[(t > 1.0) & (t < 2.3), 0] = 0.05  # the error decays 0.3 s after the contact ended at 2.0
    err[(t > 2.6) & (t < 2.7), 0] = 0.05  # a blip: the hold (0.5 s) restarts after it
    rec = C.recovery(t, err, [[1.0, 2.0]], np.array([0.002]))
    assert rec[0] == pytest.approx(0.7, abs=2e-3)
    err[t > 1.0, 0] = 0.05  # never recovers
    cens: list = []
    assert C.recovery(t, err, [[1.0, 2.0]], np.array([0.002]), cens) == [None] and cens == []
    assert C.recovery(t, err, [[1.0, 4.0]], np.array([0.002]), cens) == [None] and cens == [0]  # 2 s left


def test_overshoot_after_release_is_along_the_release_deflection():
    """Two joints: the push moves a 0.1 rad and b 0.01 rad; after the release a swings back through
    the reference to -0.02 and b, pulled by the coupling, to -0.015 (1.5 x its own deflection).
    Along the release deflection the overshoot is (0.1 * 0.02 + 0.01 * 0.015) / |e_r|^2 = 0.213:
    the arm swung 21 % of the way back through; b's excursion is kept in rad, not as a ratio."""
    t = np.arange(0.0, 6.0, 0.001)
    err = np.zeros((t.size, 2))
    push = (t >= 1.0) & (t < 2.0)
    err[push] = [0.1, 0.01]
    err[(t >= 2.2) & (t < 2.4)] = [-0.02, -0.015]
    r = C.release_overshoot(t, err, [[1.0, 2.0]], ["a", "b"])[0]
    assert r["deflection_rad"] == pytest.approx({"a": 0.1, "b": 0.01})
    assert r["overshoot"] == pytest.approx((0.1 * 0.02 + 0.01 * 0.015) / (0.1**2 + 0.01**2))
    assert r["opposite_excursion_rad"] == pytest.approx({"a": 0.02, "b": 0.015})
    err[(t >= 5.5)] = [-0.09, 0.0]  # later than OVERSHOOT_WINDOW_S after the release: not counted
    assert C.release_overshoot(t, err, [[1.0, 2.0]], ["a", "b"])[0]["overshoot"] == pytest.approx(r["overshoot"])


def test_phri_claim_needs_every_push_recovered_and_a_small_overshoot():
    phri = C.RUN_CLAIMS["phri_slow"][0]
    rel = [{"overshoot": 0.1, "deflection_norm_rad": 0.1}, {"overshoot": 0.2, "deflection_norm_rad": 0.05}]
    ok = {"trigger_events": 2, "recovery_times_s": [1.5, 1.1], "release": rel}
    assert phri(ok)["holds"] is True
    assert phri({**ok, "recovery_times_s": [1.5, None]})["holds"] is False  # censored or not: not recovered
    assert phri({**ok, "trigger_events": 1})["holds"] is False  # one push did not drop the gains
    assert phri({**ok, "release": [rel[0], {"overshoot": 0.31}]})["holds"] is False
    assert phri({**ok, "recovery_times_s": []})["holds"] is False


def test_impact_window_takes_the_peak_of_the_50_ms_after_contact():
    t = np.arange(0.0, 1.0, 0.0005)
    tau = np.zeros((t.size, 2))
    tau[t > 0.52, 0] = -20.0  # inside [0.5, 0.55]
    tau[t > 0.56, 1] = 30.0  # after the window
    pk = C.impact_window(t, tau, 0.5)
    assert pk[0] == 20.0 and pk[1] == 0.0
    assert C.impact_window(t, tau, None) is None


def _m(**kw):
    return {"claims": [], **kw}


def test_ic_claims_and_verdicts():
    ic2 = C.RUN_CLAIMS["bar_button_ic2"][0]
    assert ic2({"passed_bar": True, "button_pressed": False})["holds"] is True
    assert ic2({"passed_bar": False, "button_pressed": False})["holds"] is False
    assert ic2({"passed_bar": None, "button_pressed": False})["holds"] is None
    metrics = {"bar_button_ic2": {"claims": [ic2({"passed_bar": True, "button_pressed": False})]},
               "bar_button_ic3": {"claims": [C.RUN_CLAIMS["bar_button_ic3"][0]({"passed_bar": True,
                                                                                 "button_pressed": False})]}}
    rows = {r["id"]: r for r in C.evaluate_claims(metrics, {"ic2": {"flips": ["bar_button_ic2#seed=1"]}})}
    assert rows["ic2"]["verdict"] == "fragile"  # holds, but one variant flips it
    assert rows["ic3"]["verdict"] == "does not hold"
    assert rows["ic1"]["verdict"] == "not run"


def test_impact_claim_uses_the_wrist_limit():
    esp = C.RUN_CLAIMS["hbi4"][0]
    assert esp({"impact": {"peak_cmd_Nm": {"left_w1": 15.5}}})["holds"] is True
    assert esp({"impact": {"peak_cmd_Nm": {"left_w1": 14.9}}})["holds"] is False
    assert C.RUN_CLAIMS["hbi2"][0]({"impact": {"peak_cmd_Nm": {"left_w1": 14.9}}})["holds"] is True
    assert esp({"impact": None})["holds"] is None
    slow = {"hbi1": {"claims": [C.RUN_CLAIMS["hbi1"][0]({"impact": {"peak_cmd_Nm": {"left_w1": 3.0}}})]},
            "hbi3": {"claims": [C.RUN_CLAIMS["hbi3"][0]({"impact": None})]}}
    row = next(r for r in C.evaluate_claims(slow) if r["id"] == "impact_slow")
    assert row["verdict"] == "not run"  # undecidable (no contact in hbi3), not "does not hold"


def test_full_model_claim_ratio_band():
    def run(e):
        return {"joints": {j: {"rms_error_rad": e} for j in C.TRACKED}}

    ok = {"track_slow": run(1e-3), "track_fast": run(2e-3), "track_slow@umvic_full_model": run(0.8e-3),
          "track_fast@umvic_full_model": run(1.5e-3)}
    row = next(r for r in C.evaluate_claims(ok) if r["id"] == "full_model")
    assert row["verdict"] == "holds"
    ok["track_fast@umvic_full_model"] = run(1.0e-3)  # ratio 2 > 1.5
    row = next(r for r in C.evaluate_claims(ok) if r["id"] == "full_model")
    assert row["verdict"] == "does not hold"


def test_robustness_flags_a_flip(tmp_path):
    hold = {"claims": [{"holds": True, "measured": {}}]}
    flip = {"claims": [{"holds": False, "measured": {}}]}
    metrics = {"bar_button_ic2": hold, "bar_button_ic2#seed=1": flip, "bar_button_ic2#seed=2": hold}
    res = R.evaluate(metrics, tmp_path)
    assert res["ic2"]["flips"] == ["bar_button_ic2#seed=1"]
    assert "bar_button_ic2#threshold=3.0" in res["ic2"]["missing"]


def test_job_keys_parse():
    assert R.parse_key("bar_button_ic2#threshold=3.0") == ("bar_button_ic2", {"controller_overrides": {
        "trigger": {"force_threshold": 3.0}}})
    assert R.parse_key("hbi4#world=free") == ("hbi4", {"world": "free"})
    assert R.parse_key("track_fast@esp") == ("track_fast", {"controller": "esp"})
    assert R.parse_key("bar_button_ic2#contact=200.0:2.0:300.0:4.0") == ("bar_button_ic2", {"controller_overrides": {
        "trigger": {"K_PJ_contact": [], "contact": {"K_PM": [200.0, 2.0], "K_PJ": [300.0, 4.0]}}}})
    with pytest.raises(ValueError, match="unknown variant"):
        R.parse_key("hbi4#gain=3")
    for k in R.all_jobs():  # every job names a shipped experiment
        load_experiment(R.parse_key(k)[0])


# ----------------------------------------------------------------------- experiment files
def _data(name):
    return yaml.safe_load(config_path("experiments", f"{name}.yaml").read_text())


def test_ic_files_differ_only_in_trigger_keys_and_use_the_worlds_thresholds():
    world = yaml.safe_load(config_path("worlds", "bar_button.yaml").read_text())
    lo, hi = world["button"]["probe"]["trigger_thresholds_N"]
    d = {i: _data(f"bar_button_ic{i}") for i in (1, 2, 3)}
    trig = {i: d[i]["controller_params"].pop("trigger") for i in d}
    for i in d:
        d[i].pop("description")
    assert d[1] == d[2] == d[3]
    assert trig[1] == {"enabled": False}
    assert trig[2] == {"force_threshold": lo} and trig[3] == {"force_threshold": hi}


def test_hbi_files_differ_only_in_controller_period_and_duration():
    d = {i: _data(f"hbi{i}") for i in (1, 2, 3, 4)}
    assert [d[i]["controller"] for i in d] == ["umvic", "umvic", "esp", "esp"]
    for i in d:
        for k in ("controller", "description", "duration"):
            d[i].pop(k)
        d[i]["controller_params"]["trajectory"].pop("period")
    assert d[1] == d[2] == d[3] == d[4]


def test_task_bar_numbers_are_the_worlds_resolved_bar(arm):
    pytest.importorskip("mujoco")  # the simulator is optional on a robot PC
    from umvic_ros.sim.worlds import load_world

    b = load_world("bar_button", arm).resolved["bar"]
    for i in (1, 2, 3):
        task = _data(f"bar_button_ic{i}")["controller_params"]["task"]
        np.testing.assert_allclose(task["bar_center"], b["center"], atol=2e-6)
        np.testing.assert_allclose(task["bar_normal"], b["normal"], atol=2e-6)
        assert task["bar_radius"] == b["radius"]
        assert task["then"]["waypoints"] == [load_world("bar_button", arm).resolved["button"]["pose"][k]
                                             for k in range(7)]


# --------------------------------------------------------------------------- the switch
def _task_cfg(arm, **over):
    exp = load_experiment("bar_button_ic3")
    params = controller_parameters(exp)
    params["task"].update(over)
    return load_config(params, arm)


def test_switch_happens_on_the_controllers_fk_and_keeps_the_reference_c4(arm):
    pytest.importorskip("mujoco")  # the simulator is optional on a robot PC
    from umvic_ros.sim.worlds import load_world

    cfg = _task_cfg(arm)
    w = load_world("bar_button", arm)
    first = WaypointTrajectory(w.path(0.0), 0.0, times=[4.0], waypoints=[w.path(0.85)])
    traj = with_task(cfg.task, arm, first)
    assert isinstance(traj, SwitchedTrajectory)
    # measured poses along the path: below the bar the rule is false, beyond it (f 0.7) true
    assert traj.observe(1.0, w.path(0.6)) is False and not traj.switched
    ts = 2.0
    assert traj.observe(ts, w.path(0.7)) is True and traj.t_switch == ts
    assert traj.observe(ts + 0.1, w.path(0.7)) is False  # once
    h = 1e-5
    before = first.sample(ts - h)
    D1 = np.array([[*x] for x in (before.q, before.dq, before.ddq, before.d3q)])
    r = traj.sample(ts + h)
    D2 = np.array([[*x] for x in (r.q, r.dq, r.ddq, r.d3q)])
    np.testing.assert_allclose(D1, D2, atol=1e-3)  # continuous up to q''' across the switch
    end = traj.sample(ts + 3.0 + 1.0).q
    np.testing.assert_allclose(end, w.resolved["button"]["pose"], atol=1e-12)  # the button pose
    # the derivatives are those of q_d inside the blend (Leibniz)
    t = ts + 0.2
    num = (traj.sample(t + 1e-6).q.copy() - traj.sample(t - 1e-6).q.copy()) / 2e-6
    np.testing.assert_allclose(traj.sample(t).dq, num, rtol=1e-5, atol=1e-8)


def test_the_loops_reference_sample_is_reused_until_the_task_switches(arm):
    """runtime.reference.LastSample: the sample prepared for t serves the step at t (no second
    sample) while the task trajectory has not switched; once it has, a sample taken before the
    switch is not served (the task's ``revision``)."""
    pytest.importorskip("mujoco")
    from umvic_ros.runtime.reference import LastSample
    from umvic_ros.sim.worlds import load_world

    w = load_world("bar_button", arm)
    first = WaypointTrajectory(w.path(0.0), 0.0, times=[4.0], waypoints=[w.path(0.85)])
    traj = with_task(_task_cfg(arm).task, arm, first)
    calls = []
    sample = traj.sample
    traj.sample = lambda t: (calls.append(t), sample(t))[1]
    ls = LastSample()
    ts, t = 2.0, 2.2
    q1 = ls.take(traj, t).q.copy()  # trajectory 1 at t, before any switch
    assert traj.observe(1.0, w.path(0.6)) is False
    assert ls.at(traj, t) is traj.ref and calls == [t]  # not switched: reused, not sampled again
    assert traj.observe(ts, w.path(0.7)) is True
    q2 = ls.at(traj, t).q.copy()
    assert calls == [t, t]  # switched: sampled again
    assert np.abs(q2 - q1).max() > 1e-6  # inside the blend q_d at t is no longer trajectory 1's
    np.testing.assert_array_equal(q2, sample(t).q)
    assert ls.at(traj, t) is traj.ref and len(calls) == 2  # and reused again after the switch


def test_task_config_is_validated(arm):
    with pytest.raises(ConfigError, match="bar_normal"):
        _task_cfg(arm, bar_normal=[0.0, 0.0, 0.0])
    with pytest.raises(ConfigError, match="waypoint_times"):
        _task_cfg(arm, then={"waypoints": [0.0, 0.6, 0.0, 0.5, 0.0, 0.0, 0.0], "waypoint_times": [],
                             "blend_time": 0.5})
    with pytest.raises(ConfigError, match="outside"):
        _task_cfg(arm, then={"waypoints": [0.0, 9.0, 0.0, 0.5, 0.0, 0.0, 0.0], "waypoint_times": [3.0],
                             "blend_time": 0.5})
    off = load_config(controller_parameters(load_experiment("hbi1")), arm)
    assert with_task(off.task, arm, "traj") == "traj"  # no task: the trajectory as is


def test_task_switch_time_and_margin_from_the_recorded_states(arm):
    """The switch is the first recorded state whose wrist FK is beyond the bar; the margin is the
    largest (p - c) . n - r over the run (negative when the wrist never got past)."""
    from types import SimpleNamespace

    from umvic_ros.bags.reader import JointStateSeries

    q_b = np.array([0.0, 0.9, 0.0, 0.8, 0.0, 0.0, 0.0])
    q_a = np.array([0.0, 0.6, 0.0, 0.5, 0.0, 0.0, 0.0])
    pb, pa = arm.frame_pose(q_b, "left_wrist")[0], arm.frame_pose(q_a, "left_wrist")[0]
    d = float(np.linalg.norm(pa - pb))
    n = (pa - pb) / d
    c = 0.5 * (pa + pb)
    Q = np.array([q_b] * 50 + [q_a] * 30)
    st = np.arange(len(Q)) * 1e-3
    js = JointStateSeries(st, st, tuple(arm.joint_names), Q, np.zeros_like(Q), np.zeros_like(Q))
    run = SimpleNamespace(joint_states=lambda spec: js)
    task = {"enabled": True, "frame": "left_wrist", "bar_center": c.tolist(), "bar_normal": (3.0 * n).tolist(),
            "bar_radius": 0.01}
    t, margin = C._task_switch(run, SimpleNamespace(controller_params={"task": task}))
    assert t == pytest.approx(0.050) and margin == pytest.approx(0.5 * d - 0.01, abs=1e-9)
    t, margin = C._task_switch(SimpleNamespace(joint_states=lambda spec: JointStateSeries(
        st[:50], st[:50], tuple(arm.joint_names), Q[:50], Q[:50] * 0, Q[:50] * 0)), SimpleNamespace(
        controller_params={"task": task}))
    assert t is None and margin == pytest.approx(-0.5 * d - 0.01, abs=1e-9)
    assert C._task_switch(run, SimpleNamespace(controller_params={})) == (None, None)
