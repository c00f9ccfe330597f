"""The controllers by name: an explicit table, no registration at import time.

    ctrl = make_controller("umvic", model, cfg)     # cfg: umvic_ros.params.Config (or any object with
                                                    # the sections the controller reads)
"""

from __future__ import annotations

from umvic_ros.control.esp import EspController
from umvic_ros.control.interface import Controller
from umvic_ros.control.umvic.law import MotorPD, Umvic, UmvicFullModel

#: name -> controller class (the values of the ``controller`` parameter)
CONTROLLERS: dict[str, type[Controller]] = {
    "umvic": Umvic,
    "umvic_full_model": UmvicFullModel,
    "motor_pd": MotorPD,
    "esp": EspController,
}


def controller_names() -> list[str]:
    """The known controller names, sorted."""
    return sorted(CONTROLLERS)


def make_controller(name: str, model, cfg) -> Controller:
    """Construct controller ``name`` (a key of ``CONTROLLERS``) from the model (``ArmModel``) and
    a loaded parameter set (``cls.from_config``).

    Raises:
        ValueError: unknown name; or what the controller's ``from_config`` raises for the
            parameters (e.g. ``ConversionError``, ``GainError``, both ValueErrors).
    """
    try:
        cls = CONTROLLERS[name]
    except KeyError:
        raise ValueError(f"unknown controller {name!r}; known: {controller_names()}") from None
    return cls.from_config(model, cfg)
