"""The control loop's outputs over fixed state sequences against a stored expectation.

Three runs of ``ControlLoop`` on the Spong plant of ``plant.py`` (messages as the node gets them),
each 900 states at 2 kHz from rest, through the bring-up ramp, with the prepare-ahead after two of
every three published commands (as the node does after publishing):

* ``motor_states``: the shipped parameters (observer as the trigger's source);
* ``topic_contact``: the wrench topic as the trigger's source with a 20 N push from state 300
  (the trigger fires and the contact set applies), ``safety.torque_rate_max`` 500 Nm/s (rate
  limited steps), a torque limit below gravity at some joints (clamped steps) and ``torque_scale`` 0.8;
* ``spring_torque``: motor state from the spring torque, with invalid samples (a NaN at state
  200, q beyond its limit at states 400-409: HOLD, then recovery) and a repeated stamp at 600,
  with the realtime QoS (signals every 10th state).

The plant is driven with the STORED commands, so that the states are the same whatever the code
under test outputs and a difference cannot grow along the run. The publish flags, the counters
and the limiter's and trigger's counts must equal the stored ones exactly; the commands and every
signal except the wall-clock entries of ``~/timing`` (period, compute, state age, stamp age)
within RTOL = 1e-9 (relative) or ATOL = 1e-12: rounding from another CPU's SIMD or BLAS path is
~1e-16 relative, a change of what the loop computes is many orders above (on the machine that
wrote the file the outputs are bit for bit the same). The expectation (test/data/loop_expected.npz)
is written by ``python test/test_loop_expected.py OUT.npz`` with the code before a change on the
path; a change of the per-state path that keeps the outputs keeps it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from nodes_support import HOME, feed, short_params, state_msgs
from plant import SpongPlant
from umvic_ros.model import ArmModel
from umvic_ros.nodes.controller_node import default_params
from umvic_ros.runtime.loop import ControlLoop

EXPECTED = Path(__file__).parent / "data" / "loop_expected.npz"
STEPS = 900
DT_NS = 500_000
OFFSET = np.array([0.05, -0.05, 0.05, 0.1, 0.05, 0.1, 0.05])
PUSH = np.array([20.0, 0.0, 0.0, 0.0, 0.0, 0.0])
RTOL, ATOL = 1e-9, 1e-12

RUNS = {
    "motor_states": {},
    "topic_contact": {"trigger.wrench_source": "topic", "trigger.hold_time": 0.02, "safety.torque_rate_max": 500.0,
                      "safety.torque_limit": [12.0, 20.0, 12.0, 12.0, 3.0, 3.0, 3.0], "torque_scale": 0.8},
    "spring_torque": {"motor_state_source": "spring_torque", "loop.qos": "realtime"},
}


def _signal_vector(sig) -> np.ndarray:
    """Every signal of one Output in a fixed order (keys sorted), without ~/timing's wall-clock
    entries."""
    parts = []
    for key in sorted(sig or {}):
        v = sig[key]
        if key == "timing":
            v = v[4:]
        if key == "gains":
            parts += [np.asarray(a, dtype=float).ravel() for g in v for a in g]
        elif isinstance(v, tuple):
            parts += [np.asarray(a, dtype=float).ravel() for a in v]
        else:
            parts.append(np.asarray(v, dtype=float).ravel())
    return np.concatenate(parts) if parts else np.zeros(0)


def _hook(name: str, k: int, js, ms, ws):
    if name == "topic_contact" and 300 <= k < 500:
        ws.wrench.force.x = float(PUSH[0])
    if name == "spring_torque":
        if k == 200:
            js.position[2] = float("nan")
        if 400 <= k < 410:
            js.position[0] = 10.0
        if k == 600:
            for m in (js, ms, ws):
                m.header.stamp.nanosec -= DT_NS
    return js, ms, ws


def run(model, name: str, drive: np.ndarray | None = None) -> dict:
    """One run: {"tau": (STEPS, n) commands (NaN rows where none), "publish": (STEPS,),
    "signals": the signal vectors end to end, "signal_sizes": their lengths, "counts": JSON of the
    counters}. ``drive``: the
    plant's commands (model order; None: the loop's own)."""
    params = short_params(default_params(), **RUNS[name])
    lp = ControlLoop.from_params(model, params)
    pl = SpongPlant(model, dt=5e-4, substeps=1)
    x = pl.at_rest(HOME + OFFSET)
    K = np.asarray(model.sea.K)
    taus = np.full((STEPS, model.n), np.nan)
    publish = np.zeros(STEPS, dtype=bool)
    sig = []
    for k in range(STEPS):
        o = feed(lp, *_hook(name, k, *state_msgs(k * DT_NS, x, K)))
        tau = np.zeros(model.n)
        if o is not None:
            taus[k] = o.tau
            publish[k] = o.publish
            if o.signals:
                sig.append(_signal_vector(o.signals))
            if o.publish:
                tau[lp.cmd_from_model] = o.tau
                if k % 3:  # the node prepares ahead after publishing; every third state without it
                    lp.prepare_next(o.stamp_ns)
        if drive is not None:
            tau = drive[k]
        x = pl.step(x, tau)
    counts = dict(lp.counts, saturated=lp.limiter.saturations, rate_limited=lp.limiter.rate_limited,
                  events=lp.trigger.events, state=lp.state)
    return {"tau": taus, "publish": publish, "signals": np.concatenate(sig) if sig else np.zeros(0),
            "signal_sizes": np.array([len(v) for v in sig]), "counts": json.dumps(counts, sort_keys=True)}


@pytest.fixture(scope="module")
def model():
    return ArmModel()


@pytest.mark.parametrize("name", sorted(RUNS))
def test_loop_outputs_equal_the_stored_expectation(model, name):
    exp = np.load(EXPECTED)
    tau = exp[f"{name}/tau"]
    drive = np.zeros_like(tau)
    ok = exp[f"{name}/publish"]
    idx = ControlLoop.from_params(model, short_params(default_params())).cmd_from_model
    drive[:, idx] = np.where(ok[:, None], np.nan_to_num(tau), 0.0)
    got = run(model, name, drive)
    assert np.array_equal(got["publish"], ok)
    np.testing.assert_allclose(got["tau"], tau, rtol=RTOL, atol=ATOL, equal_nan=True, err_msg="commands")
    assert got["counts"] == str(exp[f"{name}/counts"])
    sig = exp[f"{name}/signals"]
    assert np.array_equal(got["signal_sizes"], exp[f"{name}/signal_sizes"])
    np.testing.assert_allclose(got["signals"], sig, rtol=RTOL, atol=ATOL, equal_nan=True, err_msg="signals")


def test_the_runs_cover_what_they_say(model):
    """The expectation exercises the trigger, the rate limit, the clamp, HOLD and recovery."""
    exp = np.load(EXPECTED)
    c = {name: json.loads(str(exp[f"{name}/counts"])) for name in RUNS}
    assert c["topic_contact"]["events"] >= 1 and c["topic_contact"]["rate_limited"] > 100
    assert c["spring_torque"]["state.invalid"] >= 11 and c["spring_torque"]["safety.recoveries"] >= 1
    assert c["spring_torque"]["joint_states.stamp_repeated"] == 1
    assert c["topic_contact"]["saturated"] > 100


if __name__ == "__main__":  # write the expectation: python test/test_loop_expected.py OUT.npz
    import sys

    m = ArmModel()
    out = {}
    for nm in RUNS:
        r = run(m, nm)
        out.update({f"{nm}/{k}": np.asarray(v) for k, v in r.items()})
    np.savez_compressed(sys.argv[1], **out)
