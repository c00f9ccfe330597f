"""Runtime updates of a loaded parameter set (what the node's parameter callback forwards).

    new = updated(cfg, {"gains.K_PJ": [...]})   # flat names, per-joint arrays in ``joints`` order

Only keys declared ``read_only: false`` in the schema may change while the node runs; the new
set is validated as a whole by the loader (gain conditions of the nominal and contact sets
included) and returned, the old one is unchanged. Raises ``ConfigError`` with the reason.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from umvic_ros.params.loader import Config, ConfigError
from umvic_ros.params.schema import PARAMS


def is_runtime(name: str) -> bool:
    """Whether the dotted key may change while the node runs."""
    p = PARAMS.get(name)
    return p is not None and not p.read_only


def updated(cfg: Config, changes: Mapping[str, Any]) -> Config:
    """``cfg`` with ``changes`` (flat dotted names) applied and re-validated, as a new
    ``Config`` (module docstring). Raises ``ConfigError`` for a read-only key or a refused set."""
    for name in changes:
        if not is_runtime(name):
            raise ConfigError(f"{name}: read-only at runtime (restart the node to change it)")
    plain = {k: (list(v) if isinstance(v, (tuple, np.ndarray)) else v) for k, v in changes.items()}
    return cfg.updated(plain)


def changed_gains(old: Config, new: Config) -> dict[str, np.ndarray]:
    """{gain name: new (n,) target, model order} for the nominal gain targets that differ
    between two sets (empty when either has no ``gains`` section)."""
    a, b = old.section("gains"), new.section("gains")
    if a is None or b is None:
        return {}
    return {k: np.array(getattr(b, k)) for k in ("K_PM", "K_DM", "K_PJ", "K_DJ")
            if not np.array_equal(getattr(a, k), getattr(b, k))}
