"""The simulator's evaluation-only signals as one vector (the ``sim/truth`` topic's layout).

``TRUTH_LAYOUT``: (name, size) in order; n = 7 joints, model order. ``truth_vector`` packs
``SeaArmSim.truth()`` (``SeaArmSim.truth_into`` writes the same vector into a given row);
``truth_offsets`` gives each name's slice.
"""

from __future__ import annotations

import numpy as np

TRUTH_LAYOUT = (
    ("time", 1), ("contact_force", 3), ("contact_force_norm", 1), ("hand_wrench", 6),
    ("tau_m_requested", 7), ("tau_m_applied", 7), ("clamp_count", 7),
    ("q", 7), ("dq", 7), ("theta", 7), ("dtheta", 7), ("tau_s", 7),
    ("energy", 1), ("T_link", 1), ("T_motor", 1), ("V_spring", 1), ("V_gravity", 1),
    ("peak_contact_force", 1),
)


def truth_offsets() -> dict[str, slice]:
    """{name: slice of the truth vector}."""
    out, i = {}, 0
    for name, size in TRUTH_LAYOUT:
        out[name] = slice(i, i + size)
        i += size
    return out


_TRUTH_SLICES = tuple((name, sl.start, sl.stop) for name, sl in truth_offsets().items())
_TRUTH_SIZE = _TRUTH_SLICES[-1][2]
#: values in one truth vector (94 for 7 joints)
TRUTH_SIZE = _TRUTH_SIZE


def truth_vector(tr: dict) -> np.ndarray:
    """``SeaArmSim.truth()`` as one vector in ``TRUTH_LAYOUT`` order (missing or None entries
    0; an entry of the wrong size is repeated/cut to its size, as np.resize does)."""
    out = np.empty(_TRUTH_SIZE)
    for name, a, b in _TRUTH_SLICES:
        v = tr.get(name)
        if v is None:
            out[a:b] = 0.0
            continue
        v = np.asarray(v, dtype=float).reshape(-1)
        out[a:b] = v if v.size == b - a else np.resize(v, b - a)
    return out
