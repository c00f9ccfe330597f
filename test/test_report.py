"""umvic_report on a reduced set (every table run, 0.25 s of sim time each): the claims table is
regenerated end to end (harness -> metrics.json -> claims -> report.md), also from finished runs.
The verdicts of 0.25 s runs mean nothing (nothing has touched anything yet); the full set is
``umvic_report --out DIR``."""

from __future__ import annotations

import hashlib
import json

import pytest

pytest.importorskip("rosbags")  # bags: pip only (no rosdep key); skipped on a robot PC without it
pytest.importorskip("mujoco")  # the simulator: pip only (no rosdep key); skipped on a robot PC without it

from umvic_ros.experiments import claims as C
from umvic_ros.experiments import robustness as R
from umvic_ros.paths import config_path
from umvic_ros.report.build import build
from umvic_ros.report.cli import main

VERDICTS = {"holds", "fragile", "does not hold", "not run"}
ISSUE6_KEYS = ("passed_bar", "button_pressed", "recovery_time_s", "peak_contact_force_N", "first_contact_time_s",
               "claims")
JOBS = list(R.NOMINAL) + ["track_slow@umvic_full_model", "track_fast@umvic_full_model"] + list(R.FREE_TWINS.values())


@pytest.fixture(scope="module")
def reduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    R.run_job("phri_fast", out / "runs", duration=0.25, figures=True)  # one run with its figures
    res = build(out, jobs=JOBS, duration=0.25, workers=2, figures=False, diagnostics=False, log=lambda s: None)
    return out, res


@pytest.mark.timeout(300)
def test_reduced_set_regenerates_the_table(reduced):
    out, res = reduced
    assert not res["meta"]["failed"]
    rows = res["rows"]
    assert [r["id"] for r in rows] == list(C.TABLE)
    assert all(r["verdict"] in VERDICTS for r in rows)
    text = (out / "report.md").read_text()
    assert "World-freezing rule" in text and "| paper claim | paper figure | simulated figure | verdict |" in text
    for r in rows:
        assert r["claim"] in text
    assert "runs/phri_fast/figures/tracking.png" in text  # the figures beside the claim
    assert (out / "runs" / "phri_fast" / "figures" / "tracking.png").is_file()
    data = json.loads((out / "claims.json").read_text())
    assert [r["id"] for r in data["rows"]] == list(C.TABLE)
    # the tracking comparison is decidable even from 0.25 s runs: its ratio rows are numbers
    fm = next(r for r in rows if r["id"] == "full_model")
    assert fm["measured"] and all(v["ratio"] is not None for v in fm["measured"].values())


def test_metrics_have_the_issue6_keys_and_the_world_hash(reduced):
    out, _ = reduced
    for key in R.NOMINAL:
        m = json.loads((out / "runs" / key / "metrics.json").read_text())
        for k in ISSUE6_KEYS:
            assert k in m, (key, k)
        for j, v in m["joints"].items():
            assert "rms_error_free_rad" in v and "rms_error_contact_rad" in v and "rms_error_rad" in v
        world = config_path("worlds", f"{m['world']}.yaml").read_bytes()
        assert m["world_hash"] == hashlib.sha256(world).hexdigest() == m["world_hash_sim"]
        assert m["sim_steps"] == round(0.25 / 5e-4)
        has_bar = m["world"] in ("bar", "bar_button")
        assert (m["passed_bar"] is not None) == has_bar
        assert (m["button_pressed"] is not None) == (m["world"] == "bar_button")
    free = json.loads((out / "runs" / "hbi4#world=free" / "metrics.json").read_text())
    assert free["world"] == "free" and free["controller"] == "esp"


def test_report_reads_finished_runs(reduced, capsys):
    out, res = reduced
    (out / "report.md").unlink()
    assert main(["--out", str(out), "--read"]) == 0
    assert (out / "report.md").is_file()
    again = json.loads((out / "claims.json").read_text())["rows"]
    assert [r["verdict"] for r in again] == [r["verdict"] for r in res["rows"]]
    assert "umvic_report:" in capsys.readouterr().out


def test_energy_and_smoothness_table(reduced):
    """Every run has its row: the tank's figures for umvic (budget, floor steps, min E_psi, inflow /
    outflow, p_sse delivered), "no tank" for esp; chatter and steps for all."""
    out, _ = reduced
    text = (out / "report.md").read_text()
    assert "## Energy tank and command smoothness" in text
    lines = text.splitlines()
    for key in R.NOMINAL:
        m = json.loads((out / "runs" / key / "metrics.json").read_text())
        row = next(ln for ln in lines if ln.startswith(f"| {key} |") and ln.count("|") == 12)
        if m["controller"] == "esp":
            assert m["energy"] is None and "no tank" in row
        else:
            en = m["energy"]
            assert en["floor_steps"] == 0 and en["E_psi0_J"] > 0 and en["E_psi_min_J"] <= en["E_psi0_J"]
            assert f"| {en['floor_steps']} ({en['floor_unmet_steps']}) |" in row
        assert m["max_command_step_Nm"] is not None and m["torque_chatter_max_Nm"] is not None
