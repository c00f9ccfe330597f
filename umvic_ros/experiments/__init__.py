"""Experiments: ``umvic_experiment NAME`` runs the sim and controller nodes as processes,
records the bag, writes metrics.json and the figures (config in config/experiments/NAME.yaml);
``harness`` runs the same in one process; ``claims`` and ``robustness`` evaluate the paper's claims."""
