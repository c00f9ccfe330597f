"""``umvic_bench loop`` and ``umvic_bench lockstep`` run for real: every key is in the JSON with a
sane value, the counts agree with each other, and the ratios are the quotients of the figures
beside them. No timing thresholds (those figures are benchmarks, not tests); ``loop_figures`` is
checked exactly on synthetic telemetry."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from umvic_ros.bench.loop import loop_figures

PERIOD = 500_000


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def _bench(args, tmp_path, name, timeout):
    out = tmp_path / f"{name}.json"
    cmd = [sys.executable, "-m", "umvic_ros.bench.cli", *args, "--json", str(out), "--out", str(tmp_path / name),
           "--domain", os.environ["ROS_DOMAIN_ID"]]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except BaseException:  # a timeout: the nodes the bench started (own sessions) would outlive it
        subprocess.run(["pkill", "-KILL", "-f", str(tmp_path / name)], check=False)
        raise
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
    return json.loads(out.read_text())


def test_loop_figures_on_synthetic_telemetry():
    """10 slots; slot 5 skipped (step 4 overran); commands: fresh except steps 2 and 6."""
    n = 9  # steps 0..8 started, in slots 0..4 and 6..9
    slots = [0, 1, 2, 3, 4, 6, 7, 8, 9]
    deadline = np.array([(s + 1) * PERIOD for s in slots], dtype=np.int64)  # times > 0 (< 0: none)
    start = deadline + 10_000
    # state 0 60 us before step 0; state k+1 published 100 us after step k started
    pub = np.r_[start[0] - 60_000, start + 100_000].astype(np.int64)
    cmd = np.arange(n, dtype=np.int64)
    cmd[2], cmd[6] = 1, 5  # stale: the previous state's torque
    rx = pub + 200_000
    rx[2] = -1  # state 2 never answered
    tel = {"deadline": deadline, "start": start, "end": start + 50_000, "cmd": cmd, "pub": pub, "rx": rx,
           "period_ns": PERIOD}
    f = loop_figures(tel, PERIOD, 11 * PERIOD)
    c = f["counts"]
    assert (c["steps"], c["slots"], c["missed"], c["fresh"], c["stamped"]) == (9, 10, 1, 7, 9)
    assert f["missed_deadlines_pct"] == pytest.approx(10.0)
    assert f["fresh_torque_pct"] == pytest.approx(100 * 7 / 9, abs=0.01)
    assert f["period_us"]["max"] == pytest.approx(1000.0)
    assert f["period_us"]["p50"] == pytest.approx(500.0)
    assert f["rate_hz"] == pytest.approx(8 / (9 * PERIOD * 1e-9), rel=1e-3)
    assert f["round_trip_us"]["p50"] == pytest.approx(200.0)
    assert (c["states"], c["answered"]) == (9, 8)
    # age = start_k - pub[cmd_k]: step 0 60 us; fresh after a full slot 400 us, after the
    # skipped slot 900; stale (a slot older) 900 (step 2) and 1400 (step 6, across the gap)
    ages = [60, 400, 900, 400, 400, 900, 1400, 400, 400]
    assert f["state_age_us"]["p50"] == pytest.approx(400.0)
    assert f["state_age_us"]["p99"] == pytest.approx(np.percentile(ages, 99), abs=0.1)

@pytest.mark.timeout(150)
def test_bench_loop_and_lockstep_json(tmp_path, ros_domain):
    pytest.importorskip("mujoco")  # the benches run the simulator, optional on a robot PC
    # no SCHED_FIFO and no busy loops here: the suite may share the machine with other tests
    loop = _bench(["loop", "--duration", "2", "--warmup", "0.5", "--rt", "none", "--no-keep-warm"], tmp_path, "loop", 120)
    for key in ("rate_hz", "period_us", "missed_deadlines_pct", "state_age_us", "fresh_torque_pct",
                "round_trip_us", "cpu_pct"):
        assert key in loop, key
    assert set(loop["period_us"]) == {"p50", "p99", "max"}
    assert set(loop["state_age_us"]) == set(loop["round_trip_us"]) == {"p50", "p99"}
    assert set(loop["cpu_pct"]) == {"sim", "controller"}
    assert loop["rate_hz"] > 0
    for group in ("period_us", "state_age_us", "round_trip_us", "cpu_pct"):
        for k, v in loop[group].items():
            assert _finite(v) and v >= 0, (group, k, v)
    assert loop["period_us"]["p50"] <= loop["period_us"]["p99"] <= loop["period_us"]["max"]
    for k in ("missed_deadlines_pct", "fresh_torque_pct"):
        assert 0 <= loop[k] <= 100, (k, loop[k])
    c = loop["counts"]
    # 2 s at up to 2 kHz; every slot is a step or a missed deadline; commands came back
    assert 0 < c["steps"] <= c["slots"] <= c["window_s"] * 2000 + 2
    assert c["window_s"] >= 2.0
    assert c["steps"] + c["missed"] == c["slots"]
    assert 0 <= c["fresh"] <= c["stamped"] <= c["steps"]
    assert 0 < c["answered"] <= c["states"]
    assert loop["missed_deadlines_pct"] == pytest.approx(100 * c["missed"] / c["slots"], abs=1e-3)
    assert loop["fresh_torque_pct"] == pytest.approx(100 * c["fresh"] / c["steps"], abs=0.01)
    assert loop["rate_hz"] == pytest.approx(c["steps"] / c["window_s"], rel=0.05)
    assert 0 <= c["missed_in_stalls"] <= c["missed"]
    assert set(loop["cpu_threads_pct"]) == {"sim", "controller"}
    assert loop["setup"]["rt"] == "none" and loop["setup"]["keep_warm"] is False
    # the node's compute over the law's step, both measured in this invocation
    cc, law = loop["controller_compute_us"], loop["law_step_us"]
    assert 0 < cc["p50"] <= cc["p99"] and 0 < law["p50"] <= law["p99"]
    assert loop["controller_compute_over_step"] == pytest.approx(cc["p50"] / law["p50"], abs=0.01)
    assert 0 < loop["machine_noise_us"]["p50"] <= loop["machine_noise_us"]["p99"]

    ls = _bench(["lockstep", "--duration", "0.5", "--lean", "--inputs", "spring_torque"], tmp_path, "lockstep", 150)
    assert ls["setup"]["lean"] is True and ls["setup"]["inputs"] == "spring_torque"
    # the controller of the DDS run read joint_states alone (its configure line says what it reads)
    log = (tmp_path / "lockstep" / "umvic_controller.log").read_text(errors="replace")
    assert "reads joint_states" in log and "reads joint_states," not in log, log[-2000:]
    for part in ("dds", "in_process"):
        d = ls[part]
        assert d["steps"] == 1000, (part, d)
        assert _finite(d["steps_per_s"]) and d["steps_per_s"] > 0
        assert d["realtime_multiple"] == pytest.approx(d["steps_per_s"] / 2000.0, abs=1e-3)
    ip = ls["in_process"]
    assert 0 < ip["physics_cpu_us_per_step"] < ip["cpu_us_per_step"]
    assert ip["harness_over_physics"] == pytest.approx(ip["cpu_us_per_step"] / ip["physics_cpu_us_per_step"],
                                                       rel=0.01)
    assert ls["dds"]["sim_time_s"] == pytest.approx(0.5)


def _same_content(a, b) -> None:
    """Two messages of one type field by field; float64 values bit for bit (NaN payloads too)."""
    for f in a.get_fields_and_field_types():
        x, y = getattr(a, f), getattr(b, f)
        if hasattr(x, "get_fields_and_field_types"):
            _same_content(x, y)
        elif isinstance(x, float):
            assert np.float64(x).tobytes() == np.float64(y).tobytes(), f
        elif hasattr(x, "typecode") or isinstance(x, np.ndarray):
            assert np.asarray(x, float).tobytes() == np.asarray(y, float).tobytes(), f
        else:
            assert x == y, f


def test_cdr_templates_are_what_rclpy_serialises():
    """msgs.CdrJointState / CdrWrenchStamped / CdrFloat64Array / CdrClock (the per-step
    publications as bytes): rclpy reads them back as the message the setters fill with the same
    content (every field, float64 bit for bit: NaN, -0.0, inf, subnormals), and they are as long
    as serialize_message's bytes of that message (only alignment padding, which Fast-CDR leaves
    uninitialised, can differ), over random values, stamps and joint counts."""
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import deserialize_message, serialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from umvic_ros.nodes.msgs import (CdrClock, CdrFloat64Array, CdrJointState, CdrWrenchStamped, fill_float64_array,
                                      fill_joint_state, set_joint_arrays, set_stamp_ns, wrench_fill)

    def check(data, msg):
        assert isinstance(data, bytes) and len(data) == len(serialize_message(msg))
        _same_content(deserialize_message(data, type(msg)), msg)

    rng = np.random.default_rng(1)
    special = np.array([np.nan, -0.0, np.inf, -np.inf, 0.0, 5e-324])
    for n in (1, 2, 7, 9):
        names = [f"left_j{i}" * (1 + i % 3) for i in range(n)]
        cj, cw, cc = CdrJointState(JointState, names), CdrWrenchStamped(WrenchStamped), CdrClock(Clock)
        cf = CdrFloat64Array(Float64MultiArray, 3 * n + 1, label="TRUTH_LAYOUT")
        js, ws, ck = fill_joint_state(JointState(), names), WrenchStamped(), Clock()
        for trial in range(40):
            ns = int(rng.integers(0, 10**13)) if trial else 0
            p, v, e, w = (rng.standard_normal(k) for k in (n, n, n, 6))
            p[trial % n], w[trial % 6] = special[trial % 6], special[(trial + 1) % 6]
            set_stamp_ns(js.header.stamp, ns)
            check(cj.fill(ns, p, v, e), set_joint_arrays(js, p, v, e))
            set_stamp_ns(ws.header.stamp, ns)
            check(cw.fill(ns, w), wrench_fill(ws, w))
            set_stamp_ns(ck.clock, ns)
            check(cc.fill(ns), ck)
            d = np.r_[p, v, e, trial]
            cf.data[:] = d
            assert cf.bytes() == cf.fill(d)
            check(cf.bytes(), fill_float64_array(Float64MultiArray(), d, label="TRUTH_LAYOUT"))


def test_raw_reader_reads_what_rclpy_serialises():
    """msgs.RawReader (the nodes' raw state inputs): the same stamps, names and float64 values, bit
    for bit, as the samples of the message rclpy serialised; anything else goes to rclpy's
    deserializer (counted)."""
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from umvic_ros.nodes.msgs import RawReader, joint_sample, wrench_sample

    r = RawReader()
    rng = np.random.default_rng(0)
    for trial in range(200):
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = int(rng.integers(-5, 10**6)), int(rng.integers(0, 10**9))
        m.header.frame_id = "f" * int(rng.integers(0, 6))
        m.name = ["j" * int(rng.integers(1, 7)) + str(i) for i in range(int(rng.integers(0, 9)))]
        for f in ("position", "velocity", "effort"):  # empty sequences too (no padding then)
            setattr(m, f, rng.standard_normal(int(rng.integers(0, 9))).tolist())
        x = r.joint_state(serialize_message(m))
        assert x.stamp_ns == joint_sample(m).stamp_ns
        assert list(x.name) == list(m.name)
        for f in ("position", "velocity", "effort"):
            assert np.asarray(getattr(x, f)).tobytes() == np.asarray(getattr(m, f), dtype=float).tobytes(), f
        w = WrenchStamped()
        w.header.stamp.sec, w.header.frame_id = trial, "base" if trial % 2 else ""
        v = rng.standard_normal(6).tolist()
        f_, t_ = w.wrench.force, w.wrench.torque
        f_.x, f_.y, f_.z, t_.x, t_.y, t_.z = v
        y = r.wrench_stamped(serialize_message(w))
        assert y.wrench.tolist() == v == wrench_sample(w).wrench.tolist()
        assert y.stamp_ns == trial * 1_000_000_000
    assert r.fallbacks == 0
    # a robot's stream (same names, same sizes): read through the kept layout, the same values;
    # the same length with the counts split otherwise (8 + 6) is not mistaken for that layout
    names = [f"left_j{i}" for i in range(7)]
    for trial in range(50):
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = trial, 7 * trial
        m.name = names
        sizes = (7, 8, 6) if trial % 10 == 9 else (7, 7, 7)
        vals = [rng.standard_normal(k) for k in sizes]
        m.position, m.velocity, m.effort = (v.tolist() for v in vals)
        x = r.joint_state(serialize_message(m))
        assert x.stamp_ns == trial * 1_000_000_000 + 7 * trial and list(x.name) == names
        for got, want in zip((x.position, x.velocity, x.effort), vals):
            assert np.asarray(got).tobytes() == want.tobytes()
    assert r._layout is not None and r._layout[3] == tuple(names) and r.fallbacks == 0
    # bytes that do not add up (cut short) are not read as a message: the fallback (rclpy's
    # deserializer) refuses them too
    data = serialize_message(m)
    with pytest.raises(Exception):
        r.joint_state(data[: len(data) // 2])
    assert r.fallbacks == 1


def test_lockstep_cpu_and_split_pinning_are_exclusive():
    """``--cpu`` pins both processes; with ``--sim-cpu`` / ``--controller-cpu`` it is refused."""
    r = subprocess.run([sys.executable, "-m", "umvic_ros.bench.cli", "lockstep", "--cpu", "0", "--sim-cpu", "1"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "--cpu pins both processes" in r.stderr, r.stderr[-2000:]
