"""What the controller says about itself (runtime/status.py) and the safe behaviour around it,
without ROS: the loop is fed samples as the node feeds it.

* START publishes nothing, whatever the first states are;
* RUN -> HOLD -> TERMINAL -> RUN are recorded with their reasons and become INFO / WARN / ERROR
  lines; TERMINAL is ERROR in the diagnostics;
* inputs that arrive without a step (stamps that never match under ``loop.sync: exact``, no
  motor_states, repeated stamps, refused states) are named, after a grace period, throttled;
* the deactivation ramp obeys the rate limit; the deadline loop counts missed slots.
"""

from __future__ import annotations

import numpy as np
import pytest

from nodes_support import HOME, feed, short_params, state_msgs
from plant import SpongPlant
from umvic_ros.model import ArmModel
from umvic_ros.nodes.controller_node import default_params
from umvic_ros.nodes.msgs import joint_sample
from umvic_ros.runtime import deadline, status
from umvic_ros.runtime.loop import ControlLoop
from umvic_ros.runtime.safety import HOLD, RUN, START, TERMINAL, TorqueLimiter, ramp_to_zero

S = 1_000_000_000


@pytest.fixture(scope="module")
def model():
    return ArmModel()


def make_loop(model, **over) -> ControlLoop:
    return ControlLoop.from_params(model, short_params(default_params(), **over), use_sim_time=True)


def at_rest(model):
    return SpongPlant(model).at_rest(HOME)


def states(model, x, k, **kw):
    return state_msgs(S + k * 500_000, x, model.sea.K, **kw)


def test_start_publishes_nothing_on_refused_states(model):
    loop = make_loop(model)
    x = at_rest(model)
    js, ms, ws = states(model, x, 0)
    js.position[3] = float("nan")
    out = feed(loop, js, ms, ws)
    assert out is not None and not out.publish and loop.state == START
    out = feed(loop, *states(model, x, 1))  # the first valid state starts the law, and commands
    assert out.publish and loop.state == RUN


def test_transitions_are_recorded_with_their_reasons(model):
    loop = make_loop(model, **{"safety.hold_time": 0.01, "safety.recovery_samples": 5})
    x = at_rest(model)
    k = 0
    for _ in range(10):
        feed(loop, *states(model, x, k))
        k += 1
    for _ in range(30):  # 15 ms of a NaN on e1: HOLD, then TERMINAL after 10 ms
        js, ms, ws = states(model, x, k)
        js.position[3] = float("nan")
        feed(loop, js, ms, ws)
        k += 1
    assert loop.state == TERMINAL
    for _ in range(6):
        feed(loop, *states(model, x, k))
        k += 1
    assert loop.state == RUN
    lines, seen = status.transition_lines(loop, 0)
    assert seen == 4
    assert [lv for lv, _ in lines] == [status.INFO, status.WARN, status.ERROR, status.WARN]
    assert lines[0][1].startswith("RUN at t = 0.000 s: the law started from the measured pose")
    assert lines[1][1].startswith("HOLD at t = 0.005 s: joint_states: position non-finite for ['left_e1']")
    assert "TERMINAL at t = 0.015 s after HOLD" in lines[2][1] and "left_e1" in lines[2][1] \
        and "terminal_action zero: publishing zero torque" in lines[2][1]
    assert "recovered from TERMINAL after 5 valid samples" in lines[3][1]
    assert status.transition_lines(loop, seen) == ([], seen)  # nothing new
    parts = {p: (lv, msg) for p, lv, msg, _ in status.diagnostic_parts(loop, "active", {}, {})}
    assert parts["loop"] == (status.DIAG_OK, RUN)


def test_terminal_and_hold_are_error_and_warn_in_the_diagnostics(model):
    loop = make_loop(model)
    for state, level in ((HOLD, status.DIAG_WARN), (TERMINAL, status.DIAG_ERROR), (START, status.DIAG_OK)):
        loop.safety.state = state
        (part, lv, msg, kv), = [p for p in status.diagnostic_parts(loop, "active", {"lifecycle": "active"}, {})
                                if p[0] == "loop"]
        assert (lv, msg, kv["lifecycle"]) == (level, state, "active")
    assert status.diagnostic_parts(None, "unconfigured", {}, {}) == \
        [("loop", status.DIAG_OK, "unconfigured", {"lifecycle": "unconfigured"})]


def test_mismatched_stamps_are_named_after_the_grace_time_then_throttled(model):
    loop = make_loop(model)
    x = at_rest(model)
    watch = status.StallWatch(period=5.0, grace=2.0)
    received = dict.fromkeys(status.INPUTS, 0)
    said = []
    for k in range(40):  # 8 s of checks every 0.2 s, 100 states between two, the wrench 0.137 ms late
        for i in range(100):
            js, ms, ws = states(model, x, 100 * k + i)
            ws.header.stamp.nanosec += 137_000
            assert feed(loop, js, ms, ws) is None
            for t in received:
                received[t] += 1
        text = watch.check(loop, received, 0.2 * k, "/joint_states")
        if text:
            said.append((0.2 * k, text, 100 * k + i))
    assert loop.steps == 0
    assert [t for t, _, _ in said] == pytest.approx([2.0, 7.0])
    _, text, last = said[0]
    assert "/joint_states arrives" in text and "loop.sync: exact waits for joint_states, motor_states, wrench" \
        in text and "loop.sync: latest" in text
    ns = last * 500_000  # after the whole second 1 s
    assert f"joint_states 1.{ns:09d} s, motor_states 1.{ns:09d} s, wrench 1.{ns + 137_000:09d} s" in text, text


def test_the_other_reasons_for_no_step(model):
    x = at_rest(model)
    loop = make_loop(model)
    rec = {"joint_states": 10, "motor_states": 0, "wrench": 10}
    assert "no motor_states received" in status.no_step_reason(loop, rec)
    loop = make_loop(model, **{"loop.sync": "latest"})
    js, ms, ws = states(model, x, 0)
    feed(loop, js, ms, ws)
    loop.on_joint_state(joint_sample(js), 0)  # the same stamp again
    rec = dict.fromkeys(status.INPUTS, 2)
    assert "1 joint_states dropped for a repeated or earlier stamp" in status.no_step_reason(loop, rec)
    # spring torque from an effort the driver does not have (ros2_control writes NaN)
    loop = make_loop(model, **{"motor_state_source": "spring_torque", "loop.sync": "latest"})
    watch = status.StallWatch(grace=0.0)
    js, _, _ = states(model, x, 0)
    js.effort = [float("nan")] * 7
    watch.check(loop, {"joint_states": 0}, 0.0)
    loop.on_joint_state(joint_sample(js), 0)
    text = watch.check(loop, {"joint_states": 1}, 1.0)
    assert "every state is refused" in text and "effort non-finite" in text \
        and "map_interface_to_joint_state.effort" in text
    watch = status.StallWatch(grace=0.0)
    assert watch.check(loop, {"joint_states": 0}, 0.0) is None
    assert "nothing received on /robot/joint_states" in watch.check(make_loop(model), {"joint_states": 0}, 1.0,
                                                                    "/robot/joint_states")


def test_what_a_step_waits_for(model):
    cfg = make_loop(model).cfg
    assert status.waits_for(cfg) == ("joint_states, motor_states and wrench with identical stamps "
                                     "(loop.sync: exact)")
    cfg = make_loop(model, **{"motor_state_source": "spring_torque", "loop.sync": "latest"}).cfg
    assert status.waits_for(cfg) == "each joint_states (loop.sync: latest)"
    cfg = make_loop(model, **{"loop.mode": "timer"}).cfg
    assert status.waits_for(cfg) == "the latest joint_states and motor_states, every 1/2000 s (timer)"
    text = status.summary(make_loop(model, shadow=True), "the arm")
    assert text.startswith("robot: the arm; joints ['left_s0'") and "SHADOW" in text


def test_the_node_reads_the_inputs_the_parameters_use(model):
    """status.inputs_used: what the node subscribes to (nodes/controller_node.py)."""
    assert status.inputs_used(make_loop(model).cfg) == ("joint_states", "motor_states", "wrench")
    spring = {"motor_state_source": "spring_torque", "loop.sync": "latest", "loop.require_wrench": False}
    assert status.inputs_used(make_loop(model, **spring).cfg) == ("joint_states",)  # the observer's trigger
    assert status.inputs_used(make_loop(model, **spring, **{"trigger.wrench_source": "topic"}).cfg) == \
        ("joint_states", "wrench")
    assert status.inputs_used(make_loop(model, **spring, **{"trigger.wrench_source": "topic",
                                                            "trigger.enabled": False}).cfg) == ("joint_states",)
    assert status.inputs_used(make_loop(model, **{"loop.require_wrench": False}).cfg) == \
        ("joint_states", "motor_states")


def test_the_gain_notes_of_one_set_are_one_line(model):
    cfg = make_loop(model).cfg
    notes = status.config_notes(cfg.warnings)
    # the shipped file: 7 initial K_PJ band notes, 2 contact ones, 2 contact Gershgorin notes (one per joint)
    assert len(cfg.warnings) == 11 and len(notes) == 4
    assert notes[0].startswith("initial (initial_scale = 0.25 x nominal) gains: K_PJ outside the paper's sufficient "
                               "band (29) for left_s0 75, left_s1 75")
    assert notes[1].startswith("contact gains: K_PJ outside the paper's sufficient band (29) for left_e1 10, left_w1 4")
    assert notes[2].startswith("contact gains: left_e1: c = ") and notes[3].startswith("contact gains: left_w1: c = ")
    assert status.config_notes(["something else"]) == ["something else"]


def test_the_ramp_to_zero_obeys_the_rate_limit():
    lim = TorqueLimiter(np.array([50.0, 15.0]), 2000.0, 5e-4)
    assert ramp_to_zero(lim, 5e-4) == []
    lim.limit(np.array([-10.0, 10.0]), 5e-4)
    lim.tau_prev = np.array([40.0, -15.0])
    ramp = ramp_to_zero(lim, 5e-4)
    steps = np.abs(np.diff(np.vstack([[40.0, -15.0], ramp]), axis=0))
    assert steps.max() <= 1.0 + 1e-12 and len(ramp) == 40 and not ramp[-1].any()
    assert not lim.tau_prev.any()


def test_the_deadline_loop_counts_missed_slots(monkeypatch):
    """A fake clock (1 us per reading, as if busy-waiting): each step takes 0.2 ms, the fourth
    1.3 ms (two slots of 0.5 ms missed)."""
    now = [0]

    class Clock:
        @staticmethod
        def monotonic_ns():
            now[0] += 1000
            return now[0]

        @staticmethod
        def sleep(s):
            now[0] += int(s * 1e9)

    monkeypatch.setattr(deadline, "time", Clock)
    tel = type("T", (), {"cycles": 0, "missed": 0})()
    starts = []

    def step():
        starts.append(now[0])
        now[0] += 1_300_000 if len(starts) == 4 else 200_000

    deadline.run_on_deadlines(500_000, lambda: len(starts) < 6, step, tel)
    assert tel.cycles == 6 and tel.missed == 2
    slots = [round(t / 500_000) for t in starts]  # each step starts in its slot (within 1 us readings)
    assert slots == [1, 2, 3, 4, 7, 8] and all(t % 500_000 <= 2000 for t in starts), starts


def test_the_exit_line_has_no_nan_without_steps(model):
    loop = make_loop(model)
    assert status.exit_line(loop, {"joint_states": 3}) == "exit: no step ran (messages received: {'joint_states': 3})"
    assert status.exit_line(None, {}) == "exit: not configured"
    feed(loop, *states(model, at_rest(model), 0))
    assert status.exit_line(loop, {}).startswith('loop {"compute_ms_p50"')
