"""Experiments: ``umvic_experiment NAME`` runs the sim and controller nodes as processes,
records the bag, writes metrics.json and the figures (config in config/experiments/NAME.yaml)."""
