"""The controller's parameters: one declarative schema (``schema.yaml``), its loader and updates.

    from umvic_ros.params import load_config, build_controller
    cfg = load_config(mapping, model)                  # validated once, typed sections
    ctrl = build_controller("umvic", model, mapping)   # load (partial allowed) + control.factory

``schema`` reads schema.yaml, ``loader`` validates a set, ``sections`` builds the typed sections
and runs the cross-section checks, ``update`` is the runtime-update path.
"""

from __future__ import annotations

from typing import Mapping

from umvic_ros.control.factory import make_controller
from umvic_ros.params.loader import (Config, ConfigError, flatten, load_config, load_config_file, nest, set_dotted,
                                     unwrap)

__all__ = ["Config", "ConfigError", "build_controller", "flatten", "load_config", "load_config_file", "nest",
           "set_dotted"]


def build_controller(name: str | None, model, mapping: Mapping):
    """Load ``mapping`` (a whole parameter set, or with ``partial`` semantics when it has no
    ``joints`` key) and construct controller ``name`` (default: the set's ``controller``) for
    ``model`` (``ArmModel``). Raises ``ConfigError`` for refused parameters, ValueError for an
    unknown controller name (``control.factory.make_controller``)."""
    cfg = load_config(mapping, model, partial="joints" not in unwrap(mapping))
    return make_controller(name or cfg.controller, model, cfg)
