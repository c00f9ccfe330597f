"""Control: the UMVIC law, comparison controllers, trajectories, contact trigger, gains.

Pure numpy (plus the model module); no rclpy, no mujoco.
"""

from umvic_ros.control.interface import (
    ControlOutput,
    Controller,
    MeasuredState,
    Reference,
    controller_names,
    make_controller,
)

__all__ = ["ControlOutput", "Controller", "MeasuredState", "Reference", "controller_names", "make_controller"]
