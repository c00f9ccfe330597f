"""Schema of the node-owned parameter sections ``loop`` and ``safety`` (config/umvic.yaml).

Registered with ``umvic_ros.control.config.register_section`` (imported by ``load_config``), so
the one loader validates them and ``parameter_descriptors`` describes them; no rclpy here.
Meaning of each key: see ``umvic_ros.nodes.controller_node`` (Time, Staleness, Safe behaviour).
"""

from __future__ import annotations

from umvic_ros.control.config import Param, register_section
from umvic_ros.nodes.conversions import DEFAULT_CUTOFF_HZ

LOOP_MODES = ("state_triggered", "timer", "timed")  # timed: synonym of timer (config/umvic.yaml)

LOOP = [
    Param("mode", "str", "state_triggered", "state_triggered: one step per received state, time from the "
          "stamps (lockstep, robots streaming < 2 kHz); timer: own thread at rate_hz on absolute deadlines",
          choices=LOOP_MODES, read_only=True),
    Param("rate_hz", "float", 2000.0, "timer mode rate", "Hz", lo=1.0, hi=10000.0, read_only=True),
    Param("sync", "str", "exact", "state_triggered: exact = wait for joint_states, motor_states and wrench "
          "with the same stamp (deterministic lockstep); latest = step on joint_states with the latest others",
          choices=("exact", "latest"), read_only=True),
    Param("require_wrench", "bool", True, "exact sync also waits for the wrench of the same stamp", read_only=True),
    Param("qos", "str", "auto", "topic QoS profile (nodes/topics.py): auto = lockstep for state_triggered, "
          "realtime (best effort streams) for timer", choices=("auto", "lockstep", "realtime"), read_only=True),
    Param("stale_timeout", "float", 0.0, "state older than this is stale (safe behaviour); 0 = stale_periods "
          "x the measured state period, at least stale_min", "s", lo=0.0, hi=10.0),
    Param("stale_periods", "float", 10.0, "automatic stale timeout in state periods", lo=1.5, hi=1000.0),
    Param("stale_min", "float", 0.01, "floor of the automatic stale timeout", "s", lo=0.0, hi=10.0),
    Param("signal_decimation", "int", 0, "publish the ~/ signals every k-th step; 0 = 1 with lockstep QoS, "
          "10 with realtime QoS (timer mode, or qos: realtime)", lo=0, hi=10000),
    Param("raw_inputs", "bool", True, "take joint_states, motor_states and wrench as their CDR bytes, read by "
          "nodes/conversions.RawReader (the same values; half the executor CPU per message of rclpy's message "
          "objects, measured); false: rclpy's messages", read_only=True),
    Param("cpu", "int", -1, "CPU affinity of the thread that computes the steps (timer: the loop "
          "thread; state_triggered: the executor thread) (-1: none)", lo=-1, hi=1023, read_only=True),
    Param("fifo_priority", "int", 0, "SCHED_FIFO priority of that thread (0: do not try)", lo=0, hi=99,
          read_only=True),
    Param("spring_filter_hz", "float", DEFAULT_CUTOFF_HZ, "cutoff of the deflection-rate filter for "
          "motor_state_source: spring_torque (nodes/conversions.py)", "Hz", lo=1.0, hi=1000.0, read_only=True),
    Param("diagnostics_rate", "float", 2.0, "/diagnostics publication rate", "Hz", lo=0.1, hi=50.0,
          read_only=True),
]

SAFETY = [
    Param("torque_limit", "per_joint", [], "command limit per joint; empty = the actuator limits "
          "(never above them)", "Nm", lo=0.0, hi=1e4, allow_empty=True),
    Param("torque_rate_max", "float", 50000.0, "maximum change of the command per second, per joint (the "
          "UMVIC PSS term alone may step by 2 p_d per sample: 40000 Nm/s at 2 kHz with p_d = 10 Nm)", "Nm/s",
          lo=1.0, hi=1e7),
    Param("hold_time", "float", 0.2, "on stale or invalid state: command g(q_last) for at most this long, "
          "then terminal_action", "s", lo=0.0, hi=60.0),
    Param("terminal_action", "str", "zero", "after hold_time: zero = publish zero torque; stop = publish "
          "nothing (downstream has its own timeout, e.g. Baxter's 0.2 s)", choices=("zero", "stop")),
    Param("recovery_samples", "int", 20, "consecutive valid samples before the law restarts from the "
          "measured pose (gains ramping in)", lo=1, hi=100000),
    Param("position_margin", "float", 0.05, "measured q may exceed the URDF limits by this much", "rad",
          lo=0.0, hi=1.0),
    Param("velocity_factor", "float", 1.5, "measured |q'| may reach this times the URDF velocity limit",
          lo=1.0, hi=100.0),
    Param("deflection_factor", "float", 1.5, "|th - q| may reach this times tau_max / K", lo=1.0, hi=100.0),
    Param("wrench_max", "float", 500.0, "wrench samples with a larger force norm are rejected", "N",
          lo=1.0, hi=1e5),
]


def _check_limits(cfg) -> list[str]:
    lim = cfg.section("safety").torque_limit
    if lim is None:
        return []
    tau_max = cfg.model.sea.tau_max
    over = [f"{j} {lim[i]:g} > {tau_max[i]:g}" for i, j in enumerate(cfg.joint_names) if lim[i] > tau_max[i]]
    if over:
        raise ValueError(f"torque_limit above the actuator limits: {', '.join(over)}")
    return []


register_section("loop", LOOP, owner="nodes/params.py", description="control loop, timing and QoS")
register_section("safety", SAFETY, check=_check_limits, owner="nodes/params.py",
                 description="input guards and the safe behaviour on stale or invalid state (issue 7)")
