"""Experiment files (config/experiments/*.yaml): every shipped one loads; typos, wrong types and
bad values are refused naming the key; controller parameters are config/umvic.yaml + overrides."""

from __future__ import annotations

import pytest
import yaml

from umvic_ros.experiments.config import (
    ExperimentError,
    controller_parameters,
    experiment_names,
    load_experiment,
    merge,
)
from umvic_ros.paths import config_path


def test_shipped_experiments_load():
    names = experiment_names()
    assert {"smoke", "phri_slow"} <= set(names)
    for name in names:
        exp = load_experiment(name)
        assert exp.name == name and exp.duration > 0
        params = controller_parameters(exp)
        assert params["loop"]["mode"] == ("state_triggered" if exp.mode == "lockstep" else "timer")


def test_phri_slow_overrides_only_the_trajectory():
    base = yaml.safe_load(config_path("umvic.yaml").read_text())["umvic_controller"]["ros__parameters"]
    params = controller_parameters(load_experiment("phri_slow"))
    assert params["trajectory"]["home"] == [0.0, 0.78, 0.0, 0.68, 0.0, 0.0, 0.0]
    assert params["trajectory"]["gravity_budget"] == base["trajectory"]["gravity_budget"]  # merged, not replaced
    assert params["gains"] == base["gains"] and params["trigger"] == base["trigger"]
    assert params["controller"] == "umvic"


def test_command_line_overrides():
    exp = load_experiment("smoke").with_options(controller="esp", mode="realtime", duration=0.25, seed=3)
    assert (exp.controller, exp.mode, exp.duration, exp.seed) == ("esp", "realtime", 0.25, 3)
    assert controller_parameters(exp)["controller"] == "esp"
    assert controller_parameters(exp)["loop"]["mode"] == "timer"
    with pytest.raises(ExperimentError, match="mode 'sometimes'"):
        load_experiment("smoke").with_options(mode="sometimes")
    with pytest.raises(ExperimentError, match="duration -1.0"):
        load_experiment("smoke").with_options(duration=-1.0)


@pytest.mark.parametrize("text, match", [
    ("world: free\nduration: 1.0\ndurration: 2.0\n", r"unknown keys \['durration'\]"),
    ("world: free\n", "missing key 'duration'"),
    ("world: free\nduration: one\n", "duration must be int or float"),
    ("world: free\nduration: 1.0\nseed: true\n", "seed must be int"),
    ("world: nowhere\nduration: 1.0\n", "no world 'nowhere'"),
    ("world: free\nduration: .nan\n", "finite number > 0"),
    ("- a list\n", "must be a mapping"),
])
def test_bad_files_are_refused(tmp_path, text, match):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ExperimentError, match=match):
        load_experiment(path)


def test_unknown_experiment_lists_the_known_ones():
    with pytest.raises(ExperimentError, match=r"no experiment file .*known: \[.*'smoke'"):
        load_experiment("no_such_experiment")


def test_merge_is_deep_for_mappings_and_replaces_lists():
    base = {"a": {"b": 1, "c": [1, 2]}, "d": 1}
    out = merge(base, {"a": {"c": [3]}, "e": {"f": 2}})
    assert out == {"a": {"b": 1, "c": [3]}, "d": 1, "e": {"f": 2}}
    assert base == {"a": {"b": 1, "c": [1, 2]}, "d": 1}
