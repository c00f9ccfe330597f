"""A recorded umvic_ros run: the standard topics of a bag, by their topic specs.

The recorder (``umvic_ros.nodes.recorder``) records the topics of
:mod:`umvic_ros.nodes.topics` under their resolved names and stores what the run was in the
bag's ``custom_data`` (experiment, world, world_hash, controller, mode, joints, tau_max,
controller_node, ...; JSON values). :class:`Run` reads them back in one pass so that metrics
and plots address signals by spec (``topics.SIG_Q_D``) instead of by name.

"""

from __future__ import annotations

from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from umvic_ros.nodes import topics as T

from .reader import BagReader

if TYPE_CHECKING:
    from collections.abc import Sequence

    from umvic_ros.nodes.topics import TopicSpec

    from .reader import ArraySeries, JointStateSeries, WrenchSeries


class Run:
    """The bag of one run, read once.

    Attributes:
        path: Bag directory.
        meta: ``custom_data``, JSON-decoded.
        counts: Messages recorded per resolved topic name.
        qos: Offered QoS (plain values) per resolved topic name.

    """

    def __init__(self, path: Path | str, specs: Sequence[TopicSpec] = T.ALL_TOPICS) -> None:
        """Read the bag at ``path``.

        Args:
            path: Bag directory.
            specs: Topics to load (default: all the package's topics).

        """
        self.path = Path(path)
        with BagReader(self.path) as bag:
            self.meta = {k: bag.custom(k) for k in bag.custom_data}
            infos = bag.topics
            self.counts = {k: v.count for k, v in infos.items()}
            self.qos = {k: v.qos for k, v in infos.items()}
            self.node = str(self.meta.get('controller_node') or 'umvic_controller')
            self._names = {spec.name: spec.resolved(self.node) for spec in specs}
            self._series = bag.series(self._names.values())

    def topic(self, spec: TopicSpec) -> str:
        """Return the recorded (resolved) name of ``spec``."""
        return spec.resolved(self.node)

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
