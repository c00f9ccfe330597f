"""The parameter schema (``schema.yaml`` beside this module) as Python objects.

    PARAMS                      # {dotted key: Param}, every key of the node, in file order
    SECTIONS                    # {section name: one-line description}
    descriptors(n_joints)       # what a ROS node declares: name, type, default, range, description

``Param.kind`` is the loader's kind of value, derived from the schema's ``type`` and
``per_joint``: float, int, bool, str, floats, strs, per_joint (n floats in ``joints`` order),
per_joint_str, per_joint_rows (rows of n floats, flattened), joint (a model joint name),
joints (distinct model joint names). Bounds apply element-wise to arrays.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Sequence

import yaml

SCHEMA_FILE = Path(__file__).with_name("schema.yaml")
#: the node whose parameters the schema declares (its top-level key)
NODE = "umvic_controller"
#: parameter names that belong to rclpy, not to the schema: ``qos_overrides.<topic>.publisher.*``
#: are declared by rclpy's QoSOverridingOptions when the node creates its publishers and
#: subscriptions (the loader leaves them out, no schema key may start with them)
RESERVED_PREFIXES = ("qos_overrides.",)

#: ROS 2 parameter type of each kind (rclpy ``Parameter.Type`` names, lower case)
ROS_TYPES = {"float": "double", "int": "integer", "bool": "bool", "str": "string", "floats": "double_array",
             "strs": "string_array", "per_joint": "double_array", "per_joint_str": "string_array",
             "per_joint_rows": "double_array", "joint": "string", "joints": "string_array"}
_SCHEMA_TYPES = ("double", "int", "bool", "string", "double_array", "string_array")
_FIELDS = {"type", "default_value", "description", "unit", "read_only", "per_joint", "allow_empty", "validation"}
_VALIDATIONS = {"bounds", "gt", "gt_eq", "lt", "lt_eq", "one_of", "subset_of", "fixed_size", "joint_name",
                "joint_names"}


class SchemaError(ValueError):
    """schema.yaml itself is malformed (a packaging error, not a user's parameter error)."""


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


#: the default of a key that must be given
REQUIRED: Any = _Required()


@dataclass(frozen=True)
class Param:
    """One parameter: dotted ``key``, loader ``kind``, ``default`` (or ``REQUIRED``), description,
    unit, bounds ``lo``/``hi`` (open when ``lo_open``/``hi_open``), string ``choices``, exact
    ``length``, ``allow_empty`` (an empty per-joint list means "not given") and ``read_only``
    (False: the node accepts runtime updates of it)."""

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
    length: int | None = None
    allow_empty: bool = False
    read_only: bool = True

    @property
    def ros_type(self) -> str:
        """The ROS 2 parameter type name (``double``, ``double_array``, ...)."""
        return ROS_TYPES[self.kind]

    def range_text(self) -> str:
        """The allowed values as text, e.g. ``(0, 600]`` or ``one of ['a', 'b']`` ("" if any)."""
        if self.choices is not None:
            return f"one of {list(self.choices)}"
        if self.lo is None and self.hi is None:
            return ""
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        left = "(" if self.lo_open or self.lo is None else "["
        right = ")" if self.hi_open or self.hi is None else "]"
        return f"{left}{lo}, {hi}{right}"

    def text(self) -> str:
        """Description with unit and range, as the node's parameter descriptor states it."""
        out = self.description + (f" [{self.unit}]" if self.unit else "")
        rng = self.range_text()
        return out + (f" range {rng}" if rng else "")

    @property
    def section(self) -> str:
        """The section the key belongs to ("" for the top-level keys)."""
        head, _, rest = self.key.partition(".")
        return head if rest else ""


def _kind(key: str, spec: dict) -> str:
    t, pj = spec["type"], spec.get("per_joint", False)
    val = spec.get("validation") or {}
    if t == "double":
        return "float"
    if t == "int":
        return "int"
    if t == "bool":
        return "bool"
    if t == "string":
        return "joint" if "joint_name<>" in val else "str"
    if t == "double_array":
        return {True: "per_joint", "rows": "per_joint_rows", False: "floats"}[pj]
    if t == "string_array":
        if "joint_names<>" in val:
            return "joints"
        return "per_joint_str" if pj else "strs"
    raise SchemaError(f"{key}: type {t!r} is not one of {_SCHEMA_TYPES}")


def _param(key: str, spec: dict) -> Param:
    unknown = set(spec) - _FIELDS
    if unknown:
        raise SchemaError(f"{key}: unknown schema fields {sorted(unknown)}")
    kind = _kind(key, spec)
    lo = hi = None
    lo_open = hi_open = False
    choices = length = None
    for name, arg in (spec.get("validation") or {}).items():
        base = name[:-2] if name.endswith("<>") else name
        base = base[len("element_"):] if base.startswith("element_") else base
        if base not in _VALIDATIONS:
            raise SchemaError(f"{key}: unknown validation {name!r}")
        if base == "bounds":
            lo, hi = float(arg[0]), float(arg[1])
        elif base in ("gt", "gt_eq"):
            lo, lo_open = float(arg[0]), base == "gt"
        elif base in ("lt", "lt_eq"):
            hi, hi_open = float(arg[0]), base == "lt"
        elif base in ("one_of", "subset_of"):
            choices = tuple(arg[0])
        elif base == "fixed_size":
            length = int(arg[0])
    default = spec.get("default_value", REQUIRED)
    if isinstance(default, list):
        default = tuple(default)
    if kind == "float" and isinstance(default, int) and not isinstance(default, bool):
        default = float(default)
    return Param(key, kind, default, str(spec.get("description", "")), str(spec.get("unit", "")), lo, hi, lo_open,
                 hi_open, choices, length, bool(spec.get("allow_empty", False)), bool(spec.get("read_only", True)))


def _is_leaf(spec: Any) -> bool:
    return isinstance(spec, dict) and isinstance(spec.get("type"), str) and spec["type"] in _SCHEMA_TYPES


def _walk(prefix: str, tree: dict, params: dict, sections: dict) -> None:
    for name, spec in tree.items():
        if name == "__description":
            sections[prefix.rstrip(".")] = str(spec)
            continue
        key = prefix + name
        if key.startswith(RESERVED_PREFIXES) or (key + ".").startswith(RESERVED_PREFIXES):
            raise SchemaError(f"{key}: the prefixes {RESERVED_PREFIXES} are rclpy's")
        if _is_leaf(spec):
            params[key] = _param(key, spec)
        elif isinstance(spec, dict):
            _walk(key + ".", spec, params, sections)
        else:
            raise SchemaError(f"{key}: neither a parameter nor a group")


@lru_cache(maxsize=1)
def load_schema(path: Path = SCHEMA_FILE) -> tuple[dict[str, Param], dict[str, str]]:
    """(params by dotted key, section descriptions) of a schema file (cached). Raises
    ``SchemaError`` for a malformed schema (wrong top-level key, unknown fields, types or
    validations)."""
    data = yaml.safe_load(Path(path).read_text())
    if not isinstance(data, dict) or set(data) != {NODE}:
        raise SchemaError(f"{path}: expected one top-level key {NODE!r}")
    params: dict[str, Param] = {}
    sections: dict[str, str] = {}
    _walk("", data[NODE], params, sections)
    return params, sections


PARAMS, SECTIONS = load_schema()
#: the top-level keys (no section)
ROOT_KEYS = tuple(k for k, p in PARAMS.items() if not p.section)


def section_params(name: str) -> dict[str, Param]:
    """The params of one section, keyed relative to it (``"then.blend_time"`` for ``task``)."""
    pre = name + "."
    return {k[len(pre):]: p for k, p in PARAMS.items() if k.startswith(pre)}


def runtime_keys() -> tuple[str, ...]:
    """The dotted keys the node accepts at runtime (``read_only: false``)."""
    return tuple(k for k, p in PARAMS.items() if not p.read_only)


@dataclass(frozen=True)
class ParamDescriptor:
    """What a ROS node needs to declare a parameter (rcl_interfaces ParameterDescriptor): flat
    dotted name, ROS type, default (None: declared without a value), description with unit and
    range, bounds, choices, read_only, unit."""

    name: str
    ros_type: str
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple | None = None
    read_only: bool = True
    unit: str = ""

    @property
    def range_text(self) -> str:
        """The allowed values as text (see ``Param.range_text``)."""
        return Param("x", "float", lo=self.lo, hi=self.hi, choices=self.choices).range_text()


def descriptors(n_joints: int | None = None) -> list[ParamDescriptor]:
    """One descriptor per schema key, in file order; per-joint scalar defaults are broadcast to
    ``n_joints`` when given."""
    out = []
    for key, p in PARAMS.items():
        d = p.default
        if d is REQUIRED:
            d = None
        elif isinstance(d, tuple):
            d = list(d)
        elif n_joints is not None and p.kind in ("per_joint", "per_joint_str"):
            d = [d] * n_joints
        out.append(ParamDescriptor(key, p.ros_type, d, p.text(), p.lo, p.hi, p.choices, p.read_only, p.unit))
    return out


def help_text(prog: str, intro: str, params: Sequence[ParamDescriptor], width: int = 100) -> str:
    """``--help`` of a node's console script: the usage line, ``intro`` and one entry per
    parameter (name, ROS type, default, whether it may change at runtime, description with unit
    and range), wrapped to ``width`` columns."""
    out = [f"usage: {prog} [-h] [--ros-args [-p NAME:=VALUE ...] [--params-file FILE] [-r FROM:=TO ...]]", "",
           intro.strip().replace("``", ""), "", "parameters (-p NAME:=VALUE, or a --params-file):"]
    for d in params:
        if d.default is None:
            dflt = "none"
        elif isinstance(d.default, str):
            dflt = repr(d.default) if d.default == "" or len(d.default) < 40 else f"{d.default[:37]!r}..."
        else:
            dflt = str(d.default)
        head = f"  {d.name} ({d.ros_type}, default {dflt}{', runtime' if not d.read_only else ''})"
        out.append(head)
        out += textwrap.wrap(d.description, width, initial_indent="      ", subsequent_indent="      ")
    return "\n".join(out) + "\n"


def markdown() -> str:
    """docs/parameters.md: every parameter with type, default, unit, range, runtime flag and
    description, by section (``python -m umvic_ros.params.schema > docs/parameters.md``)."""
    lines = ["# Parameters of umvic_controller", "",
             "Generated from `umvic_ros/params/schema.yaml` by `python -m umvic_ros.params.schema > "
             "docs/parameters.md`; test/test_params_schema.py checks that it is up to date. Per-joint arrays "
             "are in the order of `joints`. Runtime: the node accepts a validated update while it runs.", ""]
    current = None
    for key, p in PARAMS.items():
        sec = p.section
        if sec != current:
            current = sec
            title = f"`{sec}`: {SECTIONS.get(sec, '')}" if sec else "top level"
            lines += ["", f"## {title}", "", "| key | type | default | unit | range | runtime | description |",
                      "|---|---|---|---|---|---|---|"]
        d = "(required)" if p.default is REQUIRED else (list(p.default) if isinstance(p.default, tuple) else p.default)
        kind = p.ros_type + (" (per joint)" if p.kind.startswith("per_joint") else "")
        lines.append(f"| `{key}` | {kind} | `{d}` | {p.unit} | {p.range_text()} | "
                     f"{'no' if p.read_only else 'yes'} | {p.description.replace('|', chr(92) + '|')} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(markdown(), end="")
