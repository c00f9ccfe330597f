"""Imports every controller implementation so that each registers itself by name."""

import importlib

_MODULES = (
    "umvic_ros.control.umvic",  # umvic, umvic_full_model, motor_pd
    "umvic_ros.control.esp",  # esp
)

for _m in _MODULES:
    try:
        importlib.import_module(_m)
    except ModuleNotFoundError as e:  # a module not written yet (development only)
        if e.name != _m:
            raise
