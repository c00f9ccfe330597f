"""Experiments: ``umvic_experiment NAME`` runs the sim and controller nodes as processes,
records the bag, writes metrics.json and the figures (config in config/experiments/NAME.yaml)."""

# the experiment-specific metric sets register themselves (experiments.metrics.register_metrics)
from umvic_ros.experiments import claims as _claims  # noqa: E402,F401
