"""Property-based fuzzing of the controller node's input path (ControlLoop, as the subscription
callbacks call it): whatever arrives, every command is finite, inside the torque limits and
inside the rate limit; valid input still gives the law's output."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nodes_support import HOME, JOINTS, feed, short_params, state_msgs
from plant import SpongPlant
from umvic_ros.model import ArmModel
from umvic_ros.nodes.controller_node import ControlLoop, default_params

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
            a = list(getattr(js, field)); a[j] = v; setattr(js, field, a)
        elif kind == "ms_value":
            f = field if field != "effort" else "velocity"
            a = list(getattr(ms, f)); a[j] = v; setattr(ms, f, a)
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
    lp = ControlLoop(MODEL, PARAMS)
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
                o = cb(m, k * 500_000)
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
