"""One schema: every key the node declares, config/umvic.yaml holds and the loader accepts comes from
umvic_ros/params/schema.yaml, with its defaults and bounds; values outside them are refused with the
key and the reason, at start and at runtime."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from umvic_ros.control.factory import controller_names
from umvic_ros.model import ArmModel
from umvic_ros.params import ConfigError, load_config, load_config_file
from umvic_ros.params import loader as L
from umvic_ros.params import schema as S
from umvic_ros.params.update import is_runtime, updated
from umvic_ros.paths import config_path

@pytest.fixture(scope="module")
def model():
    return ArmModel()


@pytest.fixture(scope="module")
def shipped(model):
    return load_config_file(config_path("umvic.yaml"), model)


def _default_value(p, n):
    d = p.default
    if isinstance(d, tuple):
        return list(d)
    if p.kind in ("per_joint", "per_joint_str"):
        return [d] * n
    return d


def test_config_file_keys_come_from_the_schema(model):
    data = yaml.safe_load(config_path("umvic.yaml").read_text())["umvic_controller"]["ros__parameters"]
    keys = set(L.flatten(data))
    assert keys <= set(S.PARAMS), sorted(keys - set(S.PARAMS))


def test_loader_defaults_are_the_schema_defaults(model, shipped):
    """Every key not given in a set comes out as the schema's default (plain sections compared value by value)."""
    given = set(shipped.flat)
    checked = 0
    for key, p in S.PARAMS.items():
        if key in given or p.default is S.REQUIRED or p.section in ("gains", "umvic", "trigger", "esp", "task"):
            continue
        v = shipped.value(key)
        d = _default_value(p, model.n)
        if p.kind == "per_joint" and p.allow_empty and d == []:
            assert v is None, key
        elif isinstance(v, np.ndarray):
            assert np.array_equal(v, np.asarray(d, dtype=float).reshape(v.shape)), key
        elif isinstance(v, tuple):
            assert list(v) == list(d), key
        else:
            assert v == d, key
        checked += 1
    assert checked > 20
    # the typed sections keep their defaults too (spot checks: one per section)
    assert shipped.umvic.eps_dtheta == S.PARAMS["umvic.eps_dtheta"].default
    assert shipped.trigger.window == S.PARAMS["trigger.window"].default
    assert np.array_equal(shipped.esp.K_P, S.PARAMS["esp.K_P"].default)
    assert shipped.task.blend_time == S.PARAMS["task.then.blend_time"].default


def test_loader_accepts_exactly_the_schema_keys(model, shipped):
    flat = dict(shipped.flat)
    for key, p in S.PARAMS.items():
        if p.default is S.REQUIRED or key in flat or key == "joints":
            continue
        load_config(L.nest({**flat, key: _default_value(p, model.n)}), model)  # every schema key is accepted
    with pytest.raises(ConfigError, match=r"gains\.K_XX: unknown key"):
        load_config(L.nest({**flat, "gains.K_XX": [1.0] * 7}), model)
    with pytest.raises(ConfigError, match=r"nonsense: unknown key"):
        load_config(L.nest({**flat, "nonsense": 1.0}), model)


def _outside(p):
    """A value just outside the key's bounds (None when it has none)."""
    if p.kind in ("float", "int", "floats", "per_joint") and (p.lo is not None or p.hi is not None):
        if p.hi is not None and math.isfinite(p.hi):
            x = p.hi + (1 if p.kind == "int" else max(abs(p.hi) * 1e-6, 1e-9)) if not p.hi_open else p.hi
        else:
            x = p.lo - (1 if p.kind == "int" else max(abs(p.lo) * 1e-6, 1e-9)) if not p.lo_open else p.lo
        return x
    return None


@pytest.mark.parametrize("key", [k for k, p in S.PARAMS.items() if _outside(p) is not None])
def test_out_of_bounds_refused_at_start_and_at_runtime(model, shipped, key):
    p = S.PARAMS[key]
    x = _outside(p)
    if p.kind in ("floats", "per_joint"):
        n = model.n if p.kind == "per_joint" else max(len(p.default) if isinstance(p.default, tuple) else 1, 1)
        if key == "trigger.K_PJ_contact":
            n = len(shipped.trigger.joints)
        x = [float(x)] * n
    flat = dict(shipped.flat)
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_config(L.nest({**flat, key: x}), model)
    if is_runtime(key):
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            updated(shipped, {key: x})
    else:
        with pytest.raises(ConfigError, match="read-only at runtime"):
            updated(shipped, {key: x})


def test_node_declares_exactly_the_schema(ros_context):
    """The controller node's declared parameters are the schema's keys (plus use_sim_time), with the
    schema's read-only flags and its ranges."""
    from umvic_ros.nodes.controller_node import ControllerNode

    node = ControllerNode(context=ros_context)
    try:
        names = set(node._parameters) - {"use_sim_time", "start_type_description_service"}  # rclpy's own
        assert names == set(S.PARAMS), (sorted(names - set(S.PARAMS)), sorted(set(S.PARAMS) - names))
        for key, p in S.PARAMS.items():
            d = node.describe_parameter(key)
            assert d.read_only == p.read_only, key
            if p.kind == "float" and p.lo is not None and p.hi is not None and p.default is not S.REQUIRED \
                    and math.isfinite(p.default):
                assert d.floating_point_range[0].from_value == p.lo and d.floating_point_range[0].to_value == p.hi
    finally:
        node.destroy_node()


def test_controller_choices_are_the_factory_table():
    assert sorted(S.PARAMS["controller"].choices) == controller_names()


def test_esp_defaults_are_the_frozen_tuning():
    data = yaml.safe_load(config_path("controllers", "esp.yaml").read_text())
    order = data["joints"]
    names = ["left_s0", "left_s1", "left_e0", "left_e1", "left_w0", "left_w1", "left_w2"]
    for key, v in data["esp"].items():
        d = S.PARAMS[f"esp.{key}"].default
        if isinstance(v, list):
            assert list(d) == [v[order.index(j)] for j in names], key
        else:
            assert d == v, key


def test_parameter_docs_are_generated_from_the_schema():
    path = Path(__file__).resolve().parents[1] / "docs" / "parameters.md"
    assert path.read_text() == S.markdown(), "regenerate: python -m umvic_ros.params.schema > docs/parameters.md"


@pytest.mark.parametrize("name, min_units", [("umvic.yaml", 10), ("ros2_control.yaml", 1),
                                             ("baxter_hardware.yaml", 1)])
def test_config_file_comments_agree_with_the_schema(name, min_units):
    """Every key of the shipped parameter files is commented (inline or on the lines above it),
    and an inline comment that starts with a unit states the schema's unit."""
    lines = config_path(name).read_text().splitlines()
    stack: list[tuple[int, str]] = []
    unit_re = re.compile(r"^#\s*([A-Za-z][A-Za-z0-9/^*]*)(?:[ ,]|$)")
    checked = 0
    for i, line in enumerate(lines):
        m = re.match(r"^(\s*)([A-Za-z_][A-Za-z0-9_]*):(.*)$", line)
        if not m:
            continue
        indent, key, rest = len(m.group(1)), m.group(2), m.group(3)
        while stack and stack[-1][0] >= indent:
            stack.pop()
        value, _, comment = rest.partition("#")
        if not value.strip():  # a section
            stack.append((indent, key))
            continue
        path = [k for _, k in stack if k not in ("umvic_controller", "ros__parameters")] + [key]
        dotted = ".".join(path)
        p = S.PARAMS[dotted]
        above = lines[i - 1].strip().startswith("#") if i else False
        assert comment.strip() or above, f"config/{name}: {dotted} has no comment"
        um = unit_re.match("#" + comment) if comment.strip() else None
        if um and p.unit and um.group(1) in UNITS:
            assert um.group(1) == p.unit, f"{dotted}: comment says {um.group(1)!r}, the schema {p.unit!r}"
            checked += 1
    assert checked >= min_units


@pytest.mark.parametrize("name", ["ros2_control.yaml", "baxter_hardware.yaml"])
def test_the_profiles_load_over_the_shipped_values(model, name):
    """A profile is what the node validates: config/umvic.yaml under the profile's keys."""
    from umvic_ros.params.robot import over_base

    profile = L.load_params_file(config_path(name))
    flat, note = over_base(L.load_params_file(config_path("umvic.yaml")), profile)
    assert note == ""
    cfg = load_config(L.nest(flat), model)
    assert cfg.motor_state_source == "spring_torque" and cfg.loop.sync == "latest"
    assert cfg.loop.qos == "ros2_control" and not cfg.loop.require_wrench
    if name == "baxter_hardware.yaml":
        assert cfg.shadow and cfg.safety.terminal_action == "stop" and cfg.torque_scale < 1.0
        assert cfg.safety.torque_rate_max * 5e-4 < 15.0  # binds within a wrist's range in one step


def test_qos_overrides_belong_to_rclpy(model, shipped):
    flat = dict(shipped.flat)
    flat["qos_overrides./effort_controller/commands.publisher.reliability"] = "reliable"
    cfg = load_config(L.nest(flat), model)
    assert not any(k.startswith("qos_overrides") for k in cfg.flat)
    assert not any(k.startswith(S.RESERVED_PREFIXES) for k in S.PARAMS)
    with pytest.raises(ConfigError, match=r"qos_overide\.x: unknown key"):
        load_config(L.nest({**shipped.flat, "qos_overide.x": 1}), model)


#: the unit words an inline comment may start with
UNITS = {"s", "rad", "rad/s", "Nm", "Nm/rad", "Nms/rad", "J", "N", "Hz", "samples", "m", "Nm/s", "W"}
