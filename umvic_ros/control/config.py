"""The controller's parameters (config/umvic.yaml, CONTRACTS section 1): one loader, one schema.

    cfg = load_config(mapping, model)          # the ``ros__parameters`` content (or the whole file)
    cfg = load_config_file(path, model)
    cfg.controller, cfg.torque_scale           # top-level keys
    cfg.gains.K_PM                             # per-joint arrays in MODEL joint order (read-only)
    cfg.trajectory.pattern                     # tuple of str, model order
    cfg.section("trigger")                     # a section's typed value (the owner's own type)
    cfg.warnings                               # accepted but noteworthy (e.g. gains outside (29))
    cfg2 = cfg.updated({"gains.K_PJ": [...]})  # runtime update: flat ROS names, ``joints`` order,
                                               # re-validated as a whole (raises ConfigError)
    parameter_descriptors(model)               # name, ROS type, default, range, description

Input: the nested mapping of the YAML file, or flat dotted ROS names ("gains.K_PJ"), or a mix;
a mapping ``{"umvic_controller": {"ros__parameters": {...}}}`` is unwrapped. Per-joint arrays are
given in the order of the ``joints`` key (the order of torque_command) and come out in the
model's order (``model.joint_names``); ``cfg.to_param_order`` maps back.

Refused (``ConfigError``, message = dotted key + reason): unknown keys or sections, wrong
types (a bool is not a number; an int is accepted for a float), wrong lengths, NaN/inf,
values out of range or not among the choices, ``joints`` not a permutation of the model's
joints; plus whatever a section's own checks refuse (gain conditions, trajectory limits).

Schema registration (no duplicate validation elsewhere): each section's owner declares it next
to its code::

    from umvic_ros.control.config import Param, register_section
    register_section("esp", [Param("K_0", "per_joint", lo=0, lo_open=True, unit="1/s^4",
                                   description="..."), ...], owner="control/esp.py")

``register_section(name, params, parse=None, check=None, build=None)``:
  params: the keys (relative to the section, dots allowed for nesting) with kind, default,
          range, choices, unit, description; they drive the validation and the descriptors;
  parse:  optional ``parse(nested_mapping, ctx) -> value`` when the owner already has a loader
          (e.g. ``TriggerConfig.from_mapping``); its exceptions become ConfigError;
  build:  optional ``build(values, ctx) -> value`` turning the validated ``Values`` into the
          owner's type;
  check:  optional ``check(cfg) -> list[str]`` run after every section is loaded (cross-section
          rules, e.g. the gain conditions for the chosen conversion); returns warnings, raises
          ConfigError (or any ValueError, wrapped) to refuse.
A section registered here as *provisional* (a placeholder until its owner's module registers
it) is replaced by the owner's registration. The modules in ``SECTION_MODULES`` are imported
before loading so that their registrations are present.

Kinds: "float", "int", "bool", "str" (``choices``), "floats" (list, optional ``length``),
"strs", "per_joint" (n floats, reordered), "per_joint_str" (n strings, reordered),
"per_joint_rows" (m*n floats, rows of n in ``joints`` order -> (m, n) array, reordered),
"joint" (a model joint name), "joints" (list of distinct model joint names).
Ranges apply element-wise to arrays. ``default=REQUIRED`` makes a key mandatory; a scalar
default of a per-joint kind is broadcast.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np
import yaml


class ConfigError(ValueError):
    """Invalid controller parameters; the message names the dotted key and the reason."""


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()

KINDS = ("float", "int", "bool", "str", "floats", "strs", "per_joint", "per_joint_str", "per_joint_rows",
         "joint", "joints")
#: ROS 2 parameter type of each kind (rclpy ``Parameter.Type`` names, lower case)
ROS_TYPES = {"float": "double", "int": "integer", "bool": "bool", "str": "string", "floats": "double_array",
             "strs": "string_array", "per_joint": "double_array", "per_joint_str": "string_array",
             "per_joint_rows": "double_array", "joint": "string", "joints": "string_array"}

#: modules that register sections (imported by ``load_config``; missing ones are skipped)
SECTION_MODULES = (
    "umvic_ros.control.gains",
    "umvic_ros.control.trajectory",
    "umvic_ros.control.umvic",
    "umvic_ros.control.pss",
    "umvic_ros.control.esp",
    "umvic_ros.control.trigger",
    "umvic_ros.control.task",
    "umvic_ros.nodes.params",
)


@dataclass(frozen=True)
class Param:
    """One parameter of a section (``key`` relative to the section, dots for nesting)."""

    key: str
    kind: str
    default: Any = REQUIRED
    description: str = ""
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple | None = None
    length: int | None = None  # "floats"/"strs": exact length; None = any
    allow_empty: bool = False  # per-joint kinds: an empty list means "not given" (value None)
    read_only: bool = False  # the node should not accept runtime updates (e.g. joints)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"Param {self.key}: unknown kind {self.kind!r}; known {KINDS}")

    def range_text(self) -> str:
        if self.choices is not None:
            return f"one of {list(self.choices)}"
        if self.lo is None and self.hi is None:
            return ""
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        return f"{'(' if self.lo_open or self.lo is None else '['}{lo}, {hi}{')' if self.hi_open or self.hi is None else ']'}"


@dataclass
class SectionSpec:
    name: str
    params: tuple[Param, ...]
    parse: Callable[[Mapping, "Context"], Any] | None = None
    build: Callable[["Values", "Context"], Any] | None = None
    check: Callable[["Config"], list[str] | None] | None = None
    owner: str = ""
    provisional: bool = False
    open: bool = False  # provisional placeholder accepting any keys (not validated; warned)
    description: str = ""


_SECTIONS: dict[str, SectionSpec] = {}
ROOT = ""  # the pseudo-section of the top-level keys


def register_section(
    name: str,
    params: Iterable[Param] = (),
    *,
    parse: Callable[[Mapping, "Context"], Any] | None = None,
    build: Callable[["Values", "Context"], Any] | None = None,
    check: Callable[["Config"], list[str] | None] | None = None,
    owner: str = "",
    description: str = "",
    provisional: bool = False,
    open: bool = False,
) -> SectionSpec:
    """Declare a section's schema (see the module docstring). Registering a name twice is an
    error unless the existing registration is provisional (or ``provisional=True`` is asked and
    a real one exists, which is then kept)."""
    spec = SectionSpec(name, tuple(params), parse, build, check, owner, provisional, open, description)
    keys = [p.key for p in spec.params]
    if len(set(keys)) != len(keys):
        raise ValueError(f"section {name!r}: duplicated keys {keys}")
    old = _SECTIONS.get(name)
    if old is not None and not old.provisional:
        if provisional:
            return old
        if old.owner != owner:
            raise ValueError(f"section {name!r} already registered by {old.owner or '?'}")
    _SECTIONS[name] = spec
    return spec


def registered_sections() -> dict[str, SectionSpec]:
    _import_section_modules()
    return dict(_SECTIONS)


_imported = False


def _import_section_modules() -> None:
    global _imported
    if _imported:
        return
    _imported = True
    for m in SECTION_MODULES:
        try:
            importlib.import_module(m)
        except ModuleNotFoundError as e:  # a module not written yet
            if e.name != m:
                raise


# --------------------------------------------------------------------- values
class Values:
    """A validated section: attribute (and ``[]``) access by key; nested keys as nested Values."""

    def __init__(self, items: Mapping[str, Any]):
        nested: dict[str, Any] = {}
        for k, v in items.items():
            head, _, rest = k.partition(".")
            if rest:
                nested.setdefault(head, {})[rest] = v
            else:
                nested[head] = v
        for k, v in list(nested.items()):
            if isinstance(v, dict):
                nested[k] = Values(v)
        object.__setattr__(self, "_d", nested)

    def __getattr__(self, k: str) -> Any:
        try:
            return self._d[k]
        except KeyError:
            raise AttributeError(k) from None

    def __getitem__(self, k: str) -> Any:
        head, _, rest = k.partition(".")
        v = self._d[head]
        return v[rest] if rest else v

    def __contains__(self, k: str) -> bool:
        try:
            self[k]
            return True
        except (KeyError, TypeError):
            return False

    def __setattr__(self, k, v):
        raise AttributeError("config values are read-only")

    def keys(self):
        return self._d.keys()

    def to_dict(self) -> dict:
        return {k: (v.to_dict() if isinstance(v, Values) else v) for k, v in self._d.items()}

    def __repr__(self) -> str:
        return f"Values({self.to_dict()!r})"


@dataclass
class Context:
    """What a section's parser needs: the model and the joint orders."""

    model: Any
    joint_names: tuple[str, ...]  # model order
    param_joints: tuple[str, ...]  # the ``joints`` key's order
    from_param: np.ndarray  # model_array = param_array[from_param]

    @property
    def n(self) -> int:
        return len(self.joint_names)


# ------------------------------------------------------------- root params
def _controller_choices() -> tuple[str, ...]:
    from umvic_ros.control.interface import controller_names

    return tuple(controller_names())


ROOT_PARAMS = (
    Param("joints", "strs", REQUIRED, "joint names in the order of torque_command and of every per-joint "
          "array in this file; a permutation of the model's joints", read_only=True),
    Param("controller", "str", "umvic", "controller to run: a registered name (umvic | umvic_full_model | "
          "motor_pd | esp)", read_only=True),
    Param("torque_scale", "float", 1.0, "factor applied by the node to the commanded motor torque", lo=0.0, hi=1.0),
    Param("shadow", "bool", False, "compute and publish signals but send no torque command"),
    Param("motor_state_source", "str", "motor_states", "where th, th' come from: the motor_states topic, or "
          "th = q + tau_s / K from the joint_states effort (filtered th')",
          choices=("motor_states", "spring_torque"), read_only=True),
)


# --------------------------------------------------------------- provisional
# Placeholders for sections whose owners register their own schema next to their code (they
# replace these). Keys follow CONTRACTS section 1.
def _umvic_parse(section: Mapping, ctx: Context):
    from umvic_ros.control.umvic import parse_umvic_options

    return parse_umvic_options(section, ctx.model, ctx.from_param)


def _esp_parse(section: Mapping, ctx: Context):
    from umvic_ros.control.esp import EspConfig

    return EspConfig(ctx.model, {"esp": dict(section), "joints": list(ctx.param_joints)})


register_section("umvic", parse=_umvic_parse, provisional=True, description="UMVIC law options",
                 owner="control/umvic.py (parser parse_umvic_options; registered provisionally in config.py)")
register_section("esp", parse=_esp_parse, provisional=True, description="ESP baseline gains/options",
                 owner="control/esp.py (parser EspConfig; registered provisionally in config.py)")
register_section(
    "loop",
    [
        Param("mode", "str", "state_triggered", "state_triggered: one step per received state; timed: own "
              "loop at rate_hz", choices=("state_triggered", "timed")),
        Param("rate_hz", "float", 2000.0, "control rate of the timed loop", "Hz", lo=1.0, hi=20000.0),
        Param("stale_timeout", "float", 0.02, "state older than this triggers the safe behaviour", "s",
              lo=0.0, lo_open=True, hi=10.0),
    ],
    owner="nodes (provisional schema in config.py)",
    provisional=True,
    description="control loop",
)
register_section("safety", owner="nodes", provisional=True, open=True,
                 description="safe behaviour (schema registered by the nodes engineer)")


def _trigger_parse(section: Mapping, ctx: Context):
    from umvic_ros.control.trigger import TriggerConfig

    return TriggerConfig.from_mapping(section, ctx.joint_names)


register_section(
    "trigger",
    [
        Param("enabled", "bool", True, "contact trigger on/off"),
        Param("joints", "joints", ["left_e1", "left_w1"], "joints whose K_PJ drops on contact"),
        Param("force_threshold", "float", 8.0, "threshold on the norm of the window-averaged force", "N",
              lo=0.0, lo_open=True, hi=1e4),
        Param("window", "int", 60, "averaging window", "samples", lo=1, hi=100000),
        Param("hold_time", "float", 0.5, "time below the restore threshold before gains are restored", "s",
              lo=0.0, hi=3600.0),
        Param("hysteresis", "float", 0.8, "restore below hysteresis * force_threshold", lo=0.0, lo_open=True,
              hi=1.0),
        Param("K_PJ_contact", "floats", REQUIRED, "contact K_PJ per trigger joint (trigger.joints order)",
              "Nm/rad", lo=0.0),
    ],
    parse=_trigger_parse,
    owner="control/trigger.py (parser TriggerConfig.from_mapping; descriptors in config.py)",
    provisional=True,
    description="contact trigger (VI.C)",
)


# ---------------------------------------------------------------- loading
def _unwrap(mapping: Mapping) -> Mapping:
    if len(mapping) == 1:
        (k, v), = mapping.items()
        if isinstance(v, Mapping) and set(v) == {"ros__parameters"}:
            return v["ros__parameters"]
    if set(mapping) == {"ros__parameters"}:
        return mapping["ros__parameters"]
    return mapping


def flatten(mapping: Mapping, prefix: str = "") -> dict[str, Any]:
    """Nested mapping -> {dotted key: leaf} (lists are leaves; dotted input keys kept)."""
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
    returns ``mapping``."""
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


def _num(key: str, v, p: Param, integer: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ConfigError(f"{key}: {v!r} is not a number")
    if integer and not float(v).is_integer():
        raise ConfigError(f"{key}: {v!r} is not an integer")
    x = float(v)
    if not math.isfinite(x):
        raise ConfigError(f"{key}: {x} is not finite")
    if (p.lo is not None and (x < p.lo or (p.lo_open and x == p.lo))) or (
            p.hi is not None and (x > p.hi or (p.hi_open and x == p.hi))):
        raise ConfigError(f"{key}: {x:g} outside {p.range_text()}")
    return x


def _str(key: str, v, p: Param) -> str:
    if not isinstance(v, str):
        raise ConfigError(f"{key}: {v!r} is not a string")
    if p.choices is not None and v not in p.choices:
        raise ConfigError(f"{key}: {v!r} is not one of {list(p.choices)}")
    return v


def _list(key: str, v) -> list:
    if isinstance(v, (str, bytes, Mapping)) or not isinstance(v, (list, tuple, np.ndarray)):
        raise ConfigError(f"{key}: {v!r} is not a list")
    return list(v)


def _ro(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def convert(key: str, v, p: Param, ctx: Context) -> Any:
    """Validate one value of parameter ``p`` (``key`` = its full dotted name)."""
    k = p.kind
    if k == "float":
        return _num(key, v, p)
    if k == "int":
        return int(_num(key, v, p, integer=True))
    if k == "bool":
        if not isinstance(v, (bool, np.bool_)):
            raise ConfigError(f"{key}: {v!r} is not a bool (true/false)")
        return bool(v)
    if k == "str":
        return _str(key, v, p)
    if k == "joint":
        j = _str(key, v, p)
        if j not in ctx.joint_names:
            raise ConfigError(f"{key}: {j!r} is not a joint of the model {list(ctx.joint_names)}")
        return j
    items = _list(key, v)
    if k in ("strs", "joints", "per_joint_str"):
        out = tuple(_str(f"{key}[{i}]", x, p) for i, x in enumerate(items))
        if k == "joints":
            bad = [j for j in out if j not in ctx.joint_names]
            if bad:
                raise ConfigError(f"{key}: {bad} not joints of the model {list(ctx.joint_names)}")
            if len(set(out)) != len(out):
                raise ConfigError(f"{key}: duplicated names in {list(out)}")
        if k == "per_joint_str":
            if p.allow_empty and not out:
                return None
            if len(out) != ctx.n:
                raise ConfigError(f"{key}: {len(out)} values for {ctx.n} joints")
            out = tuple(out[i] for i in ctx.from_param)
        elif p.length is not None and len(out) != p.length:
            raise ConfigError(f"{key}: {len(out)} values, expected {p.length}")
        return out
    # float arrays
    if k == "per_joint" and p.allow_empty and not items:
        return None
    if k == "per_joint_rows" and p.allow_empty and not items:
        return _ro(np.zeros((0, ctx.n)))
    names = ctx.param_joints
    vals = np.empty(len(items))
    for i, x in enumerate(items):
        where = f"{key}[{i}]"
        if k == "per_joint" and len(items) == ctx.n:
            where = f"{key} of {names[i]}"
        elif k == "per_joint_rows":
            where = f"{key}[{i // ctx.n}] of {names[i % ctx.n]}"
        vals[i] = _num(where, x, p)
    if k == "floats":
        if p.length is not None and vals.size != p.length:
            raise ConfigError(f"{key}: {vals.size} values, expected {p.length}")
        return _ro(vals)
    if k == "per_joint":
        if vals.size != ctx.n:
            raise ConfigError(f"{key}: {vals.size} values for {ctx.n} joints {list(names)}")
        return _ro(vals[ctx.from_param].copy())
    if k == "per_joint_rows":
        if vals.size == 0 or vals.size % ctx.n:
            raise ConfigError(f"{key}: {vals.size} values is not a positive multiple of {ctx.n} joints")
        return _ro(vals.reshape(-1, ctx.n)[:, ctx.from_param].copy())
    raise AssertionError(k)


def _default_for(p: Param, ctx: Context) -> Any:
    d = p.default
    if p.kind in ("per_joint", "per_joint_str") and not isinstance(d, (list, tuple, np.ndarray)):
        return [d] * ctx.n
    return d


class Config:
    """A validated parameter set (see the module docstring)."""

    def __init__(self, model, ctx: Context, flat: dict[str, Any], root: dict[str, Any],
                 sections: dict[str, Any], warnings: list[str]):
        self.model = model
        self._ctx = ctx
        self.flat = flat  # the input, flat dotted names (param order), defaults not filled in
        self._root = root
        self._sections = sections
        self.warnings = warnings
        self.reports: dict[str, Any] = {}  # e.g. "gains": [GainReport, ...]

    joint_names = property(lambda self: self._ctx.joint_names, doc="model joint order")
    param_joints = property(lambda self: self._ctx.param_joints, doc="the ``joints`` key's order")
    n = property(lambda self: self._ctx.n)
    context = property(lambda self: self._ctx)

    def __getattr__(self, k: str) -> Any:
        if k.startswith("_"):
            raise AttributeError(k)
        if k in self._root:
            return self._root[k]
        if k in self._sections:
            return self._sections[k]
        raise AttributeError(f"config has no key or section {k!r}")

    def section(self, name: str) -> Any:
        return self._sections[name]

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
            # a changed key replaces any finer/coarser key given before
            for old in [o for o in flat if o.startswith(k + ".") or k.startswith(o + ".")]:
                del flat[old]
            flat[k] = v
        return load_config(flat, self.model)


def load_config(mapping: Mapping, model) -> Config:
    """Validate the controller parameters against the model (see the module docstring)."""
    _import_section_modules()
    if not isinstance(mapping, Mapping):
        raise ConfigError(f"parameters: expected a mapping, got {type(mapping).__name__}")
    flat = flatten(_unwrap(mapping))
    names = tuple(model.joint_names)
    warnings: list[str] = []

    # joints first: it defines the order of every per-joint array
    root_specs = {p.key: p for p in ROOT_PARAMS}
    if "joints" not in flat:
        raise ConfigError(f"joints: required (the model's joints, in torque_command order, e.g. {list(names)})")
    pj = flat["joints"]
    pctx = Context(model, names, names, np.arange(len(names)))
    pj = convert("joints", pj, root_specs["joints"], pctx)
    if sorted(pj) != sorted(names) or len(set(pj)) != len(pj):
        missing = [j for j in names if j not in pj]
        extra = [j for j in pj if j not in names]
        dup = sorted({j for j in pj if pj.count(j) > 1})
        raise ConfigError(f"joints: must be a permutation of the model's joints {list(names)}; "
                          f"missing {missing}, unknown {extra}, duplicated {dup}")
    ctx = Context(model, names, tuple(pj), np.array([pj.index(j) for j in names]))

    # split the flat keys by section
    by_section: dict[str, dict[str, Any]] = {}
    root: dict[str, Any] = {}
    for k, v in flat.items():
        head, _, rest = k.partition(".")
        if not rest and head in root_specs:
            root[head] = v
        elif head in _SECTIONS:
            if not rest:
                raise ConfigError(f"{head}: is a section, expected a mapping of its keys")
            by_section.setdefault(head, {})[rest] = v
        else:
            raise ConfigError(f"{k}: unknown key; top-level keys are {sorted(root_specs)} and sections "
                              f"{sorted(_SECTIONS)}")
    root_vals: dict[str, Any] = {"joints": tuple(pj)}
    for key, p in root_specs.items():
        if key == "joints":
            continue
        if key in root:
            v = root[key]
        elif p.default is REQUIRED:
            raise ConfigError(f"{key}: required ({p.description})")
        else:
            v = p.default
        if key == "controller":
            p = Param(p.key, p.kind, p.default, p.description, choices=_controller_choices())
        root_vals[key] = convert(key, v, p, ctx)

    sections: dict[str, Any] = {}
    for name, spec in _SECTIONS.items():
        given = by_section.get(name, {})
        try:
            sections[name] = _load_section(name, spec, given, ctx, warnings)
        except ConfigError:
            raise
        except (ValueError, TypeError, KeyError) as e:
            raise ConfigError(f"{name}: {e}") from e
    cfg = Config(model, ctx, flat, root_vals, sections, warnings)
    for name, spec in _SECTIONS.items():
        if spec.check is None:
            continue
        try:
            w = spec.check(cfg)
        except ConfigError:
            raise
        except ValueError as e:
            raise ConfigError(f"{name}: {e}") from e
        warnings.extend(w or [])
    return cfg


def _load_section(name: str, spec: SectionSpec, given: Mapping[str, Any], ctx: Context, warnings: list) -> Any:
    if spec.open:
        if given:
            warnings.append(f"{name}: section not validated (its owner, {spec.owner}, has not registered a schema)")
        return Values(given)
    if spec.parse is not None:
        return spec.parse(nest(given), ctx)
    specs = {p.key: p for p in spec.params}
    unknown = sorted(k for k in given if k not in specs)
    if unknown:
        raise ConfigError(f"{name}.{unknown[0]}: unknown key; known keys of {name!r}: {sorted(specs)}")
    vals: dict[str, Any] = {}
    for key, p in specs.items():
        full = f"{name}.{key}"
        if key in given:
            v = given[key]
        elif p.default is REQUIRED:
            raise ConfigError(f"{full}: required ({p.description})")
        else:
            v = _default_for(p, ctx)
        vals[key] = convert(full, v, p, ctx)
    values = Values(vals)
    return spec.build(values, ctx) if spec.build is not None else values


def load_config_file(path: str | Path, model, node: str = "umvic_controller") -> Config:
    """Load a ROS parameter file (``node: ros__parameters: ...``)."""
    with open(path) as f:
        data = yaml.safe_load(f)
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path}: not a mapping")
    if node in data:
        data = data[node]
    return load_config(data, model)


# ------------------------------------------------------------- descriptors
@dataclass(frozen=True)
class ParamDescriptor:
    """What a ROS node needs to declare a parameter (rcl_interfaces ParameterDescriptor)."""

    name: str  # flat dotted ROS name
    ros_type: str  # double | integer | bool | string | double_array | string_array
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple | None = None
    read_only: bool = False
    unit: str = ""

    @property
    def range_text(self) -> str:
        return Param("x", "float", lo=self.lo, hi=self.hi, choices=self.choices).range_text()


def _infer_kind(v) -> str:
    if isinstance(v, bool):
        return "bool"
    if isinstance(v, int):
        return "int"
    if isinstance(v, float):
        return "float"
    if isinstance(v, str):
        return "str"
    if isinstance(v, (list, tuple)) and v and all(isinstance(x, str) for x in v):
        return "strs"
    return "floats"


def parameter_descriptors(model=None, mapping: Mapping | None = None) -> list[ParamDescriptor]:
    """One descriptor per known key (root keys and every registered section's ``params``), with
    the default (per-joint scalars broadcast when ``model`` is given). With ``mapping`` (the
    parameter file's content), keys of sections validated by a parser without a ``params`` list
    are added too, typed from their value ("validated by <owner>")."""
    _import_section_modules()
    n = model.n if model is not None else None
    out: list[ParamDescriptor] = []

    def add(name: str, p: Param):
        d = p.default
        if d is REQUIRED:
            d = None
        elif n is not None and p.kind in ("per_joint", "per_joint_str") and not isinstance(d, (list, tuple)):
            d = [d] * n
        desc = p.description + (f" [{p.unit}]" if p.unit else "") + (f" range {p.range_text()}" if p.range_text() else "")
        out.append(ParamDescriptor(name, ROS_TYPES[p.kind], d, desc, p.lo, p.hi, p.choices, p.read_only, p.unit))

    for p in ROOT_PARAMS:
        add(p.key, p)
    known = {p.key for p in ROOT_PARAMS}
    for name, spec in _SECTIONS.items():
        for p in spec.params:
            add(f"{name}.{p.key}", p)
            known.add(f"{name}.{p.key}")
    if mapping is not None:
        for k, v in flatten(_unwrap(mapping)).items():
            head = k.partition(".")[0]
            if k not in known and head in _SECTIONS:
                kind = _infer_kind(v)
                out.append(ParamDescriptor(k, ROS_TYPES[kind], v, f"validated by {_SECTIONS[head].owner}"))
    return out
