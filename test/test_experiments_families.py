"""Each experiment family once through DDS (umvic_experiment's runner: sea_arm_sim,
umvic_controller and the recorder as processes, lockstep) on a reduced duration, against the
in-process harness on the same experiment and duration: the same metrics.json keys, and the
same numbers (lockstep is deterministic and both run the same sim, ControlLoop and controller
code, so every recorded state, command and signal agrees bit for bit at the same stamp, and
metrics.json number for number when the recorder lost nothing). ROS domain: conftest's
``ros_domain`` (UMVIC_ROS_DOMAIN_RANGE=80-99 for engineer F's range)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("rosbags")  # bags: pip only (no rosdep key); skipped on a robot PC without it
pytest.importorskip("mujoco")  # the simulator: pip only (no rosdep key); skipped on a robot PC without it

from umvic_ros.experiments.config import load_experiment
from umvic_ros.experiments.harness import run_harness
from umvic_ros.experiments.runner import run_experiment

#: family -> the experiment run through DDS (the others of a family differ only in parameters)
FAMILIES = {
    "track": "track_fast",
    "compare": "compare_full_model",
    "phri": "phri_fast",
    "bar_button": "bar_button_ic2",
    "hbi": "hbi4",
}
DURATION = 0.25  # s of sim time (500 lockstep steps)
#: keys only a DDS run can have (transport figures) or only the harness adds
TRANSPORT_KEYS = {"messages_published", "messages_recorded", "messages_lost", "messages_published_source",
                  "recorder_repaired", "diagnostics", "wall_time_s", "sim_steps_per_wall_s", "transport",
                  "effective_world_hash", "signal_samples", "cpu_time_s", "world_hash_sim"}


def _numbers(x, prefix=""):
    """Flatten a metrics mapping into {dotted key: number or None}."""
    out = {}
    if isinstance(x, dict):
        for k, v in x.items():
            out.update(_numbers(v, f"{prefix}{k}."))
    elif isinstance(x, list):
        for i, v in enumerate(x):
            out.update(_numbers(v, f"{prefix}{i}."))
    elif isinstance(x, (int, float)) and not isinstance(x, bool):
        out[prefix[:-1]] = float(x)
    else:
        out[prefix[:-1]] = x
    return out


@pytest.mark.timeout(240)
@pytest.mark.parametrize("family", list(FAMILIES))
def test_family_runs_through_dds_like_the_harness(family, tmp_path, ros_domain):
    exp = load_experiment(FAMILIES[family]).with_options(duration=DURATION)
    dds = run_experiment(exp, tmp_path / "dds", domain_id=ros_domain, figures=False, log=lambda s: None)
    mem = run_harness(exp)
    on_disk = json.loads((tmp_path / "dds" / "metrics.json").read_text())
    assert on_disk == json.loads(json.dumps(dds.metrics))
    a, b = dds.metrics, mem.metrics
    assert set(b) - TRANSPORT_KEYS <= set(a), sorted(set(b) - set(a) - TRANSPORT_KEYS)
    assert a["sim_steps"] == b["sim_steps"] == round(DURATION / 5e-4)
    assert a["world_hash"] == b["world_hash"] and a["controller"] == b["controller"] == exp.controller
    # per step, at every stamp the bag has: the same states, commands and law output (bit-identical
    # in lockstep: same code, same seed, same message flow)
    from umvic_ros.bags.run import Run
    from umvic_ros.bags.run import match_stamps
    from umvic_ros.runtime import topics as T

    bag = Run(tmp_path / "dds" / "bag")
    for spec in (T.JOINT_STATES, T.MOTOR_STATES, T.TORQUE_COMMAND_STAMPED, T.SIG_TAU, T.SIG_Q_D, T.SIG_GAINS):
        x, y = bag.joint_states(spec), mem.run.joint_states(spec)
        assert x is not None, (f"{spec.name}: nothing recorded; recorded {a['messages_recorded']}, "
                               f"lost {a['messages_lost']}")
        ia, ib = match_stamps(x.stamp, y.stamp)
        assert len(ia) >= 0.5 * a["sim_steps"], (spec.name, len(ia))
        assert x.names == y.names
        for fld in ("position", "velocity", "effort"):
            np.testing.assert_allclose(getattr(x, fld)[ia], getattr(y, fld)[ib], rtol=0, atol=1e-9,
                                       err_msg=f"{spec.name}.{fld}")
    # where the recorder lost nothing (the usual case), metrics.json agrees number for number
    lost = [k for k, v in a["messages_lost"].items() if v]
    if not lost and a["duration_s"] == pytest.approx(b["duration_s"]):
        na = _numbers({k: v for k, v in a.items() if k not in TRANSPORT_KEYS})
        nb = _numbers({k: v for k, v in b.items() if k not in TRANSPORT_KEYS})
        for k in sorted(set(na) & set(nb)):
            va, vb = na[k], nb[k]
            if isinstance(va, float) and isinstance(vb, float):
                assert va == pytest.approx(vb, rel=1e-9, abs=1e-12), k
            else:
                assert va == vb, k
    assert np.isfinite(a["joints"]["left_w1"]["rms_error_rad"])
