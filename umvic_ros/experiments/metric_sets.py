"""The extra metric sets an experiment file can ask for (``metrics: [name]``), by name."""

from __future__ import annotations

from typing import Callable

from umvic_ros.experiments.claims import task_metrics

#: name -> fn(run, experiment) -> metrics keys
EXTRA_METRICS: dict[str, Callable[..., dict]] = {"task": task_metrics}


def extra_metrics(name: str, run, experiment: object) -> dict:
    """Compute the extra metric set ``name`` of a run.

    Raises:
        ValueError: unknown name.
    """
    try:
        fn = EXTRA_METRICS[name]
    except KeyError:
        raise ValueError(f"unknown metric set {name!r}; known: {sorted(EXTRA_METRICS)}") from None
    return fn(run, experiment)
