"""Builders of typestore messages (the types umvic_ros topics use), e.g. for synthetic bags.

Times are seconds (float) and become ``builtin_interfaces/Time``; arrays become float64.

"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .typestore import typestore

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import ArrayLike


def time(t: float) -> object:
    """Return ``builtin_interfaces/msg/Time`` for ``t`` seconds (``t >= 0``)."""
    sec = math.floor(t)
    nanosec = round((t - sec) * 1e9)
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return typestore().types['builtin_interfaces/msg/Time'](sec=int(sec), nanosec=int(nanosec))


def header(t: float, frame_id: str = '') -> object:
    """Return ``std_msgs/msg/Header`` stamped ``t`` seconds."""
    return typestore().types['std_msgs/msg/Header'](stamp=time(t), frame_id=frame_id)


def joint_state(
    t: float,
    names: Sequence[str],
    position: ArrayLike,
    velocity: ArrayLike | None = None,
    effort: ArrayLike | None = None,
) -> object:
    """Return ``sensor_msgs/msg/JointState``; missing arrays are zeros (never empty)."""
    n = len(names)
    zeros = np.zeros(n)

    def arr(x: ArrayLike | None) -> np.ndarray:
        return zeros.copy() if x is None else np.asarray(x, dtype=np.float64).reshape(n)

    return typestore().types['sensor_msgs/msg/JointState'](
        header=header(t),
        name=list(names),
        position=arr(position),
        velocity=arr(velocity),
        effort=arr(effort),
    )


def float_array(data: ArrayLike) -> object:
    """Return ``std_msgs/msg/Float64MultiArray`` with an empty layout."""
    types = typestore().types
    return types['std_msgs/msg/Float64MultiArray'](
        layout=types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0),
        data=np.asarray(data, dtype=np.float64).reshape(-1),
    )


def wrench(t: float, force: ArrayLike, torque: ArrayLike = (0.0, 0.0, 0.0), frame_id: str = 'base') -> object:
    """Return ``geometry_msgs/msg/WrenchStamped``."""
    types = typestore().types
    vec = types['geometry_msgs/msg/Vector3']
    f = np.asarray(force, dtype=float).reshape(3)
    tq = np.asarray(torque, dtype=float).reshape(3)
    return types['geometry_msgs/msg/WrenchStamped'](
        header=header(t, frame_id),
        wrench=types['geometry_msgs/msg/Wrench'](
            force=vec(x=f[0], y=f[1], z=f[2]),
            torque=vec(x=tq[0], y=tq[1], z=tq[2]),
        ),
    )


def string(data: str) -> object:
    """Return ``std_msgs/msg/String``."""
    return typestore().types['std_msgs/msg/String'](data=data)


def clock(t: float) -> object:
    """Return ``rosgraph_msgs/msg/Clock`` at ``t`` seconds."""
    return typestore().types['rosgraph_msgs/msg/Clock'](clock=time(t))
