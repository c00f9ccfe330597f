"""Property-based fuzzing of the controller node's input path (ControlLoop, as the subscription
callbacks call it): whatever arrives, every command is finite, inside the torque limits and
inside the rate limit; valid input still gives the law's output."""

import math

import numpy as np
import pytest

pytest.importorskip("hypothesis")  # rosdep key python3-hypothesis (test_depend); skipped where it is not installed

from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st

from nodes_support import HOME, JOINTS, as_sample, feed, short_params, state_msgs
from plant import SpongPlant
from umvic_ros.model import ArmModel
from umvic_ros.nodes.controller_node import default_params
from umvic_ros.runtime.loop import ControlLoop

MODEL = ArmModel()
PARAMS = short_params(default_params())
K = np.asarray(MODEL.sea.K)
LIM = np.asarray(MODEL.sea.tau_max)
RATE = 50000.0
DT = 5e-4

weird = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64),
                  st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, 5.0, -5.0]))
faults = st.lists(st.tuples(
    st.integers(0, 149),                                   # step
    st.sampled_from(["js_value", "ms_value", "wr_value", "js_names", "js_length", "stamp_back",
                     "drop_js", "drop_ms", "drop_wr", "extra_names"]),
    st.integers(0, 6),                                     # joint
    st.sampled_from(["position", "velocity", "effort"]),
    weird), max_size=12)


def mutate(k, js, ms, ws, fs):
    drop = set()
    for step, kind, j, field, v in fs:
        if step != k:
            continue
        if kind == "js_value":
            a = list(getattr(js, field))
            if j < len(a):  # an earlier fault of this step may have shortened it (js_length)
                a[j] = v
            setattr(js, field, a)
        elif kind == "ms_value":
            f = field if field != "effort" else "velocity"
            a = list(getattr(ms, f))
            if j < len(a):
                a[j] = v
            setattr(ms, f, a)
        elif kind == "wr_value":
            setattr(ws.wrench.force, "xyz"[j % 3], v)
        elif kind == "js_names":
            names = list(js.name); names[j] = names[(j + 1) % 7]; js.name = names
        elif kind == "js_length":
            setattr(js, field, list(getattr(js, field))[:j])
        elif kind == "stamp_back":
            js.header.stamp.sec, js.header.stamp.nanosec = 0, 0
        elif kind == "extra_names":
            js.name = list(js.name) + ["head_pan"]
            for f in ("position", "velocity", "effort"):
                setattr(js, f, list(getattr(js, f)) + [v])
        else:
            drop.add(kind[5:])
    return js, ms, ws, drop


@pytest.mark.timeout(600)
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(fs=faults)
def test_every_command_is_finite_limited_and_rate_limited(fs):
    lp = ControlLoop.from_params(MODEL, PARAMS)
    pl = SpongPlant(MODEL, dt=DT, substeps=1)
    x = pl.at_rest(HOME)
    prev = None
    prev_stamp = None
    for k in range(150):
        js, ms, ws = state_msgs(k * 500_000, x, K)
        js, ms, ws, drop = mutate(k, js, ms, ws, fs)
        outs = []
        for name, cb, m in (("ms", lp.on_motor_state, ms), ("wr", lp.on_wrench, ws), ("js", lp.on_joint_state, js)):
            if name not in drop:
                o = cb(as_sample(m), k * 500_000)
                if o is not None:
                    outs.append(o)
        assert len(outs) <= 1
        tau = np.zeros(7) if not outs else np.asarray(outs[0].tau)
        if outs:
            assert np.all(np.isfinite(tau)), (k, tau)
            assert np.all(np.abs(tau) <= LIM + 1e-12), (k, tau)
            if prev is not None:
                # the rate limit over the stamp gap since the previous command (one period minimum)
                gap = max((outs[0].stamp_ns - prev_stamp) * 1e-9, DT)
                assert np.all(np.abs(tau - prev) <= RATE * gap + 1e-9), (k, tau - prev)
            prev, prev_stamp = tau, outs[0].stamp_ns
            x = pl.step(x, tau)
        else:
            x = pl.step(x, np.zeros(7) if prev is None else prev)


# ====================================================================================== issue 7 item 5
# The properties below complete the fuzzing: for valid (but adversarial) input the command IS
# the core's output through the documented limiter; invalid input gives the safe behaviour and
# recovery after safety.recovery_samples valid samples (the core restarted from the measured
# pose); malformed references and parameter updates never produce a bad command; stale state
# reaches the safe behaviour within two stale periods.
from umvic_ros.params import flatten, load_config  # noqa: E402
from umvic_ros.control.interface import MeasuredState
from umvic_ros.params import build_controller  # noqa: E402
from umvic_ros.control.trajectory import make_trajectory  # noqa: E402
from umvic_ros.runtime.safety import HOLD, RUN, TERMINAL  # noqa: E402

RECOVERY = 5
STEPS = 160
PARAMS_EQ = short_params(default_params(), **{"trigger.enabled": False, "safety.recovery_samples": RECOVERY})
QMIN, QMAX, DQMAX = (np.asarray(a, dtype=float) for a in (MODEL.q_min, MODEL.q_max, MODEL.dq_max))
DEFL = 1.5 * LIM / K  # safety.deflection_factor x tau_max / K
VALID_KINDS = ["q_edge", "dq_edge", "defl_edge", "permute", "extra", "wrench_ok", "wrench_bad", "stamp_jump"]
INVALID_KINDS = ["js_nonfinite", "ms_nonfinite", "js_duplicate", "js_short", "q_beyond", "dq_beyond", "defl_beyond"]
NO_STEP_KINDS = ["drop_js", "drop_ms", "drop_wr", "stamp_back"]
events = st.lists(st.tuples(st.integers(0, STEPS - 1), st.sampled_from(VALID_KINDS + INVALID_KINDS + NO_STEP_KINDS),
                            st.integers(0, 6), st.floats(-1.0, 1.0), st.sampled_from([math.nan, math.inf, -math.inf])),
                  max_size=25)


def adversarial(js, ms, ws, evs, rng_perm):
    """Apply this step's events to the messages (values in model order as built by state_msgs,
    then names permuted / extra joints added). Returns (js, ms, ws, kinds applied, the model-
    order q, dq, th, dth, effort the messages carry)."""
    kinds = set()
    q, dq, eff = list(js.position), list(js.velocity), list(js.effort)
    th, dth = list(ms.position), list(ms.velocity)
    # the invalidating events last: a valid edge value written after them on the same entry would
    # make the step valid while the test expects it invalid (Hypothesis found js_nonfinite + dq_edge)
    for kind, j, frac, bad in sorted(evs, key=lambda e: e[0] in INVALID_KINDS):
        kinds.add(kind)
        if kind == "q_edge":    # q at the guard (limit + margin), th moved with it (same deflection)
            edge = (QMAX[j] + 0.049) if frac >= 0 else (QMIN[j] - 0.049)
            th[j] += edge - q[j]
            q[j] = edge
        elif kind == "dq_edge":
            dq[j] = 0.999 * 1.5 * DQMAX[j] * frac
        elif kind == "defl_edge":
            th[j] = q[j] + 0.999 * DEFL[j] * frac
        elif kind == "q_beyond":
            th[j] += (QMAX[j] + 0.06) - q[j]
            q[j] = QMAX[j] + 0.06
        elif kind == "dq_beyond":
            dq[j] = 1.51 * DQMAX[j] * (1.0 if frac >= 0 else -1.0)
        elif kind == "defl_beyond":
            th[j] = q[j] + 1.51 * DEFL[j] * (1.0 if frac >= 0 else -1.0)
        elif kind == "js_nonfinite":
            [q, dq, eff][int(abs(frac) * 2.99)][j] = bad
        elif kind == "ms_nonfinite":
            [th, dth][int(abs(frac) * 1.99)][j] = bad
        elif kind == "wrench_ok":
            setattr(ws.wrench.force, "xyz"[j % 3], 499.0 * frac / math.sqrt(3.0))
        elif kind == "wrench_bad":
            setattr(ws.wrench.force, "xyz"[j % 3], bad if frac < 0 else 600.0)
    js.position, js.velocity, js.effort = q, dq, eff
    ms.position, ms.velocity = th, dth
    vals = tuple(np.array(a, dtype=float) for a in (q, dq, th, dth, eff))
    if "js_duplicate" in kinds:
        names = list(js.name)
        names[0] = names[1]
        js.name = names
    if "js_short" in kinds:
        js.velocity = list(js.velocity)[:-1]
    for m, on in ((js, "permute" in kinds), (ms, "permute" in kinds)):
        if on:  # the same values under a permutation of the names
            perm = rng_perm.permutation(7)
            for f in ("position", "velocity", "effort"):
                a = list(getattr(m, f))
                if len(a) == 7:
                    setattr(m, f, [a[i] for i in perm])
            m.name = [list(m.name)[i] for i in perm]
    if "extra" in kinds:
        for m in (js, ms):
            m.name = list(m.name) + ["right_s0", "head_pan"]
            for f in ("position", "velocity", "effort"):
                setattr(m, f, list(getattr(m, f)) + [math.nan, 1e300])  # garbage in ignored joints
    return js, ms, ws, kinds, vals


def limiter(tau, prev, dt, lim=LIM, rate=RATE):
    """The documented output map: clamp to the torque limit, then to prev +- rate * dt."""
    c = np.clip(tau, -lim, lim)
    if prev is not None:
        c = np.clip(np.clip(c, prev - rate * dt, prev + rate * dt), -lim, lim)
    return c


@pytest.mark.timeout(600)
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(evs=events, seed=st.integers(0, 2 ** 16))
# a command clamped at the torque limit (q at the guard's edge) and a stamp jump on the next step:
# the tank charges the clamped command sent, so the core must be told it too (found by Hypothesis)
@example(evs=[(0, "q_edge", 0, 0.0, math.nan)] + [(55, "q_edge", 0, 0.0, math.nan), (56, "stamp_jump", 0, 0.0, math.nan)],
         seed=0)
def test_valid_input_gives_the_core_output_and_invalid_input_the_safe_behaviour(evs, seed):
    """Per step: the loop runs the law exactly when the input allows it (valid now, and running
    or recovery_samples valid samples since the last invalid one); then its command equals the
    core (a separate instance, restarted where the loop restarts: from the measured pose, and
    told the command sent, as the loop tells its law: ``applied``) through the limiter; otherwise
    the command is g(q_last) or zero through the rate limit."""
    lp = ControlLoop.from_params(MODEL, PARAMS_EQ)
    core = build_controller("umvic", MODEL, PARAMS_EQ)
    assert tuple(lp.joints) == tuple(MODEL.joint_names)  # commands in model order (core.applied below)
    cfg = load_config(PARAMS_EQ, MODEL)
    pl = SpongPlant(MODEL, dt=DT, substeps=1)
    rng = np.random.default_rng(seed)
    x = pl.at_rest(HOME)
    traj = None
    running, valid_run, attempted, n_refused = False, 0, False, 0
    prev, prev_t = None, None
    stamp = 0
    n_run = n_safe = 0
    for k in range(STEPS):
        mine = [(kind, j, f, b) for s, kind, j, f, b in evs if s == k]
        stamp += 500_000 + (int(rng.integers(1, 300_000_000)) if any(e[0] == "stamp_jump" for e in mine) else 0)
        js, ms, ws = state_msgs(stamp, x, K)
        js, ms, ws, kinds, (q, dq, th, dth, eff) = adversarial(js, ms, ws, mine, rng)
        if "stamp_back" in kinds:
            js.header.stamp.sec, js.header.stamp.nanosec = 0, 0
        outs = [cb(as_sample(m), stamp) for name, cb, m in (("ms", lp.on_motor_state, ms), ("wr", lp.on_wrench, ws),
                                                 ("js", lp.on_joint_state, js)) if f"drop_{name}" not in kinds]
        outs = [o for o in outs if o is not None]
        stepped = not (kinds & set(NO_STEP_KINDS))  # a dropped topic or a stale stamp: no exact sync, no step
        assert len(outs) == (1 if stepped else 0), (k, kinds)
        if not stepped:
            x = pl.step(x, np.zeros(7) if prev is None else prev)
            continue
        o = outs[0]
        t = stamp * 1e-9
        valid = not (kinds & set(INVALID_KINDS))
        valid_run = valid_run + 1 if valid else 0
        expect_run = valid and (running or valid_run >= RECOVERY or not attempted)
        s = MeasuredState(q, dq, th, dth, None)
        if expect_run and not running:  # (re)start from the measured pose, unless its trajectory is refused
            attempted = True
            try:
                traj = make_trajectory(cfg.trajectory, cfg.model, q.copy(), t, check="homing")
                core.reset(t, s)
            except (ValueError, KeyError):  # e.g. q inside the guard's margin but outside the limits
                expect_run, valid_run = False, 0
                n_refused += 1
        mode = int(o.signals["timing"][6])
        assert (mode == 0) == expect_run, (k, kinds, mode, valid_run)
        dt = DT if prev_t is None else min(max(t - prev_t, 0.0), 0.1)
        if expect_run:
            tau = np.asarray(core.step(t, s, traj.sample(t)).tau, dtype=float)
            # bring-up: the rate limit starts from the measured spring torque (joint_states effort)
            p0 = prev if prev is not None else np.clip(eff, -LIM, LIM)
            np.testing.assert_allclose(o.tau, limiter(tau, p0, dt), rtol=0, atol=1e-9, err_msg=f"step {k} {kinds}")
            core.applied(np.asarray(o.tau))  # the tank charges the command sent (command order = model order here)
            n_run += 1
        else:
            assert lp.state in (HOLD, TERMINAL, "start")
            n_safe += 1
        running = expect_run
        tau_o = np.asarray(o.tau)
        assert np.all(np.isfinite(tau_o)) and np.all(np.abs(tau_o) <= LIM + 1e-12)
        if prev is not None:
            assert np.all(np.abs(tau_o - prev) <= RATE * dt + 1e-9), (k, kinds)
        # the loop's time of the previous step: not set by a first step in the safe state
        prev, prev_t = tau_o, (t if (prev_t is not None or expect_run) else None)
        x = pl.step(x, tau_o)
    assert n_run > 0
    assert lp.counts.get("trajectory.refused", 0) == n_refused


# ------------------------------------------------------------------ references through the topic path
from builtin_interfaces.msg import Duration  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

from umvic_ros.runtime.loop import WATCHDOG_PERIOD  # noqa: E402

ref_value = st.one_of(st.floats(-4.0, 4.0), st.sampled_from([math.nan, math.inf, -math.inf, 1e300]))
ref_point = st.fixed_dictionaries({
    "pos": st.one_of(st.lists(st.floats(-0.3, 0.3), min_size=7, max_size=7),     # offsets from HOME
                     st.lists(ref_value, min_size=6, max_size=8)),                # absolute, often bad
    "vel": st.one_of(st.just([]), st.lists(st.one_of(st.floats(-3.0, 3.0), ref_value), min_size=6, max_size=8)),
    "acc": st.one_of(st.just([]), st.lists(st.floats(-50.0, 50.0), min_size=7, max_size=7)),
    "t": st.one_of(st.floats(-0.1, 2.0), st.just(0.0)),
})
malformed_reference = st.fixed_dictionaries({
    "names": st.sampled_from(["model", "permuted", "missing", "duplicate", "extra"]),
    "points": st.lists(ref_point, min_size=0, max_size=4),
    "stamp": st.sampled_from(["zero", "now", "past", "future"]),
})
# well-formed ones (names matched, increasing times), some beyond the joint or velocity limits
good_point = st.fixed_dictionaries({
    "pos": st.lists(st.one_of(st.floats(-0.3, 0.3), st.floats(-2.5, 2.5)), min_size=7, max_size=7),
    "vel": st.one_of(st.just([]), st.lists(st.floats(-0.5, 0.5), min_size=7, max_size=7),
                     st.lists(st.floats(-5.0, 5.0), min_size=7, max_size=7)),
    "acc": st.just([]),
    "t": st.floats(0.01, 0.5),
})


def _increasing(points):
    t = 0.0
    for p in points:
        t += p["t"]
        p["t"] = t
    return points


good_reference = st.fixed_dictionaries({
    "names": st.sampled_from(["model", "permuted", "extra"]),
    "points": st.lists(good_point, min_size=1, max_size=3).map(_increasing),
    "stamp": st.sampled_from(["zero", "now", "future"]),
})
reference = st.one_of(malformed_reference, good_reference, good_reference)


def trajectory_msg(r, t_now, rng):
    m = JointTrajectory()
    order = list(range(7))
    if r["names"] == "permuted":
        order = list(rng.permutation(7))
    names = [JOINTS[i] for i in order]
    if r["names"] == "missing":
        names = names[:-1] + ["head_pan"]
    elif r["names"] == "duplicate":
        names[1] = names[0]
    elif r["names"] == "extra":
        names = names + ["right_e1"]
    m.joint_names = names
    ts = {"zero": 0.0, "now": t_now, "past": max(t_now - 1.0, 0.0), "future": t_now + 0.5}[r["stamp"]]
    m.header.stamp.sec, m.header.stamp.nanosec = int(ts), int(round((ts % 1.0) * 1e9)) % 1_000_000_000
    for p in r["points"]:
        pt = JointTrajectoryPoint()
        pos = list(p["pos"])
        if len(pos) == 7 and all(abs(v) <= 2.5 for v in pos):  # offsets from HOME
            pos = [float(HOME[i] + pos[i]) for i in order]
        pt.positions = [float(v) for v in pos] + ([0.0] * (len(names) - len(pos)) if r["names"] == "extra" and len(pos) == 7 else [])
        pt.velocities = [float(v) for v in p["vel"]] + ([0.0] if r["names"] == "extra" and len(p["vel"]) == 7 else [])
        pt.accelerations = [float(v) for v in p["acc"]]
        tt = max(p["t"], 0.0)
        pt.time_from_start = Duration(sec=int(tt), nanosec=int((tt % 1.0) * 1e9))
        m.points.append(pt)
    return m


@pytest.mark.timeout(600)
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(refs=st.lists(st.tuples(st.integers(0, 299), reference), min_size=1, max_size=8), seed=st.integers(0, 2 ** 16))
def test_malformed_and_adversarial_references_never_give_a_bad_command(refs, seed):
    """JointTrajectory messages (bad names, lengths, values, times, stamps) through on_reference
    during a run: each is refused (counted by reason) or accepted; the reference in use stays
    finite, the loop keeps running, every command is finite, inside the limits and the rate limit."""
    lp = ControlLoop.from_params(MODEL, PARAMS)
    pl = SpongPlant(MODEL, dt=DT, substeps=1)
    rng = np.random.default_rng(seed)
    x = pl.at_rest(HOME)
    prev = None
    sent = 0
    for k in range(300):
        for step, r in refs:
            if step == k and k > 0:
                lp.on_reference(as_sample(trajectory_msg(r, (k - 1) * DT, rng)), k * 500_000)
                sent += 1
        o = feed(lp, *state_msgs(k * 500_000, x, K))
        tau = np.asarray(o.tau)
        assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= LIM + 1e-12), k
        if prev is not None:
            assert np.all(np.abs(tau - prev) <= RATE * DT + 1e-9), k
        assert lp.state == RUN, (k, lp.counts, getattr(lp, "last_error", ""))
        assert np.all(np.isfinite(o.signals["q_d"][0])), k
        prev = tau
        x = pl.step(x, tau)
    counted = sum(v for key, v in lp.counts.items() if key.startswith("reference."))
    assert counted == sent, lp.counts
    for key in lp.counts:
        if key.startswith("reference."):
            event(key)


# ------------------------------------------------------------------ runtime parameter updates
def _arr(el, n=7):
    return st.lists(el, min_size=n, max_size=n)


gain_el = st.one_of(st.floats(0.0, 2000.0), st.sampled_from([-1.0, 0.0, math.nan, math.inf, 1e9]))
update = st.one_of(
    st.tuples(st.sampled_from(["gains.K_PM", "gains.K_DM", "gains.K_PJ", "gains.K_DJ", "umvic.p_d",
                               "safety.torque_limit"]),
              st.one_of(_arr(gain_el), st.lists(st.floats(0.0, 500.0), min_size=0, max_size=9),
                        st.just("300.0"), st.just([True] * 7))),
    st.tuples(st.sampled_from(["gains.ramp_time", "torque_scale", "safety.torque_rate_max", "safety.hold_time",
                               "safety.wrench_max", "trigger.force_threshold", "trigger.hold_time",
                               "loop.stale_timeout", "loop.stale_periods"]),
              st.one_of(st.floats(-10.0, 1e5), st.sampled_from([math.nan, math.inf]), st.integers(-5, 5),
                        st.just("1.0"), st.none())),
    st.tuples(st.sampled_from(["safety.recovery_samples", "trigger.window", "loop.signal_decimation"]),
              st.one_of(st.integers(-10, 200000), st.floats(0.0, 10.0), st.just("20"))),
    st.tuples(st.sampled_from(["shadow", "safety.terminal_action", "controller", "loop.mode", "joints",
                               "gains.K_XX", "safety.torque_rate", "trigger.joints"]),
              st.one_of(st.booleans(), st.sampled_from(["zero", "stop", "esp", "timer", "halt"]), st.integers(0, 2))),
)
# valid updates (K_PJ inside the sufficient band, scale, limits), usually accepted
valid_gain = st.one_of(
    st.tuples(st.just("gains.K_PJ"), _arr(st.floats(250.0, 350.0), 4).map(lambda a: a + [80.0, 80.0, 80.0])),
    st.tuples(st.just("torque_scale"), st.floats(0.2, 1.0)),
    st.tuples(st.just("safety.torque_limit"), st.lists(st.floats(0.3, 1.0), min_size=7, max_size=7).map(
        lambda f: [float(a * b) for a, b in zip(f, LIM)])),
    st.tuples(st.just("safety.torque_rate_max"), st.floats(1000.0, 1e5)),
    st.tuples(st.just("shadow"), st.booleans()),
    st.tuples(st.just("safety.hold_time"), st.floats(0.0, 1.0)),
)


@pytest.mark.timeout(600)
@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ups=st.lists(st.tuples(st.integers(1, 249), st.lists(st.one_of(update, valid_gain, valid_gain), min_size=1, max_size=2)),
                    min_size=1, max_size=10))
def test_runtime_parameter_updates_are_refused_with_the_key_or_applied_and_commands_stay_safe(ups):
    """Random runtime updates (wrong types, lengths, NaN, out of range, unsafe or read-only, and
    valid ones) through try_update, the path of the parameter service: a refusal names the key
    and changes nothing; every command stays finite, inside the CURRENT torque limit and rate
    limit (a lowered torque limit applies at once: it may step faster than the rate limit)."""
    lp = ControlLoop.from_params(MODEL, PARAMS)
    pl = SpongPlant(MODEL, dt=DT, substeps=1)
    x = pl.at_rest(HOME)
    prev = None
    accepted = refused = 0
    for k in range(250):
        for step, changes in ups:
            if step != k:
                continue
            ch = dict(changes)
            before = dict(lp.cfg.flat)
            reason = lp.try_update(ch)
            if reason is None:
                accepted += 1
                for key, v in ch.items():
                    assert dict(lp.cfg.flat)[key] == (list(v) if isinstance(v, tuple) else v)
            else:
                refused += 1
                assert isinstance(reason, str) and any(key in reason or key.split(".")[-1] in reason for key in ch), \
                    (ch, reason)
                after = dict(lp.cfg.flat)
                assert after.keys() == before.keys() and all(
                    np.array_equal(np.asarray(after[n], dtype=object), np.asarray(before[n], dtype=object))
                    for n in before), ch
        o = feed(lp, *state_msgs(k * 500_000, x, K))
        tau = np.asarray(o.tau)
        lim = lp.limiter.lim
        assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= np.minimum(lim, LIM) + 1e-12), k
        if prev is not None and o.publish:
            allowed = np.maximum(lp.cfg.safety.torque_rate_max * DT, np.abs(prev) - lim)
            assert np.all(np.abs(tau - prev) <= allowed + 1e-9), k
        prev = tau
        x = pl.step(x, np.where(np.isfinite(tau), tau, 0.0))
    assert accepted + refused == sum(1 for _ in ups)
    event(f"updates accepted: {accepted > 0}, refused: {refused > 0}")


# ------------------------------------------------------------------ stale state, timing
@pytest.mark.timeout(300)
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(timeout=st.one_of(st.floats(WATCHDOG_PERIOD, 0.3), st.just(0.0)), periods=st.floats(1.5, 40.0),
       period=st.floats(0.0005, 0.02), jitter=st.floats(0.0, 0.5), hold=st.floats(0.0, 0.2),
       action=st.sampled_from(["zero", "stop"]), phase=st.floats(0.0, 1.0), seed=st.integers(0, 1000))
def test_stale_state_reaches_the_safe_behaviour_within_two_stale_periods_and_recovers(
        timeout, periods, period, jitter, hold, action, phase, seed):
    """States arrive every ``period`` s (wall clock, jittered), then stop. The watchdog, called
    every WATCHDOG_PERIOD as the node's timer does, must not call fresh state stale, must HOLD
    g(q_last) within two stale periods, go to the terminal action hold_time later (within one
    watchdog period), and the loop recovers after recovery_samples valid samples."""
    params = short_params(default_params(), **{"loop.stale_timeout": timeout, "loop.stale_periods": periods,
                                               "safety.hold_time": hold, "safety.terminal_action": action,
                                               "safety.recovery_samples": 5})
    lp = ControlLoop.from_params(MODEL, params)
    pl = SpongPlant(MODEL, dt=DT, substeps=1)
    rng = np.random.default_rng(seed)
    x = pl.at_rest(HOME)
    wall = 0
    for k in range(30):
        wall += int(period * 1e9 * (1.0 + jitter * (rng.random() - 0.5)))
        o = feed(lp, *state_msgs(k * 500_000, x, K), recv_ns=wall)
        x = pl.step(x, np.asarray(o.tau))
    stale = lp.stale_timeout()
    if timeout > 0:
        assert stale == timeout
    else:
        assert stale >= params["loop"].get("stale_min", 0.01)
    assert stale >= WATCHDOG_PERIOD
    last = wall
    g = MODEL.gravity(lp.q_last)
    prev = np.asarray(o.tau)
    t_hold = t_term = None
    w = last + int(phase * WATCHDOG_PERIOD * 1e9)
    while w < last + int((2 * stale + hold + 0.1) * 1e9):
        out = lp.watchdog(0, w)
        age = (w - last) * 1e-9
        if out is None:
            assert age <= stale + 1e-9 and lp.state == RUN, (age, stale)
        else:
            assert age > stale - 1e-9, (age, stale)  # never before the timeout
            tau = np.asarray(out.tau)
            assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= LIM + 1e-12)
            if lp.state == HOLD:
                t_hold = t_hold if t_hold is not None else age
                # towards g(q_last) at the rate limit (wall time between watchdog outputs)
                assert np.all(np.abs(tau - g) <= np.abs(prev - g) + 1e-9)
            else:
                assert lp.state == TERMINAL
                t_hold = t_hold if t_hold is not None else age  # hold_time 0: straight through
                t_term = t_term if t_term is not None else age
                assert out.publish == (action == "zero")
            prev = tau
        w += int(WATCHDOG_PERIOD * 1e9)
    assert t_hold is not None and t_hold <= 2 * stale + 1e-9, (t_hold, stale)
    assert t_term is not None and hold - 1e-9 <= t_term - t_hold <= hold + WATCHDOG_PERIOD + 1e-9, (t_term, t_hold, hold)
    # recovery: valid samples again; the law runs after recovery_samples of them
    modes = []
    for k in range(30, 40):
        w += int(period * 1e9)
        o = feed(lp, *state_msgs(k * 500_000, x, K), recv_ns=w)
        modes.append(lp.state)
        assert np.all(np.isfinite(o.tau))
        x = pl.step(x, np.asarray(o.tau))
    assert modes[:4] == [TERMINAL] * 4 and modes[4:] == [RUN] * 6, modes
    event(f"automatic timeout: {timeout == 0}; detected in (1, 1.5] stale periods: {t_hold <= 1.5 * stale}")
    assert lp.counts["safety.recoveries"] == 1


@pytest.mark.parametrize("point, stamp, kind", [
    # found by the fuzzing above: points inside the limits, but the quintic to them is too fast
    ({"pos": [0.0] * 6 + [1.0], "vel": [], "acc": [], "t": 0.25}, "zero", "reference.reference_out_of_limits"),
    # ... or a point at time 0 away from the reference in use: q_d would jump
    ({"pos": [0.0, 0.0, 0.0, 0.25, 0.0, 0.0, 0.0], "vel": [], "acc": [], "t": 0.0}, "zero", "reference.reference_jump"),
    # a past stamp: the whole trajectory is over, q_d would jump to its end
    ({"pos": [0.0, 0.0, 0.0, 0.05, 0.0, 0.0, 0.0], "vel": [], "acc": [], "t": 0.5}, "past", "reference.reference_jump"),
    # the same, slow enough and from now: accepted
    ({"pos": [0.0, 0.0, 0.0, 0.05, 0.0, 0.0, 0.0], "vel": [], "acc": [], "t": 0.5}, "zero", "reference.accepted"),
])
def test_infeasible_references_are_refused(point, stamp, kind):
    lp = ControlLoop.from_params(MODEL, PARAMS)
    pl = SpongPlant(MODEL, dt=DT, substeps=1)
    x = pl.at_rest(HOME)
    for k in range(2400):  # 1.2 s: homing (1 s) done, the past stamp is then after the epoch
        if k == 2300:
            lp.on_reference(as_sample(trajectory_msg({"names": "model", "points": [dict(point)], "stamp": stamp},
                                                     (k - 1) * DT, np.random.default_rng(0))), 0)
            assert lp.counts.get(kind) == 1, lp.counts
        o = feed(lp, *state_msgs(k * 500_000, x, K))
        x = pl.step(x, np.asarray(o.tau))
    assert lp.state == RUN and lp.counts.get("state.invalid", 0) == 0, lp.counts
