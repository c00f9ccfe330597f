"""Series-elastic actuator parameters (``config/sea_arm.yaml``).

Per joint: flexure stiffness K, flexure damping D, reflected motor inertia J and the motor
torque limit tau_max, i.e. the motor-side model of paper eq. (2)
``J th'' + D (th' - q') + K (th - q) = tau_m``, plus link-side friction that only the
simulator applies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import yaml

from umvic_ros.paths import config_path

_PER_JOINT_KEYS = ("K", "D", "J", "tau_max")


class DescriptionError(ValueError):
    """The robot description (URDF or SEA file) is inconsistent or invalid."""


@dataclass(frozen=True)
class SeaParameters:
    """Diagonal SEA parameters, arrays in ``joint_names`` order.

    ``K`` [Nm/rad], ``D`` [Nms/rad], ``J`` [kg m^2], ``tau_max`` [Nm] (all > 0), and the
    simulator-only link friction ``link_viscous`` [Nms/rad], ``link_coulomb`` [Nm] (>= 0).
    """

    joint_names: tuple[str, ...]
    K: np.ndarray
    D: np.ndarray
    J: np.ndarray
    tau_max: np.ndarray
    link_viscous: np.ndarray = field(default=None)  # type: ignore[assignment]
    link_coulomb: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        if n == 0:
            raise DescriptionError("SEA parameters: no joints")
        if len(set(self.joint_names)) != n:
            raise DescriptionError(f"SEA parameters: duplicated joint names {self.joint_names}")
        for key in ("link_viscous", "link_coulomb"):
            if getattr(self, key) is None:
                object.__setattr__(self, key, np.zeros(n))
        for key in _PER_JOINT_KEYS + ("link_viscous", "link_coulomb"):
            arr = np.array(getattr(self, key), dtype=float).reshape(-1)
            if arr.shape != (n,):
                raise DescriptionError(f"SEA parameter {key}: {arr.size} values for {n} joints")
            positive = key in _PER_JOINT_KEYS
            for name, v in zip(self.joint_names, arr):
                if not math.isfinite(v) or (v <= 0.0 if positive else v < 0.0):
                    need = "> 0" if positive else ">= 0"
                    raise DescriptionError(f"SEA parameter {key} of {name} is {v}; must be finite and {need}")
            arr.setflags(write=False)
            object.__setattr__(self, key, arr)

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.joint_names)

    def with_values(self, **arrays: np.ndarray) -> "SeaParameters":
        """A copy with some arrays replaced (e.g. ``K=...``, ``joint_names`` order), validated
        again (``DescriptionError``); used for deliberate perturbation."""
        return replace(self, **arrays)

    @classmethod
    def from_mapping(cls, data: Mapping, joint_names: Sequence[str] | None = None) -> "SeaParameters":
        """Build from the parsed YAML (``joints: {name: {K, D, J, tau_max}}``, optional
        ``joint_order`` and ``link_friction: {viscous, coulomb: {name: value}}``, missing
        friction entries 0). ``joint_names`` selects and orders the joints (default
        ``joint_order``, else the file's order).

        Raises:
            DescriptionError: no ``joints`` mapping, a joint without parameters, unknown or
                missing keys, non-numeric or out-of-range values.
        """
        if not isinstance(data, Mapping) or not isinstance(data.get("joints"), Mapping):
            raise DescriptionError("SEA file: needs a 'joints' mapping")
        per_joint = data["joints"]
        order = list(joint_names) if joint_names is not None else list(data.get("joint_order") or per_joint)
        missing = [j for j in order if j not in per_joint]
        if missing:
            raise DescriptionError(f"SEA file: no parameters for joints {missing}")
        values: dict[str, list[float]] = {k: [] for k in _PER_JOINT_KEYS}
        for j in order:
            entry = per_joint[j]
            if not isinstance(entry, Mapping):
                raise DescriptionError(f"SEA file: joint {j} must map K, D, J, tau_max")
            unknown = set(entry) - set(_PER_JOINT_KEYS)
            if unknown:
                raise DescriptionError(f"SEA file: unknown keys {sorted(unknown)} for joint {j}")
            for k in _PER_JOINT_KEYS:
                if k not in entry:
                    raise DescriptionError(f"SEA file: joint {j} has no {k}")
                try:
                    values[k].append(float(entry[k]))
                except (TypeError, ValueError):
                    raise DescriptionError(f"SEA file: {k} of {j} is not a number: {entry[k]!r}") from None
        friction = data.get("link_friction") or {}
        fr = {}
        for k in ("viscous", "coulomb"):
            table = friction.get(k) or {}
            fr[k] = [float(table.get(j, 0.0)) for j in order]
        return cls(
            joint_names=tuple(order),
            K=np.array(values["K"]),
            D=np.array(values["D"]),
            J=np.array(values["J"]),
            tau_max=np.array(values["tau_max"]),
            link_viscous=np.array(fr["viscous"]),
            link_coulomb=np.array(fr["coulomb"]),
        )

    @classmethod
    def from_yaml(cls, path: str | Path | None = None, joint_names: Sequence[str] | None = None) -> "SeaParameters":
        """Load ``config/sea_arm.yaml`` (or ``path``) through ``from_mapping`` (its errors; an
        unreadable file raises OSError)."""
        path = Path(path) if path is not None else config_path("sea_arm.yaml")
        with open(path) as f:
            data = yaml.safe_load(f)
        return cls.from_mapping(data, joint_names)
