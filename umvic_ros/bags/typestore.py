"""The message types of umvic_ros bags: the rosbags typestore for ROS 2 Jazzy.

Every bag this package writes is serialized by this typestore, never by rclpy. The reason is a
quirk of Fast-CDR (what rclpy's ``serialize_message`` and the DDS wire use): for an EMPTY
sequence of 8-byte primitives it still aligns to 8 after the length, so it inserts 4 padding
bytes that the OMG CDR encoding (and the rosbags deserializer) does not expect. rosbags then
rejects the message ("CDR message size mismatch"), or worse, reads a following array from the
wrong offset. :func:`cdr_readable` tells the two apart, and :func:`from_ros_message` converts a
message object of another library (rclpy's generated classes, duck-typed: nothing here
imports rclpy) into the typestore's class so that it can be re-serialized canonically.

"""

from __future__ import annotations

from functools import cache
from typing import TYPE_CHECKING

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

#: the ROS 2 distribution the package targets
STORE = Stores.ROS2_JAZZY

#: numpy dtype of each rosbags primitive name (``bool``, ``byte``, ``char`` included)
_DTYPES: dict[str, type] = {
    'bool': np.bool_,
    'byte': np.uint8,
    'char': np.uint8,
    'int8': np.int8,
    'int16': np.int16,
    'int32': np.int32,
    'int64': np.int64,
    'uint8': np.uint8,
    'uint16': np.uint16,
    'uint32': np.uint32,
    'uint64': np.uint64,
    'float32': np.float32,
    'float64': np.float64,
}


@cache
def typestore() -> Typestore:
    """Return the (shared) ROS 2 Jazzy typestore."""
    return get_typestore(STORE)


def cdr_readable(data: bytes | memoryview, msgtype: str, store: Typestore | None = None) -> bool:
    """Tell whether rosbags reads serialized ``data`` back as one whole ``msgtype`` message.

    A message with the Fast-CDR padding of empty 8-byte sequences (see the module docstring)
    is not readable: the deserializer stops at least 4 bytes before the end of the data.

    Args:
        data: CDR message including the 4-byte encapsulation header.
        msgtype: Message type name, e.g. ``sensor_msgs/msg/JointState``.
        store: Typestore, default :func:`typestore`.

    Returns:
        True if the typestore deserializes ``data`` without error.

    """
    store = store or typestore()
    try:
        store.deserialize_cdr(data, msgtype)
    except SerdeError:
        return False
    return True


def from_ros_message(msg: object, msgtype: str, store: Typestore | None = None) -> object:
    """Convert a message object of another library into the typestore's ``msgtype`` class.

    The conversion is driven by the typestore's field definitions and reads the fields of
    ``msg`` by attribute (rclpy's generated classes, rosbags' own classes, or any object with
    the same attribute names). Numeric arrays become numpy arrays of the field's dtype.

    Args:
        msg: Source message.
        msgtype: Message type name of ``msg``.
        store: Typestore, default :func:`typestore`.

    Returns:
        An instance of ``store.types[msgtype]``.

    Raises:
        TypeError: A field of ``msg`` is missing or cannot be converted; the message names
            the type and the field.

    """
    store = store or typestore()
    return _convert_name(msg, msgtype, store)


def _convert_name(msg: object, msgtype: str, store: Typestore) -> object:
    _, fields = store.fielddefs[msgtype]
    values = {}
    for name, desc in fields:
        try:
            value = getattr(msg, name)
        except AttributeError:
            msg_ = f'{msgtype}: source message has no field {name!r}'
            raise TypeError(msg_) from None
        try:
            values[name] = _convert_field(value, desc, store)
        except (TypeError, ValueError) as exc:
            msg_ = f'{msgtype}.{name}: {exc}'
            raise TypeError(msg_) from exc
    return store.types[msgtype](**values)


def _convert_field(value: object, desc: tuple, store: Typestore) -> object:
    kind, rest = desc
    if kind == Nodetype.BASE:
        return _convert_base(value, rest[0])
    if kind == Nodetype.NAME:
        return _convert_name(value, rest, store)
    # ARRAY or SEQUENCE: rest = (element description, length)
    elem, _ = rest
    ekind, erest = elem
    if ekind == Nodetype.BASE and erest[0] in _DTYPES:
        return np.asarray(value, dtype=_DTYPES[erest[0]])
    return [_convert_field(item, elem, store) for item in value]  # type: ignore[attr-defined]


def _convert_base(value: object, basename: str) -> object:
    if basename == 'string':
        if not isinstance(value, str):
            msg = f'expected str, got {type(value).__name__}'
            raise TypeError(msg)
        return value
    if basename in {'float32', 'float64'}:
        return float(value)  # type: ignore[arg-type]
    if basename == 'bool':
        return bool(value)
    if isinstance(value, bytes):  # rclpy gives byte fields as bytes of length 1
        return value[0]
    return int(value)  # type: ignore[call-overload]
