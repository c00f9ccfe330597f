"""QoS profiles as rosbag2 stores them (``offered_qos_profiles``).

The nodes describe QoS as plain values (``umvic_ros.runtime.topics.qos_fields``: history, depth,
reliability, durability, spelled as rosbag2 version 9 spells them); this module turns them
into rosbags' :class:`~rosbags.interfaces.Qos` and back, without rclpy.

"""

from __future__ import annotations

from typing import TYPE_CHECKING

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

if TYPE_CHECKING:
    from collections.abc import Mapping

#: rosbag2's "unset" duration (deadline, lifespan, lease): the middleware default (infinite)
UNSET = QosTime(0, 0)

_ENUMS = {
    'history': QosHistory,
    'reliability': QosReliability,
    'durability': QosDurability,
}


def qos_from_fields(fields: Mapping[str, object]) -> Qos:
    """Build a rosbags QoS profile from plain values.

    Args:
        fields: ``history`` (``keep_last``/``keep_all``), ``depth`` (int >= 0),
            ``reliability`` (``reliable``/``best_effort``), ``durability``
            (``volatile``/``transient_local``); other keys are refused.

    Returns:
        The profile; deadline, lifespan and liveliness lease are unset, liveliness automatic.

    Raises:
        ValueError: Unknown key, missing key or unknown value; the message names the key.

    """
    unknown = set(fields) - {*_ENUMS, 'depth'}
    if unknown:
        msg = f'QoS: unknown keys {sorted(unknown)}; expected {sorted({*_ENUMS, "depth"})}'
        raise ValueError(msg)
    values: dict[str, object] = {}
    for key, enum in _ENUMS.items():
        if key not in fields:
            msg = f'QoS: missing {key!r}'
            raise ValueError(msg)
        name = str(fields[key]).upper()
        if name not in enum.__members__:
            choices = [x.lower() for x in enum.__members__]
            msg = f'QoS {key}: {fields[key]!r} is not one of {choices}'
            raise ValueError(msg)
        values[key] = enum.__members__[name]
    depth = fields.get('depth')
    if not isinstance(depth, int) or isinstance(depth, bool) or depth < 0:
        msg = f'QoS depth: {depth!r} must be an int >= 0'
        raise ValueError(msg)
    return Qos(
        history=values['history'],  # type: ignore[arg-type]
        depth=depth,
        reliability=values['reliability'],  # type: ignore[arg-type]
        durability=values['durability'],  # type: ignore[arg-type]
        deadline=UNSET,
        lifespan=UNSET,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=UNSET,
        avoid_ros_namespace_conventions=False,
    )


def qos_to_fields(qos: Qos) -> dict[str, object]:
    """Return the plain values of ``qos`` (the inverse of :func:`qos_from_fields`)."""
    return {
        'history': qos.history.name.lower(),
        'depth': qos.depth,
        'reliability': qos.reliability.name.lower(),
        'durability': qos.durability.name.lower(),
    }
