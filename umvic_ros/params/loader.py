"""Validate a parameter set against the schema and build the typed sections, once.

    cfg = load_config(mapping, model)          # the ``ros__parameters`` content (or the whole file)
    cfg = load_config_file(path, model)
    cfg.controller, cfg.torque_scale           # top-level keys
    cfg.gains.K_PM                             # per-joint arrays in MODEL joint order (read-only)
    cfg.trajectory.pattern                     # tuple of str, model order
    cfg.section("trigger")                     # a section's typed value (sections.BUILDERS)
    cfg.warnings                               # accepted but noteworthy (e.g. gains outside (29))
    cfg2 = cfg.updated({"gains.K_PJ": [...]})  # a changed set, re-validated as a whole

Input: the nested mapping of the YAML file, flat dotted ROS names ("gains.K_PJ"), or a mix; a
mapping ``{"umvic_controller": {"ros__parameters": {...}}}`` is unwrapped. Per-joint arrays are
given in the order of the ``joints`` key (the order of torque_command) and come out in the
model's order (``model.joint_names``); ``cfg.to_param_order`` maps back.

Keys under ``schema.RESERVED_PREFIXES`` (``qos_overrides.``: rclpy's QoS overrides) are left
out: they are not the schema's, rclpy validates them.

Refused (``ConfigError``, message = dotted key + reason): unknown keys or sections, wrong types
(a bool is not a number; an int is accepted for a float), wrong lengths, NaN/inf, values out of
range or not among the choices, ``joints`` not a permutation of the model's joints, and what the
cross-section checks refuse (``sections.CHECKS``: the gain conditions, the reference, limits).

A section none of whose keys is given and whose per-joint defaults are for another number of
joints (``esp``: the Baxter tuning) is left out as a ``MissingSection``: a controller that uses it
raises the ``ArmDefaultError`` naming the key to give.

``partial=True`` (tests, benchmarks, one controller built from a few sections): ``joints``
defaults to the model's order, a section absent from the mapping that cannot stand on its
defaults (a required key, or its builder refuses the defaults) is left out (its value None), and
the checks that need it are skipped.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from umvic_ros.params.schema import NODE, PARAMS, REQUIRED, RESERVED_PREFIXES, ROOT_KEYS, SECTIONS, section_params
from umvic_ros.params.sections import BUILDERS, CHECKS
from umvic_ros.params.values import ConfigError, Context, Values, convert, default_for


# ----------------------------------------------------------------------- mappings
def unwrap(mapping: Mapping) -> Mapping:
    """The ``ros__parameters`` content of ``{node: {ros__parameters: ...}}`` or ``{ros__parameters: ...}``."""
    if len(mapping) == 1:
        (k, v), = mapping.items()
        if isinstance(v, Mapping) and set(v) == {"ros__parameters"}:
            return v["ros__parameters"]
    if set(mapping) == {"ros__parameters"}:
        return mapping["ros__parameters"]
    return mapping


def flatten(mapping: Mapping, prefix: str = "") -> dict[str, Any]:
    """Nested mapping -> {dotted key: leaf} (lists are leaves; dotted input keys kept; empty
    sub-mappings dropped). Raises ``ConfigError`` for a non-string key or a key given twice."""
    out: dict[str, Any] = {}
    for k, v in mapping.items():
        if not isinstance(k, str):
            raise ConfigError(f"{prefix}{k!r}: keys must be strings")
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            if not v:
                continue
            sub = flatten(v, key + ".")
        else:
            sub = {key: v}
        for sk, sv in sub.items():
            if sk in out:
                raise ConfigError(f"{sk}: given twice (nested and dotted)")
            out[sk] = sv
    return out


def set_dotted(mapping: dict, key: str, value) -> dict:
    """Set ``value`` at dotted ``key`` ("gains.K_PJ") in a nested mapping, creating sections;
    returns ``mapping``. Raises ``ConfigError`` when a prefix of the key holds a value."""
    parts = key.split(".")
    d = mapping
    for p in parts[:-1]:
        d = d.setdefault(p, {})
        if not isinstance(d, dict):
            raise ConfigError(f"{key}: conflicts with a value at {p}")
    d[parts[-1]] = value
    return mapping


def nest(flat: Mapping[str, Any]) -> dict:
    """{dotted key: value} -> nested mapping; the inverse of ``flatten``."""
    out: dict = {}
    for k, v in flat.items():
        set_dotted(out, k, v)
    return out


def load_params_file(path: str | Path, node_name: str = NODE) -> dict:
    """The ``ros__parameters`` mapping of ``node_name`` (or ``/node_name``, ``/**``) in a ROS
    parameter file (not validated). Raises ``ConfigError`` when there is none."""
    with open(path) as f:
        data = yaml.safe_load(f) or {}
    for key in (node_name, "/" + node_name, "/**"):
        if key in data:
            return dict(data[key].get("ros__parameters", {}))
    raise ConfigError(f"{path}: no '{node_name}: ros__parameters:' section")


# ----------------------------------------------------------------------- the set
class Config:
    """A validated parameter set (see the module docstring)."""

    def __init__(self, model, ctx: Context, flat: dict[str, Any], root: dict[str, Any],
                 sections: dict[str, Any], warnings: list[str], partial: bool):
        """Built by ``load_config``."""
        self.model = model
        self._ctx = ctx
        self.flat = flat  # the input, flat dotted names (param order), defaults not filled in
        self._root = root
        self._sections = sections
        self.warnings = warnings
        self.partial = partial
        self.reports: dict[str, Any] = {}  # e.g. "gains": [GainReport, ...]

    joint_names = property(lambda self: self._ctx.joint_names, doc="model joint order")
    param_joints = property(lambda self: self._ctx.param_joints, doc="the ``joints`` key's order")
    n = property(lambda self: self._ctx.n, doc="number of joints")
    context = property(lambda self: self._ctx, doc="the loading context")

    def __getattr__(self, k: str) -> Any:
        """A top-level key's value or a section's typed value."""
        if k.startswith("_"):
            raise AttributeError(k)
        if k in self._root:
            return self._root[k]
        if k in self._sections:
            return self._sections[k]
        raise AttributeError(f"config has no key or section {k!r}")

    def section(self, name: str) -> Any:
        """The typed value of section ``name`` (None for a section left out of a partial set)."""
        return self._sections[name]

    def value(self, key: str) -> Any:
        """The validated value of a dotted key (``"loop.mode"``, ``"torque_scale"``)."""
        head, _, rest = key.partition(".")
        if not rest:
            return self._root[head]
        sec = self._sections[head]
        return sec[rest] if isinstance(sec, Values) else getattr(sec, rest)

    def to_param_order(self, arr: np.ndarray) -> np.ndarray:
        """Model-order per-joint array -> ``joints`` (torque_command) order."""
        out = np.empty_like(arr)
        out[..., self._ctx.from_param] = arr
        return out

    def from_param_order(self, arr: np.ndarray) -> np.ndarray:
        """``joints``-order per-joint array -> model order."""
        return np.asarray(arr)[..., self._ctx.from_param]

    def updated(self, changes: Mapping[str, Any]) -> "Config":
        """A new Config with ``changes`` (flat dotted names or nested, per-joint arrays in
        ``joints`` order) applied; the whole set is re-validated (raises ConfigError)."""
        flat = dict(self.flat)
        for k, v in flatten(changes).items():
            for old in [o for o in flat if o.startswith(k + ".") or k.startswith(o + ".")]:
                del flat[old]
            flat[k] = v
        return load_config(flat, self.model, partial=self.partial)


def _joints(flat: dict, names: tuple[str, ...], partial: bool) -> Context:
    if "joints" not in flat:
        if not partial:
            raise ConfigError(f"joints: required (the model's joints, in torque_command order, e.g. {list(names)})")
        pj: tuple = names
    else:
        pctx = Context(None, names, names, np.arange(len(names)), frozenset())
        pj = convert("joints", flat["joints"], PARAMS["joints"], pctx)
        if sorted(pj) != sorted(names) or len(set(pj)) != len(pj):
            missing = [j for j in names if j not in pj]
            extra = [j for j in pj if j not in names]
            dup = sorted({j for j in pj if pj.count(j) > 1})
            raise ConfigError(f"joints: must be a permutation of the model's joints {list(names)}; "
                              f"missing {missing}, unknown {extra}, duplicated {dup}")
    return Context(None, names, tuple(pj), np.array([pj.index(j) for j in names]), frozenset(flat))


def load_config(mapping: Mapping, model, *, partial: bool = False) -> Config:
    """Validate the controller parameters against the schema and the model (``ArmModel``) and
    return the ``Config`` (module docstring). Raises ``ConfigError`` (the refusals listed
    there; a ValueError of a check is re-raised as ConfigError)."""
    if not isinstance(mapping, Mapping):
        raise ConfigError(f"parameters: expected a mapping, got {type(mapping).__name__}")
    flat = {k: v for k, v in flatten(unwrap(mapping)).items() if not k.startswith(RESERVED_PREFIXES)}
    names = tuple(model.joint_names)
    ctx = _joints(flat, names, partial)
    ctx.model = model
    by_section: dict[str, dict[str, Any]] = {}
    for k, v in flat.items():
        head, _, rest = k.partition(".")
        if not rest and head in ROOT_KEYS:
            continue
        if head in SECTIONS:
            if not rest:
                raise ConfigError(f"{head}: is a section, expected a mapping of its keys")
            by_section.setdefault(head, {})[rest] = v
        else:
            raise ConfigError(f"{k}: unknown key; top-level keys are {sorted(ROOT_KEYS)} and sections "
                              f"{sorted(SECTIONS)}")
    root: dict[str, Any] = {"joints": ctx.param_joints}
    for key in ROOT_KEYS:
        if key == "joints":
            continue
        p = PARAMS[key]
        if key in flat:
            root[key] = convert(key, flat[key], p, ctx)
        elif p.default is REQUIRED:
            raise ConfigError(f"{key}: required ({p.description})")
        else:
            root[key] = convert(key, default_for(p, ctx), p, ctx)
    sections: dict[str, Any] = {}
    for name in SECTIONS:
        sections[name] = _load_section(name, by_section.get(name, {}), ctx, partial, BUILDERS.get(name), sections)
    warnings: list[str] = []
    cfg = Config(model, ctx, flat, root, sections, warnings, partial)
    for check in CHECKS:
        try:
            warnings.extend(check(cfg) or [])
        except ConfigError:
            raise
        except ValueError as e:
            raise ConfigError(str(e)) from e
    return cfg


class ArmDefaultError(ConfigError):
    """A per-joint default written for another number of joints (the package's Baxter arm) was
    needed: the key must be given for this arm."""


class MissingSection:
    """A section left out because its defaults are for another arm and none of its keys was
    given: any use of it raises the ``ConfigError`` that says which key to give (a controller
    that does not use it never notices)."""

    def __init__(self, error: ArmDefaultError):
        """Args: error: why the section could not be built."""
        self._error = error

    def __getattr__(self, k: str) -> Any:
        """Raise the stored ``ArmDefaultError``."""
        if k.startswith("__"):
            raise AttributeError(k)
        raise ArmDefaultError(str(self._error))


def _load_section(name: str, given: Mapping[str, Any], ctx: Context, partial: bool, build, built: dict) -> Any:
    specs = section_params(name)
    unknown = sorted(k for k in given if k not in specs)
    if unknown:
        raise ConfigError(f"{name}.{unknown[0]}: unknown key; known keys of {name!r}: {sorted(specs)}")
    if partial and not given:  # a section that is not needed: None unless it stands on its defaults
        try:
            return _section_value(name, specs, given, ctx, build, built)
        except ConfigError:
            return None
    try:
        return _section_value(name, specs, given, ctx, build, built)
    except ArmDefaultError as e:
        if given:
            raise
        return MissingSection(e)


def _section_value(name: str, specs: dict, given: Mapping[str, Any], ctx: Context, build, built: dict) -> Any:
    vals: dict[str, Any] = {}
    for key, p in specs.items():
        full = f"{name}.{key}"
        if key in given:
            v = given[key]
        elif p.default is REQUIRED:
            raise ConfigError(f"{full}: required ({p.description})")
        else:
            v = default_for(p, ctx)
            if p.kind == "per_joint" and isinstance(p.default, tuple) and len(p.default) not in (0, ctx.n):
                raise ArmDefaultError(f"{full}: its default has {len(p.default)} values (the package's "
                                      f"{len(p.default)}-joint arm); give {ctx.n}, one per joint of {list(ctx.param_joints)}")
        vals[key] = convert(full, v, p, ctx)
    values = Values(vals)
    if build is None:
        return values
    try:
        return build(values, ctx, built)
    except ConfigError:
        raise
    except (ValueError, TypeError, KeyError) as e:
        raise ConfigError(f"{name}: {e}") from e


def load_config_file(path: str | Path, model, node: str = NODE) -> Config:
    """Load and validate a ROS parameter file (``node: ros__parameters: ...``, or the bare
    mapping) as ``load_config``. Raises ``ConfigError``; OSError for an unreadable file."""
    with open(path) as f:
        data = yaml.safe_load(f)
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path}: not a mapping")
    if node in data:
        data = data[node]
    return load_config(data, model)
