"""The gain set of the UMVIC law: four per-joint gains as one (4, n) array.

Gains are diagonal, one value per joint, model joint order: K_PM (motor position, Nm/rad:
K_PM th_E in eq. 5; in V, eq. 13), K_DM (motor damping, Nms/rad: K_DM th_E'), K_PJ (link
position, Nm/rad: K_PJ q_ES; in V), K_DJ (link damping, Nms/rad: a_v1 K_DJ q_E'; eq. 17).
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

GAIN_NAMES: tuple[str, ...] = ("K_PM", "K_DM", "K_PJ", "K_DJ")
#: rows of GainSet.array
PM, DM, PJ, DJ = 0, 1, 2, 3


class GainError(ValueError):
    """A gain set is unsafe; the message names the gain, the joint and the numbers."""


# --------------------------------------------------------------------------- GainSet
class GainSet:
    """Four per-joint gain arrays, as named views ``K_PM, K_DM, K_PJ, K_DJ`` of one (4, n)
    float array ``array`` (rows PM, DM, PJ, DJ). Also used for the rates K'. Built from n
    (zeros) or from a (4, n) array (copied; ValueError for another shape)."""

    __slots__ = ("array", "K_PM", "K_DM", "K_PJ", "K_DJ")

    def __init__(self, n_or_array: int | np.ndarray):
        if isinstance(n_or_array, (int, np.integer)):
            self.array = np.zeros((4, int(n_or_array)))
        else:
            a = np.array(n_or_array, dtype=float)
            if a.ndim != 2 or a.shape[0] != 4:
                raise ValueError(f"GainSet: array of shape {a.shape}, expected (4, n)")
            self.array = a
        self.K_PM, self.K_DM, self.K_PJ, self.K_DJ = self.array

    @classmethod
    def from_mapping(cls, gains: Mapping[str, Sequence[float]] | "GainSet", n: int,
                     joint_names: Sequence[str] | None = None) -> "GainSet":
        """From ``{"K_PM": [...], ...}`` (all four required; arrays in model order). Checks
        shapes and finiteness only (``check_gain_values`` checks signs)."""
        if isinstance(gains, GainSet):
            return gains.copy()
        missing = [k for k in GAIN_NAMES if k not in gains]
        unknown = [k for k in gains if k not in GAIN_NAMES]
        if missing or unknown:
            raise GainError(f"gains: missing {missing}, unknown {unknown}; need exactly {list(GAIN_NAMES)}")
        out = cls(n)
        for r, k in enumerate(GAIN_NAMES):
            out.array[r] = gain_vector(gains[k], n, f"gains.{k}", joint_names)
        return out

    def copy(self) -> "GainSet":
        """A writable copy."""
        return GainSet(self.array.copy())

    def freeze(self) -> "GainSet":
        """Make the array and its views read-only (returns self)."""
        for a in (self.array, self.K_PM, self.K_DM, self.K_PJ, self.K_DJ):
            a.setflags(write=False)
        return self

    def as_dict(self) -> dict[str, np.ndarray]:
        """Copies, keyed by gain name."""
        return {k: self.array[r].copy() for r, k in enumerate(GAIN_NAMES)}

    def __repr__(self) -> str:
        return "GainSet(" + ", ".join(f"{k}={self.array[r].tolist()}" for r, k in enumerate(GAIN_NAMES)) + ")"


def gain_vector(v, n: int, key: str, joint_names: Sequence[str] | None = None) -> np.ndarray:
    """``v`` as a finite (n,) float array for the gain ``key`` (model order); raises GainError
    (not numbers, another length, a non-finite value: named with its joint)."""
    try:
        a = np.array(v, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise GainError(f"{key}: {v!r} is not a list of numbers") from None
    if a.shape != (n,):
        raise GainError(f"{key}: {a.size} values for {n} joints")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        i = int(bad[0])
        raise GainError(f"{key} of {_jn(joint_names, i)}: {a[i]} is not finite")
    return a


def _jn(joint_names: Sequence[str] | None, i: int) -> str:
    return joint_names[i] if joint_names is not None else f"joint {i}"
