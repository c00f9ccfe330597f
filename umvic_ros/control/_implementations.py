"""Imports every controller implementation so that each registers itself by name."""

from umvic_ros.control import esp, umvic  # noqa: F401  (umvic, umvic_full_model, motor_pd; esp)
