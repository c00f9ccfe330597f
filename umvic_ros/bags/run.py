"""A recorded umvic_ros run: the standard topics of a bag, by their topic specs.

The recorder (``umvic_ros.nodes.recorder``) records the topics of
:mod:`umvic_ros.runtime.topics` under their resolved names and stores what the run was in the
bag's ``custom_data`` (experiment, world, world_hash, controller, mode, joints, tau_max,
controller_node, ...; JSON values). :class:`Run` reads them back in one pass so that metrics
and plots address signals by spec (``topics.SIG_Q_D``) instead of by name.

A bag recorded otherwise (``ros2 bag record`` on a robot: other topic names, no custom_data)
is read with a topic map (``topics``: spec key -> recorded name, keys as :func:`spec_key`
gives them, e.g. ``{"joint_states": "/robot/joint_states"}``); ``rebase`` puts the times of a
wall-clock-stamped bag on an axis from its first state (sim-time bags are left as they are).

"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields, replace
from functools import cached_property
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING

import numpy as np

from umvic_ros.runtime import topics as T

from .reader import BagReader

if TYPE_CHECKING:
    from collections.abc import Sequence

    from umvic_ros.runtime.topics import TopicSpec

    from .reader import ArraySeries, JointStateSeries, WrenchSeries


#: stamps above this (s) are wall-clock time (a robot's), below it sim time (from 0)
WALL_CLOCK_S = 1e8


def spec_key(spec: TopicSpec) -> str:
    """The key of ``spec`` in a topic map: its name without ``~/`` or a leading ``/``
    (``joint_states``, ``q_d``, ``clock``, ``sim/truth``)."""
    return spec.name[2:] if spec.private else spec.name.lstrip('/')


def parse_topic_map(items: Sequence[str], specs: Sequence[TopicSpec] = T.ALL_TOPICS) -> dict[str, str]:
    """``["joint_states=/robot/joint_states", ...]`` -> ``{spec key: recorded name}``.

    Raises:
        ValueError: an item without ``=``, a key that is no topic's (the message lists the
            keys), or a recorded name that is not absolute.

    """
    keys = [spec_key(s) for s in specs]
    out = {}
    for item in items:
        key, sep, name = item.partition('=')
        key = key.strip()
        key = key[2:] if key.startswith('~/') else key.lstrip('/')
        if not sep or not name.strip():
            msg = f'topic map {item!r}: expected KEY=/recorded/name'
            raise ValueError(msg)
        if key not in keys:
            msg = f'topic map {item!r}: unknown key {key!r}; keys: {", ".join(keys)}'
            raise ValueError(msg)
        if not name.strip().startswith('/'):
            msg = f'topic map {item!r}: the recorded name must be absolute (start with /)'
            raise ValueError(msg)
        out[key] = name.strip()
    return out


class Run:
    """The bag of one run, read once.

    Attributes:
        path: Bag directory.
        meta: ``custom_data``, JSON-decoded.
        counts: Messages recorded per resolved topic name.
        qos: Offered QoS (plain values) per resolved topic name.
        t0: What ``rebase`` subtracted from every time (s; 0 for a sim-time bag).

    """

    #: defaults for subclasses that fill the series themselves (the harness's MemoryRun)
    _map: Mapping[str, str] = MappingProxyType({})
    t0 = 0.0

    def __init__(self, path: Path | str, specs: Sequence[TopicSpec] = T.ALL_TOPICS,
                 topics: Mapping[str, str] | None = None, rebase: bool = False) -> None:
        """Read the bag at ``path``.

        Args:
            path: Bag directory.
            specs: Topics to load (default: all the package's topics).
            topics: Topic map, spec key (:func:`spec_key`) -> recorded name, for the topics
                recorded under other names.
            rebase: When the state stamps are wall-clock times (above ``WALL_CLOCK_S``),
                subtract the first ``joint_states`` stamp from every stamp and log time.

        Raises:
            BagError: no bag at ``path``.
            ValueError: a key of ``topics`` is no topic's.

        """
        self.path = Path(path)
        self._map = dict(topics or {})
        unknown = set(self._map) - {spec_key(s) for s in T.ALL_TOPICS}
        if unknown:
            msg = f'topic map: unknown keys {sorted(unknown)}'
            raise ValueError(msg)
        with BagReader(self.path) as bag:
            self.meta = {k: bag.custom(k) for k in bag.custom_data}
            infos = bag.topics
            self.counts = {k: v.count for k, v in infos.items()}
            self.qos = {k: v.qos for k, v in infos.items()}
            self.node = str(self.meta.get('controller_node') or 'umvic_controller')
            self._names = {spec.name: self.topic(spec) for spec in specs}
            self._series = bag.series(self._names.values())
        self.t0 = 0.0
        js = self._series.get(self.topic(T.JOINT_STATES))
        if rebase and js is not None and len(js) and float(js.stamp[0]) > WALL_CLOCK_S:  # type: ignore[attr-defined]
            self.t0 = float(js.stamp[0])  # type: ignore[attr-defined]
            self._series = {k: _shifted(v, self.t0) for k, v in self._series.items()}

    def topic(self, spec: TopicSpec) -> str:
        """Return the recorded name of ``spec`` (the topic map's, else the resolved name)."""
        return self._map.get(spec_key(spec)) or spec.resolved(self.node)

    def get(self, spec: TopicSpec) -> object | None:
        """Return the series of ``spec``, None if the bag does not have it or it is empty."""
        series = self._series.get(self.topic(spec))
        if series is None or len(series) == 0:  # type: ignore[arg-type]
            return None
        return series

    def messages(self, spec: TopicSpec) -> list[tuple[int, object]]:
        """Return ``(log_time_ns, message)`` of a topic of a type without a series builder
        (e.g. ``/diagnostics``); empty if the bag does not have it."""
        rows = self._series.get(self.topic(spec))
        return rows if isinstance(rows, list) else []

    def joint_states(self, spec: TopicSpec) -> JointStateSeries | None:
        """Return a JointState series (see :meth:`get`)."""
        return self.get(spec)  # type: ignore[return-value]

    def arrays(self, spec: TopicSpec) -> ArraySeries | None:
        """Return a Float64MultiArray series (see :meth:`get`)."""
        return self.get(spec)  # type: ignore[return-value]

    def wrenches(self, spec: TopicSpec = T.WRENCH) -> WrenchSeries | None:
        """Return the wrench series (see :meth:`get`)."""
        return self.get(spec)  # type: ignore[return-value]

    @cached_property
    def joints(self) -> tuple[str, ...]:
        """Joint order of the controller's ``joints`` parameter (the torque_command order)."""
        if self.meta.get('joints'):
            return tuple(self.meta['joints'])  # type: ignore[arg-type]
        for spec in (T.TORQUE_COMMAND_STAMPED, T.SIG_Q_D, T.JOINT_STATES):
            series = self.joint_states(spec)
            if series is not None:
                return series.names
        return ()

    @cached_property
    def tau_max(self) -> np.ndarray:
        """Motor torque limits (Nm) in :attr:`joints` order (bag metadata, else sea_arm.yaml)."""
        if self.meta.get('tau_max') is not None:
            return np.asarray(self.meta['tau_max'], dtype=float)
        from umvic_ros.model.sea import SeaParameters

        return SeaParameters.from_yaml(joint_names=self.joints).tau_max.copy()


def _shifted(series: object, t0: float) -> object:
    """``series`` with ``t0`` (s) subtracted from its stamps and log times (series types of
    the reader; other rows unchanged)."""
    if isinstance(series, np.ndarray):  # a Clock topic: times
        return series - t0
    names = {f.name for f in fields(series)} if hasattr(series, '__dataclass_fields__') else set()
    if not names:
        return series
    return replace(series, **{k: getattr(series, k) - t0 for k in ('stamp', 'log_time') if k in names})


#: stamps closer than this (s) are the same control step
STAMP_TOL = 1e-7


def match_stamps(a: np.ndarray, b: np.ndarray, tol: float = STAMP_TOL) -> tuple[np.ndarray, np.ndarray]:
    """Return index arrays (ia, ib) of the samples of ``a`` and ``b`` with equal stamps.

    Args:
        a, b: Stamps (s), any order; repeated stamps in ``b`` match their first occurrence.
        tol: Matching tolerance (s).

    """
    if len(a) == 0 or len(b) == 0:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    order = np.argsort(b, kind='stable')
    sb = b[order]
    pos = np.clip(np.searchsorted(sb, a - tol), 0, len(sb) - 1)
    ok = np.abs(sb[pos] - a) <= tol
    return np.nonzero(ok)[0], order[pos[ok]]


def law_torque(run: "Run") -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None, str]:
    """Return the law's torque before any clamp, the clamp flags and their stamps.

    From ``~/tau`` (effort = the law's output, velocity = 1 where the clamp acted), arrays
    (steps x joints) in ``run.joints`` order. Without that topic: the ``torque_command_stamped``
    efforts (after the clamp; flags None) and a source naming the substitute.

    Returns:
        (tau, clamped, stamps, source)

    """
    spec = getattr(T, 'SIG_TAU', None)
    series = run.joint_states(spec) if spec is not None else None
    if series is not None:
        cols = series.columns(run.joints)
        return series.effort[:, cols], series.velocity[:, cols] > 0.5, series.stamp, run.topic(spec)
    stamped = run.joint_states(T.TORQUE_COMMAND_STAMPED)
    if stamped is not None:
        src = run.topic(T.TORQUE_COMMAND_STAMPED) + ' (after clamp)'
        return stamped.effort[:, stamped.columns(run.joints)], None, stamped.stamp, src
    return None, None, None, 'none'
