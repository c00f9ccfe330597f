"""The parameters of the ``sea_arm_sim`` node, declared once: name, ROS type, default,
description (the node declares them from this table, ``sea_arm_sim --help`` prints it).

What they do in detail: the docstring of ``umvic_ros/nodes/sim_node.py`` (modes, lockstep start,
resends, fault injection, the realtime loop's set-up and telemetry).
"""

from __future__ import annotations

from umvic_ros.params.schema import ParamDescriptor


def P(name: str, ros_type: str, default, description: str, unit: str = "", choices: tuple | None = None):
    """One read-only parameter; the unit is appended to the description as the schema's are."""
    return ParamDescriptor(name, ros_type, default, description + (f" [{unit}]" if unit else ""), choices=choices,
                           unit=unit)


SIM_PARAMETERS: tuple[P, ...] = (
    P("world", "string", "free", "world file config/worlds/NAME.yaml (free, phri, bar, bar_button) or a YAML path"),
    P("seed", "integer", 0, "seed of the sensor noise (and of random faults)"),
    P("control_dt", "double", 5e-4, "control period; the physics steps at control_dt / 2", unit="s"),
    P("mode", "string", "lockstep", "lockstep (reliable; one step per stamped command) | realtime (best effort, "
      "steps at rate_hz on wall-clock deadlines)", choices=("lockstep", "realtime")),
    P("rate_hz", "double", 2000.0, "realtime step rate", unit="Hz"),
    P("duration", "double", 0.0, "end the node after this much sim time (0: run until stopped)", unit="s"),
    P("q0", "double_array", None, "initial link pose in the model's joint order (none: the world's start pose)",
      unit="rad"),
    P("world_overrides", "string", "", "YAML text merged over the world file (the same keys only)"),
    P("truth_decimation", "integer", 1, "publish sim/truth every k-th step (0: never)"),
    P("joints", "string_array", None, "order of torque_command (Float64MultiArray) entries (none: the model's order)"),
    P("faults", "string", "", "fault injection, YAML text (format: umvic_ros/sim/faults.py)"),
    P("faults_file", "string", "", "fault injection from a YAML file (not with faults)"),
    P("wall_duration", "double", 0.0, "stop stepping after this much wall time but stay up (soak runs; 0: off)",
      unit="s"),
    P("min_subscribers", "integer", 1, "lockstep: publish the first state once each state topic has this many "
      "subscriptions (2 with a recorder beside the controller)"),
    P("start_topics", "string_array", ["joint_states", "motor_states", "wrench"], "lockstep: the state topics "
      "min_subscribers counts (a controller that reads joint_states alone: [joint_states])"),
    P("pace_topic", "string", "", "lockstep: a rosgraph_msgs/Clock topic with how far a recorder has taken the "
      "streams (the recorder's ~/progress); the next state waits while it is more than pace_lead ahead (\"\": off)"),
    P("pace_lead", "double", 0.2, "lockstep: how far the published state may run ahead of pace_topic", unit="s"),
    P("resend_after", "double", 1.0, "lockstep: publish a state again when its command is this late (wall time; "
      "0: never)", unit="s"),
    P("cpu", "integer", -1, "realtime: CPU affinity of the loop (executor) thread (-1: none)"),
    P("fifo_priority", "integer", 0, "realtime: SCHED_FIFO priority of that thread (0: do not try)"),
    P("spin_us", "double", 0.0, "realtime: end the wait this long before each deadline and busy-wait the rest",
      unit="us"),
    P("clock_decimation", "integer", 1, "publish /clock every k-th step"),
    P("command_source", "string", "any", "realtime: any (both command topics) | stamped (torque_command_stamped "
      "only) | array (torque_command only)", choices=("any", "stamped", "array")),
    P("telemetry_file", "string", "", "realtime: write the loop's per-step telemetry to this .npz at exit "
      "(umvic_bench loop)"),
)

__all__ = ["SIM_PARAMETERS"]
