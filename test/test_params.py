"""umvic_ros/params: one schema; load_config refuses what is wrong, naming the dotted key and the reason."""

import copy
import math

import numpy as np
import pytest
import yaml

from umvic_ros.params import loader as C
from umvic_ros.params import schema as S
from umvic_ros.params import ConfigError, load_config, load_config_file
from umvic_ros.model import ArmModel
from umvic_ros.paths import config_path


@pytest.fixture(scope="module")
def model():
    return ArmModel()


@pytest.fixture()
def params():
    return yaml.safe_load(config_path("umvic.yaml").read_text())["umvic_controller"]["ros__parameters"]


def test_default_file_loads(model):
    cfg = load_config_file(config_path("umvic.yaml"), model)
    assert cfg.controller == "umvic"
    assert cfg.joint_names == model.joint_names
    assert cfg.gains.K_PM.tolist() == [200.0] * 4 + [40.0] * 3
    assert cfg.gains.ramp_time == 2.0
    assert cfg.trajectory.pattern[3] == "sinusoid"
    assert cfg.section("trigger").joints == ("left_e1", "left_w1")
    assert cfg.loop.rate_hz == 2000.0 and cfg.torque_scale == 1.0 and cfg.shadow is False
    assert [r.label.split()[0] for r in cfg.reports["gains"]] == ["nominal", "initial", "contact"]
    assert cfg.reports["gains"][0].warnings == []
    with pytest.raises(ValueError):
        cfg.gains.K_PM[0] = 1.0  # read-only


def test_per_joint_arrays_are_reordered_to_model_order(model, params):
    perm = [6, 0, 5, 1, 4, 2, 3]
    p = copy.deepcopy(params)
    p["joints"] = [params["joints"][i] for i in perm]
    p["gains"]["K_PJ"] = [float(10 * (i + 1)) for i in perm]  # K_PJ of model joint i = 10 (i + 1)
    p["gains"]["K_PM"] = [params["gains"]["K_PM"][i] for i in perm]
    for key in ("home", "pattern", "amplitude", "period", "phase", "ramp_to", "ramp_duration"):
        p["trajectory"][key] = [params["trajectory"][key][i] for i in perm]
    p["gains"]["K_PJ"] = [[300.0, 310.0, 320.0, 330.0, 80.0, 81.0, 82.0][i] for i in perm]
    cfg = load_config(p, model)
    assert cfg.gains.K_PJ.tolist() == [300.0, 310.0, 320.0, 330.0, 80.0, 81.0, 82.0]
    assert cfg.gains.K_PM.tolist() == [200.0] * 4 + [40.0] * 3
    assert cfg.trajectory.pattern == ("hold", "sinusoid", "hold", "sinusoid", "hold", "ramp", "hold")
    assert np.array_equal(cfg.to_param_order(cfg.gains.K_PJ), p["gains"]["K_PJ"])
    assert np.array_equal(cfg.from_param_order(np.array(p["gains"]["K_PJ"])), cfg.gains.K_PJ)


def test_whole_file_and_flat_names_accepted(model, params):
    whole = {"umvic_controller": {"ros__parameters": params}}
    flat = C.flatten(params)
    assert "gains.K_PM" in flat and "trajectory.home" in flat
    a, b = load_config(whole, model), load_config(flat, model)
    assert np.array_equal(a.gains.K_DJ, b.gains.K_DJ)


@pytest.mark.parametrize("key,value,match", [
    ("gains.K_XX", [1.0] * 7, r"gains\.K_XX: unknown key"),
    ("nonsense", 1, r"nonsense: unknown key"),
    ("gains.ramp_time", "2", r"gains\.ramp_time: '2' is not a number"),
    ("gains.ramp_time", True, r"gains\.ramp_time: True is not a number"),
    ("gains.ramp_time", float("nan"), r"gains\.ramp_time: nan is not finite"),
    ("gains.ramp_time", 0.0, r"gains\.ramp_time: 0 outside \(0, 600\]"),
    ("gains.K_PM", [200.0] * 6, r"gains\.K_PM: 6 values for 7 joints"),
    ("gains.K_PM", [200.0, 200.0, float("inf"), 200.0, 40.0, 40.0, 40.0], r"gains\.K_PM of left_e0: inf is not finite"),
    ("gains.K_DM", [10.0, -1.0, 10.0, 10.0, 2.0, 2.0, 2.0], r"gains\.K_DM of left_s1: -1 outside \[0, 10000\]"),
    ("gains.K_PM", 200.0, r"gains\.K_PM: 200.0 is not a list"),
    ("torque_scale", 1.5, r"torque_scale: 1.5 outside \[0, 1\]"),
    ("shadow", "no", r"shadow: 'no' is not a bool"),
    ("controller", "pid", r"controller: 'pid' is not one of"),
    ("motor_state_source", "x", r"motor_state_source: 'x' is not one of"),
    ("trajectory.pattern", ["hold"] * 6 + ["wiggle"], r"trajectory\.pattern\[6\]: 'wiggle' is not one of"),
    ("trajectory.gravity_budget_joint", "right_s1", r"trajectory\.gravity_budget_joint: 'right_s1' is not a joint"),
    ("trajectory.waypoints", [0.0] * 10, r"trajectory\.waypoints: 10 values is not a positive multiple of 7"),
    ("loop.mode", "fast", r"loop\.mode: 'fast' is not one of"),
    ("joints", ["left_s0"] * 7, r"joints: must be a permutation.*missing \['left_s1'"),
    ("trigger.window", 0, r"trigger\.window"),
    ("trigger.K_PJ_contact", [50.0], r"trigger\.K_PJ_contact: 1 values for 2 trigger joints"),
    ("umvic.conversion", "magic", r"umvic\.conversion"),
])
def test_refusals_name_the_key(model, params, key, value, match):
    with pytest.raises(ConfigError, match=match):
        load_config(C.set_dotted(params, key, value), model)


def test_missing_required(model, params):
    del params["gains"]["K_PJ"]
    with pytest.raises(ConfigError, match=r"gains\.K_PJ: required"):
        load_config(params, model)
    with pytest.raises(ConfigError, match=r"joints: required"):
        load_config({"controller": "umvic"}, model)


def test_gain_conditions_refused_through_the_loader(model, params):
    # contact set below the gravity gradient on e1: the hold equilibrium check refuses it
    params["gains"]["K_PM"] = [200.0, 200.0, 200.0, 2.0, 40.0, 40.0, 40.0]
    params["trigger"]["K_PJ_contact"] = [1.0, 10.0]
    with pytest.raises(ConfigError, match=r"contact gains: .*left_e1"):
        load_config(params, model)


def test_runtime_update_applies_or_refuses(model):
    cfg = load_config_file(config_path("umvic.yaml"), model)
    new = cfg.updated({"gains.K_PJ": [350.0, 350.0, 350.0, 350.0, 90.0, 90.0, 90.0]})
    assert new.gains.K_PJ.tolist() == [350.0] * 4 + [90.0] * 3
    assert cfg.gains.K_PJ[0] == 300.0  # the old one is unchanged
    with pytest.raises(ConfigError, match=r"gains\.K_PJ of left_w2: nan"):
        cfg.updated({"gains.K_PJ": [350.0] * 6 + [float("nan")]})
    with pytest.raises(ConfigError, match="unstable"):
        cfg.updated({"gains.K_PJ": [1.0] * 7, "gains.K_PM": [1.0] * 7})
    assert any("outside the paper's sufficient band" in w
               for w in cfg.updated({"gains.K_PJ": [1800.0] * 4 + [80.0] * 3}).warnings)


def test_descriptors_cover_every_key_of_the_default_file(model, params):
    ds = {d.name: d for d in S.descriptors(model.n)}
    for key, value in C.flatten(params).items():
        assert key in ds, key
        d = ds[key]
        expect = {bool: "bool", int: "integer", float: "double", str: "string"}.get(type(value))
        if isinstance(value, list):
            expect = "string_array" if all(isinstance(x, str) for x in value) else "double_array"
        assert d.ros_type == expect, (key, d.ros_type, expect)
    assert ds["gains.K_PM"].lo == 0.0 and ds["gains.K_PM"].hi == 1e5 and "Nm/rad" in ds["gains.K_PM"].description
    assert ds["joints"].read_only and "state_triggered" in ds["loop.mode"].choices


def test_every_schema_parameter_is_described(model):
    ds = S.descriptors(model.n)
    assert len(ds) > 40
    missing = [d.name for d in ds if len(d.description) < 10]
    assert not missing, missing
    assert len({d.name for d in ds}) == len(ds)  # no key declared twice


def test_section_given_as_a_scalar_is_refused(model, params):
    params["gains"] = 5.0
    with pytest.raises(ConfigError, match=r"gains: is a section"):
        load_config(params, model)


def test_gain_check_follows_the_configured_conversion(model, params):
    """The hold-equilibrium check belongs to the a_v1-always conversions; for "switching" only the
    paper's band applies (warned)."""
    params["gains"]["K_PM"] = [200.0, 2.0, 200.0, 200.0, 40.0, 40.0, 40.0]
    params["gains"]["K_PJ"] = [300.0, 5.0, 300.0, 300.0, 80.0, 80.0, 80.0]
    with pytest.raises(ConfigError, match="unstable"):
        load_config(params, model)
    params["umvic"]["conversion"] = "switching"
    cfg = load_config(params, model)
    rep = cfg.reports["gains"][0]
    assert rep.conversion == "switching" and math.isnan(rep.lambda_min)
    assert any("left_s1" in w and "band" in w for w in cfg.warnings)


def test_initial_bring_up_gains_are_validated(model, params):
    """At bring-up the law runs with initial_scale x the nominal gains: 0.1 x is below the
    gravity gradient of the workspace for the default gains (threshold 0.119 x), so refused."""
    params["gains"]["initial_scale"] = 0.1
    with pytest.raises(ConfigError, match=r"initial \(initial_scale = 0.1 x nominal\) gains: .*unstable.*left_s1"):
        load_config(params, model)
    params["gains"]["initial_scale"] = 0.125
    assert load_config(params, model).gains.initial_scale == 0.125
