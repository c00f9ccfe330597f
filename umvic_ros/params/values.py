"""Validated values: the error, the section value type, and the conversion of one parameter.

``convert(key, value, param, ctx)`` checks one value against its schema entry (``schema.Param``)
and returns it typed: per-joint arrays reordered from the ``joints`` order to the model's,
read-only. Raises ``ConfigError`` naming the dotted key and the reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from umvic_ros.params.schema import Param


class ConfigError(ValueError):
    """Invalid controller parameters; the message names the dotted key and the reason."""


class Values:
    """A validated plain section: attribute (and ``[]``) access by key; nested keys as nested Values."""

    def __init__(self, items: Mapping[str, Any]):
        """Args: items: {key relative to the section (dots for nesting): validated value}."""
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
        """The value of key ``k`` (AttributeError if unknown)."""
        try:
            return self._d[k]
        except KeyError:
            raise AttributeError(k) from None

    def __getitem__(self, k: str) -> Any:
        """The value of a (dotted) key."""
        head, _, rest = k.partition(".")
        v = self._d[head]
        return v[rest] if rest else v

    def __contains__(self, k: str) -> bool:
        """Whether the (dotted) key exists."""
        try:
            self[k]
            return True
        except (KeyError, TypeError):
            return False

    def __setattr__(self, k, v):
        """Refused: the values are read-only."""
        raise AttributeError("config values are read-only")

    def keys(self):
        """The top-level keys."""
        return self._d.keys()

    def to_dict(self) -> dict:
        """A nested plain dict."""
        return {k: (v.to_dict() if isinstance(v, Values) else v) for k, v in self._d.items()}

    def __repr__(self) -> str:
        """``Values({...})``."""
        return f"Values({self.to_dict()!r})"


@dataclass
class Context:
    """What a section's builder needs: the model, the joint orders, which keys were given."""

    model: Any
    joint_names: tuple[str, ...]  # model order
    param_joints: tuple[str, ...]  # the ``joints`` key's order
    from_param: np.ndarray  # model_array = param_array[from_param]
    given: frozenset  # dotted keys present in the input

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.joint_names)


# ----------------------------------------------------------------------- values
def _num(key: str, v, p: Param, integer: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ConfigError(f"{key}: {v!r} is not a number")
    if integer and not float(v).is_integer():
        raise ConfigError(f"{key}: {v!r} is not an integer")
    x = float(v)
    # a float whose default is +inf ("no bound") may be given as +inf
    if not math.isfinite(x) and not (p.kind == "float" and x == math.inf and p.default == math.inf):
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
    """Validate one value of parameter ``p`` (``key`` = its full dotted name) and return it typed
    (float, int, bool, str, tuple of str, or a read-only float array); per-joint arrays come out
    in model order. Raises ``ConfigError`` naming the key (and the joint) and the reason."""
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


def default_for(p: Param, ctx: Context) -> Any:
    """The schema default of ``p`` as an input value: a scalar per-joint default broadcast to
    ``ctx.n`` values, a tuple as a list (``convert`` then checks it like a given value)."""
    d = p.default
    if p.kind in ("per_joint", "per_joint_str") and not isinstance(d, (list, tuple, np.ndarray)):
        return [d] * ctx.n
    return list(d) if isinstance(d, tuple) else d
