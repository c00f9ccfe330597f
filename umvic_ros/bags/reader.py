"""Rosbag2 reader for umvic_ros bags: topics as numpy time series.

Reads any rosbag2 bag rosbags can open (MCAP or SQLite3) and deserializes with the Jazzy
typestore. The accessors gather one topic into arrays, one row per message in log-time order::

    with BagReader(path) as bag:
        js = bag.joint_states('/joint_states')      # JointStateSeries
        js.stamp, js.position[:, js.index('left_w1')]

"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml
from rosbags.rosbag2 import Reader

from .qos import qos_to_fields
from .typestore import typestore
from .writer import BagError, BagFile

if TYPE_CHECKING:
    from collections.abc import Iterable, Iterator, Sequence


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag: message type, message count, offered QoS (plain values)."""

    msgtype: str
    count: int
    qos: list[dict[str, object]]


@dataclass(frozen=True)
class JointStateSeries:
    """A ``sensor_msgs/JointState`` topic (also the "named vector" signal topics).

    Attributes:
        log_time: Log time of each message (s).
        stamp: ``header.stamp`` of each message (s).
        names: ``name`` of the messages (the same in every message).
        position, velocity, effort: (N, len(names)) arrays; NaN where a message left the
            array empty.

    """

    log_time: np.ndarray
    stamp: np.ndarray
    names: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray

    def __len__(self) -> int:
        """Return the number of messages."""
        return len(self.stamp)

    def index(self, name: str) -> int:
        """Return the column of ``name``.

        Raises:
            BagError: ``name`` is not in the messages.

        """
        try:
            return self.names.index(name)
        except ValueError:
            msg = f'no {name!r} in the JointState names {list(self.names)}'
            raise BagError(msg) from None

    def columns(self, names: Sequence[str]) -> list[int]:
        """Return the columns of ``names``, in that order."""
        return [self.index(x) for x in names]

    def value(self, name: str) -> np.ndarray:
        """Return the ``position`` column of ``name`` (the value of a named-vector signal)."""
        return self.position[:, self.index(name)]


@dataclass(frozen=True)
class ArraySeries:
    """A ``std_msgs/Float64MultiArray`` topic: ``data`` as an (N, m) array, log time in s."""

    log_time: np.ndarray
    data: np.ndarray

    def __len__(self) -> int:
        """Return the number of messages."""
        return len(self.log_time)


@dataclass(frozen=True)
class WrenchSeries:
    """A ``geometry_msgs/WrenchStamped`` topic: force, torque (N, 3); times in s."""

    log_time: np.ndarray
    stamp: np.ndarray
    force: np.ndarray
    torque: np.ndarray

    def __len__(self) -> int:
        """Return the number of messages."""
        return len(self.stamp)


def _stamp(header: object) -> float:
    stamp = header.stamp  # type: ignore[attr-defined]
    return stamp.sec + 1e-9 * stamp.nanosec


def _rows(arrays: list[np.ndarray], width: int, topic: str, field: str) -> np.ndarray:
    out = np.full((len(arrays), width), np.nan)
    for i, row in enumerate(arrays):
        if len(row) == width:
            out[i] = row
        elif len(row):
            msg = f'{topic}: message {i} has {len(row)} {field} values for {width} names'
            raise BagError(msg)
    return out


class BagReader(BagFile):
    """Read a rosbag2 bag into numpy time series.

    It should be used as a context manager.

    """

    def __init__(self, path: Path | str) -> None:
        """Initialize reader.

        Args:
            path: Bag directory.

        Raises:
            BagError: No bag at ``path``.

        """
        self.path = Path(path)
        if not (self.path / 'metadata.yaml').is_file():
            msg = f'{self.path} is not a rosbag2 bag (no metadata.yaml)'
            raise BagError(msg)
        self.store = typestore()
        self._reader = Reader(self.path)

    def open(self) -> None:
        """Open the bag."""
        self._reader.open()

    def close(self) -> None:
        """Close the bag."""
        self._reader.close()

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Topics of the bag: name -> type, count, offered QoS."""
        out = {}
        for name, info in self._reader.topics.items():
            qos = [
                qos_to_fields(q)
                for conn in info.connections
                for q in getattr(conn.ext, 'offered_qos_profiles', [])
            ]
            out[name] = TopicInfo(info.msgtype or '', info.msgcount, qos)
        return out

    @property
    def custom_data(self) -> dict[str, str]:
        """The ``custom_data`` of ``metadata.yaml`` (strings as stored)."""
        meta = yaml.safe_load((self.path / 'metadata.yaml').read_text())
        return dict(meta['rosbag2_bagfile_information'].get('custom_data') or {})

    def custom(self, key: str, default: object = None) -> object:
        """Return ``custom_data[key]`` decoded from JSON (the raw string if it is not JSON)."""
        data = self.custom_data
        if key not in data:
            return default
        try:
            return json.loads(data[key])
        except json.JSONDecodeError:
            return data[key]

    def count(self, topic: str) -> int:
        """Return the number of messages on ``topic`` (0 if the bag does not have it)."""
        info = self.topics.get(topic)
        return info.count if info else 0

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, object]]:
        """Yield ``(topic, log_time_ns, message)`` in log-time order.

        Args:
            topics: Only these topics (all if None). A topic the bag does not have yields
                nothing.

        """
        wanted = None if topics is None else set(topics)
        conns = [
            c for c in self._reader.connections if wanted is None or c.topic in wanted
        ]
        if not conns:
            return
        deserialize = self.store.deserialize_cdr
        for conn, timestamp, data in self._reader.messages(connections=conns):
            yield conn.topic, timestamp, deserialize(data, conn.msgtype)

    def series(self, topics: Iterable[str] | None = None) -> dict[str, object]:
        """Gather several topics in one pass over the bag.

        Args:
            topics: Topics to gather (all if None); topics the bag does not have are left out
                of the result.

        Returns:
            topic -> :class:`JointStateSeries`, :class:`ArraySeries`, :class:`WrenchSeries`,
            list of ``(log_time_s, str)`` (String), times array (Clock), or the list of
            ``(log_time_ns, message)`` for other types.

        """
        infos = self.topics
        names = [x for x in (infos if topics is None else topics) if x in infos]
        rows: dict[str, list[tuple[int, object]]] = {x: [] for x in names}
        for topic, timestamp, message in self.messages(names):
            rows[topic].append((timestamp, message))
        out: dict[str, object] = {}
        for topic in names:
            builder = _BUILDERS.get(infos[topic].msgtype)
            out[topic] = builder(topic, rows[topic]) if builder else rows[topic]
        return out

    def _typed(self, topic: str, msgtype: str) -> object:
        info = self.topics.get(topic)
        if info is None:
            msg = f'bag {self.path} has no topic {topic!r}; it has {sorted(self.topics)}'
            raise BagError(msg)
        if info.msgtype != msgtype:
            msg = f'topic {topic!r} is {info.msgtype}, not {msgtype}'
            raise BagError(msg)
        return self.series([topic])[topic]

    def joint_states(self, topic: str) -> JointStateSeries:
        """Gather a ``sensor_msgs/msg/JointState`` topic.

        Raises:
            BagError: Topic missing, of another type, or names changing between messages.

        """
        return self._typed(topic, JOINT_STATE)  # type: ignore[return-value]

    def arrays(self, topic: str) -> ArraySeries:
        """Gather a ``std_msgs/msg/Float64MultiArray`` topic (all messages of equal length).

        Raises:
            BagError: Topic missing, of another type, or messages of different lengths.

        """
        return self._typed(topic, FLOAT64_ARRAY)  # type: ignore[return-value]

    def wrenches(self, topic: str) -> WrenchSeries:
        """Gather a ``geometry_msgs/msg/WrenchStamped`` topic."""
        return self._typed(topic, WRENCH_STAMPED)  # type: ignore[return-value]

    def strings(self, topic: str) -> list[tuple[float, str]]:
        """Return ``(log_time_s, data)`` of a ``std_msgs/msg/String`` topic."""
        return self._typed(topic, STRING)  # type: ignore[return-value]

    def clock(self, topic: str = '/clock') -> np.ndarray:
        """Return the times (s) of a ``rosgraph_msgs/msg/Clock`` topic."""
        return self._typed(topic, CLOCK)  # type: ignore[return-value]


JOINT_STATE = 'sensor_msgs/msg/JointState'
FLOAT64_ARRAY = 'std_msgs/msg/Float64MultiArray'
WRENCH_STAMPED = 'geometry_msgs/msg/WrenchStamped'
STRING = 'std_msgs/msg/String'
CLOCK = 'rosgraph_msgs/msg/Clock'


def _log_time(rows: list[tuple[int, object]]) -> np.ndarray:
    return np.array([t for t, _ in rows], dtype=float) * 1e-9


def _joint_states(topic: str, rows: list[tuple[int, object]]) -> JointStateSeries:
    names: tuple[str, ...] = tuple(rows[0][1].name) if rows else ()  # type: ignore[attr-defined]
    for i, (_, m) in enumerate(rows):
        if tuple(m.name) != names:  # type: ignore[attr-defined]
            msg = f'{topic}: message {i} names {list(m.name)} differ from {list(names)}'  # type: ignore[attr-defined]
            raise BagError(msg)
    width = len(names)
    return JointStateSeries(
        log_time=_log_time(rows),
        stamp=np.array([_stamp(m.header) for _, m in rows]),  # type: ignore[attr-defined]
        names=names,
        position=_rows([m.position for _, m in rows], width, topic, 'position'),  # type: ignore[attr-defined]
        velocity=_rows([m.velocity for _, m in rows], width, topic, 'velocity'),  # type: ignore[attr-defined]
        effort=_rows([m.effort for _, m in rows], width, topic, 'effort'),  # type: ignore[attr-defined]
    )


def _arrays(topic: str, rows: list[tuple[int, object]]) -> ArraySeries:
    width = len(rows[0][1].data) if rows else 0  # type: ignore[attr-defined]
    data = _rows([m.data for _, m in rows], width, topic, 'data')  # type: ignore[attr-defined]
    return ArraySeries(log_time=_log_time(rows), data=data.reshape(len(rows), width))


def _vec(v: object) -> list[float]:
    return [v.x, v.y, v.z]  # type: ignore[attr-defined]


def _wrenches(topic: str, rows: list[tuple[int, object]]) -> WrenchSeries:
    del topic
    return WrenchSeries(
        log_time=_log_time(rows),
        stamp=np.array([_stamp(m.header) for _, m in rows]),  # type: ignore[attr-defined]
        force=np.array([_vec(m.wrench.force) for _, m in rows]).reshape(-1, 3),  # type: ignore[attr-defined]
        torque=np.array([_vec(m.wrench.torque) for _, m in rows]).reshape(-1, 3),  # type: ignore[attr-defined]
    )


def _strings(topic: str, rows: list[tuple[int, object]]) -> list[tuple[float, str]]:
    del topic
    return [(t * 1e-9, m.data) for t, m in rows]  # type: ignore[attr-defined]


def _clock(topic: str, rows: list[tuple[int, object]]) -> np.ndarray:
    del topic
    return np.array([m.clock.sec + 1e-9 * m.clock.nanosec for _, m in rows])  # type: ignore[attr-defined]


_BUILDERS = {
    JOINT_STATE: _joint_states,
    FLOAT64_ARRAY: _arrays,
    WRENCH_STAMPED: _wrenches,
    STRING: _strings,
    CLOCK: _clock,
}
