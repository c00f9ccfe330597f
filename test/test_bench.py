"""umvic_bench step: JSON schema and sane numbers (no timing asserts: figures are printed)."""

import json
import math

import pytest

from umvic_ros.bench import cli
from umvic_ros.control.factory import controller_names

pytest.importorskip("mujoco")  # the replay states come from a closed loop on the simulator


def _check(result, n_steps):
    assert set(result["controllers"]) == set(controller_names())
    assert result["n_joints"] == 7 and result["n_steps"] == n_steps
    for name, r in result["controllers"].items():
        assert "error" not in r, (name, r)
        keys = ["step_us", "step_min_us"] + (["step_incl_prepare_us"] if r["has_prepare"] else [])
        for key in keys:
            s = r[key]
            for q in ("p50", "p99", "max"):
                assert math.isfinite(s[q]) and s[q] > 0.0, (name, key, q, s)
            assert s["p50"] <= s["p99"] <= s["max"]
        assert r["step_min_us"]["max"] <= r["step_us"]["max"], (name, r)  # the first pass is one of them
    assert result["trajectory_sample_us"]["p50"] > 0.0
    noise = result["machine_noise_us"]  # a fixed amount of work, calibrated to its length
    assert noise["reps"] >= 1 and 0 < noise["p50"] <= noise["p99"] <= noise["max"]
    assert noise["p99_over_p50"] == pytest.approx(noise["p99"] / noise["p50"])


def test_step_writes_and_prints_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    states = tmp_path / "states.npz"
    rc = cli.main(["step", "--n-steps", "300", "--record-from", "0", "--json", str(out),
                   "--save-states", str(states)])
    assert rc == 0
    result = json.loads(out.read_text())
    _check(result, 300)
    printed = capsys.readouterr().out
    assert '"controllers"' in printed and "umvic_bench step" in printed
    assert "umvic" in result["controllers"] and result["controllers"]["umvic"]["has_prepare"]
    # replaying saved states (the route for a machine without MuJoCo)
    out2 = tmp_path / "bench2.json"
    assert cli.main(["step", "--states", str(states), "--n-steps", "200", "--controllers", "umvic,motor_pd",
                     "--json", str(out2)]) == 0
    r2 = json.loads(out2.read_text())
    assert set(r2["controllers"]) == {"umvic", "motor_pd"} and r2["n_steps"] == 200
    assert r2["states"] == result["states"]
