"""Rosbag2 writer for umvic_ros bags (MCAP storage, rosbag2 version 9).

A thin layer over :class:`rosbags.rosbag2.Writer` that

* registers topics by name with their type and the QoS they were offered with,
* serializes message objects with the Jazzy typestore (:func:`write`), and
* accepts CDR bytes received from DDS (:func:`write_cdr`), checked to be readable by rosbags
  and re-serialized canonically when they are not (the Fast-CDR padding quirk, see
  :mod:`umvic_ros.bags.typestore`), so that every bag written here reads back with rosbags.

It should be used as a context manager::

    with BagWriter(path, custom_data={'experiment': 'phri_slow'}) as bag:
        bag.add_topic('/joint_states', 'sensor_msgs/msg/JointState', qos)
        bag.write('/joint_states', t_ns, msg)

"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from rosbags.interfaces import Qos
from rosbags.rosbag2 import StoragePlugin, Writer

from .qos import qos_from_fields
from .typestore import cdr_readable, typestore

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence
    from types import TracebackType
    from typing import Literal, Self

    from rosbags.interfaces import Connection


class BagError(ValueError):
    """A bag cannot be written or read as asked; the message names the topic or key."""


class BagFile:
    """A bag as a context manager: ``open()`` on entering, ``close()`` on leaving (also on error,
    so that what a writer wrote stays readable)."""

    def open(self) -> None:
        """Open the bag."""
        raise NotImplementedError

    def close(self) -> None:
        """Close the bag."""
        raise NotImplementedError

    def __enter__(self) -> Self:
        """Open the bag when entering the context."""
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc_val: BaseException | None,
        exc_tb: TracebackType | None,
    ) -> Literal[False]:
        """Close the bag."""
        self.close()
        return False


class BagWriter(BagFile):
    """Rosbag2 (MCAP) writer serializing with the ROS 2 Jazzy typestore.

    Attributes:
        path: Bag directory (created; must not exist).
        counts: Messages written per topic.
        repaired: Per topic, CDR messages that were not readable by rosbags as received and
            were re-serialized by the typestore.

    """

    def __init__(self, path: Path | str, custom_data: Mapping[str, object] | None = None) -> None:
        """Initialize writer.

        Args:
            path: Bag directory to create.
            custom_data: Key-value pairs stored in ``metadata.yaml`` (``custom_data``);
                values that are not strings are stored as JSON.

        Raises:
            BagError: ``path`` exists already.

        """
        self.path = Path(path)
        if self.path.exists():
            msg = f'bag {self.path} exists already, not overwriting'
            raise BagError(msg)
        self.store = typestore()
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._connections: dict[str, Connection] = {}
        self.counts: dict[str, int] = {}
        self.repaired: dict[str, int] = {}
        self._custom: dict[str, str] = {}
        for key, value in (custom_data or {}).items():
            self.set_custom_data(key, value)

    def set_custom_data(self, key: str, value: object) -> None:
        """Store ``key: value`` in the bag's ``custom_data`` (JSON unless ``value`` is a str)."""
        text = value if isinstance(value, str) else json.dumps(value, sort_keys=True)
        self._custom[key] = text
        self._writer.set_custom_data(key, text)

    def open(self) -> None:
        """Create the bag directory and its MCAP file."""
        self._writer.open()

    def add_topic(
        self,
        topic: str,
        msgtype: str,
        qos: Qos | Mapping[str, object] | Sequence[Qos] = (),
    ) -> None:
        """Register a topic.

        Args:
            topic: Absolute topic name.
            msgtype: Message type name, e.g. ``sensor_msgs/msg/JointState``.
            qos: The offered QoS: a profile, plain values (see
                :func:`~umvic_ros.bags.qos.qos_from_fields`) or a list of profiles.

        Raises:
            BagError: Topic registered twice or type unknown to the typestore.

        """
        if topic in self._connections:
            msg = f'topic {topic!r} is registered already'
            raise BagError(msg)
        if msgtype not in self.store.types:
            msg = f'topic {topic!r}: message type {msgtype!r} is not in the ROS 2 Jazzy typestore'
            raise BagError(msg)
        if isinstance(qos, Qos):
            profiles = [qos]
        elif isinstance(qos, Mapping):
            profiles = [qos_from_fields(qos)]
        else:
            profiles = list(qos)
        self._connections[topic] = self._writer.add_connection(
            topic,
            msgtype,
            typestore=self.store,
            offered_qos_profiles=profiles,
        )
        self.counts[topic] = 0
        self.repaired[topic] = 0

    @property
    def topics(self) -> dict[str, str]:
        """Registered topics: name -> message type."""
        return {name: conn.msgtype for name, conn in self._connections.items()}

    def _connection(self, topic: str) -> Connection:
        try:
            return self._connections[topic]
        except KeyError:
            msg = f'topic {topic!r} is not registered; registered: {sorted(self._connections)}'
            raise BagError(msg) from None

    def write(self, topic: str, timestamp: int, message: object) -> None:
        """Serialize a typestore message with the typestore and write it.

        Args:
            topic: Registered topic.
            timestamp: Log time (ns).
            message: Instance of the topic's typestore class (see
                :func:`~umvic_ros.bags.typestore.from_ros_message` for other classes).

        """
        conn = self._connection(topic)
        data = self.store.serialize_cdr(message, conn.msgtype)
        self._writer.write(conn, timestamp, data)
        self.counts[topic] += 1

    def write_cdr(
        self,
        topic: str,
        timestamp: int,
        data: bytes | memoryview,
        repair: Callable[[bytes | memoryview], object] | None = None,
    ) -> None:
        """Write serialized CDR data, as received from DDS.

        Data that rosbags cannot read back (Fast-CDR padding) is re-serialized from
        ``repair(data)``, which must return the message as a typestore instance (the recorder
        deserializes with rclpy and converts with
        :func:`~umvic_ros.bags.typestore.from_ros_message`).

        Args:
            topic: Registered topic.
            timestamp: Log time (ns).
            data: CDR message with its encapsulation header.
            repair: Decoder for unreadable data.

        Raises:
            BagError: The data is not readable and no ``repair`` was given.

        """
        conn = self._connection(topic)
        if not cdr_readable(data, conn.msgtype, self.store):
            if repair is None:
                msg = (
                    f'topic {topic!r}: {len(data)} bytes of CDR are not a readable '
                    f'{conn.msgtype} (empty float64 array serialized by Fast-CDR?)'
                )
                raise BagError(msg)
            data = self.store.serialize_cdr(repair(data), conn.msgtype)
            self.repaired[topic] += 1
        self._writer.write(conn, timestamp, data)
        self.counts[topic] += 1

    def close(self) -> None:
        """Write the MCAP summary and ``metadata.yaml``."""
        self._writer.close()

