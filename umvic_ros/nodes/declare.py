"""ROS parameters from the schema: descriptors, values to and from rclpy.

The controller node declares every key of ``umvic_ros/params/schema.yaml`` with a descriptor
(description with unit and range, numeric ranges, read-only for the keys the schema marks
``read_only``) and its value from the parameter file, else the schema's default.
"""

from __future__ import annotations

import math
import sys
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.parameter import Parameter

from umvic_ros.params.schema import ParamDescriptor

_TYPES = {"double": Parameter.Type.DOUBLE, "integer": Parameter.Type.INTEGER, "bool": Parameter.Type.BOOL,
          "string": Parameter.Type.STRING, "double_array": Parameter.Type.DOUBLE_ARRAY,
          "string_array": Parameter.Type.STRING_ARRAY}


def from_ros_value(v: Any):
    """An rclpy parameter value -> plain Python: arrays (numpy, array.array, tuples) become
    lists, everything else is returned as is."""
    if hasattr(v, "tolist"):
        v = v.tolist()
    if isinstance(v, (tuple, list)):
        return list(v)
    return v


def ros_parameter(d: ParamDescriptor, value: Any):
    """The arguments of ``Node.declare_parameter(name, ...)`` for one schema key.

    Args:
        d: the schema entry (type, unit, range, choices, read_only).
        value: the value from the parameter file, else the schema default.

    Returns:
        ``(value, ParameterDescriptor)``: the value coerced to the ROS type (int -> float for
        ``double``, elements to float / str for the arrays, an integral float -> int for
        ``integer``), or ``(Parameter.Type, descriptor)`` when there is no value (None or an
        empty list): declared by its type. The descriptor carries the description, read_only,
        ``floating_point_range`` / ``integer_range`` from ``lo`` / ``hi`` (an open end is the
        type's extreme; no range when the value is a non-finite double, e.g. an inf default),
        and in ``additional_constraints`` the choices and, for arrays, the per-element range.
    """
    value = from_ros_value(value)
    desc = ParameterDescriptor(description=d.description, read_only=d.read_only)
    big = sys.float_info.max
    if d.choices:
        desc.additional_constraints = f"one of {list(d.choices)}"
    finite = not (isinstance(value, float) and not math.isfinite(value))  # e.g. an inf default
    if d.ros_type == "double" and finite and (d.lo is not None or d.hi is not None):
        desc.floating_point_range = [FloatingPointRange(
            from_value=float(d.lo) if d.lo is not None else -big, to_value=float(d.hi) if d.hi is not None else big,
            step=0.0)]
    elif d.ros_type == "integer" and (d.lo is not None or d.hi is not None):
        desc.integer_range = [IntegerRange(from_value=int(d.lo) if d.lo is not None else -(2 ** 62),
                                           to_value=int(d.hi) if d.hi is not None else 2 ** 62, step=1)]
    elif d.ros_type.endswith("_array") and (d.lo is not None or d.hi is not None):
        desc.additional_constraints = (desc.additional_constraints + " " if desc.additional_constraints else "") + \
            f"each element in {d.range_text}"
    if value is None or (isinstance(value, list) and not value):
        return _TYPES[d.ros_type], desc
    if d.ros_type == "double" and isinstance(value, (int, float)) and not isinstance(value, bool):
        value = float(value)
    elif d.ros_type == "double_array":
        value = [float(x) for x in value]
    elif d.ros_type == "integer" and isinstance(value, float) and value.is_integer():
        value = int(value)
    elif d.ros_type == "string_array":
        value = [str(x) for x in value]
    return value, desc
