"""The topics of the umvic_ros nodes: names, message types and QoS, in one place.

Everyone who publishes, subscribes or records imports these; nobody restates a name. The module
needs neither rclpy nor any message package: names, type names and QoS are plain data, so a
rosbags-based recorder and the in-process harness use them too (``nodes/msgs.py``,
``qos_profile``, turns them into rclpy QoS profiles).

Names are relative (remappable with ``--ros-args -r joint_states:=/robot/joint_states``);
``~/`` names are private to the controller node: with the default node name
``umvic_controller`` in the root namespace they resolve to ``/umvic_controller/<name>``.

Modes (the ``mode`` argument, the sim node's ``mode`` parameter and the controller's
``loop.mode`` family):

* ``lockstep``: every topic RELIABLE, KEEP_LAST with depth ``LOCKSTEP_DEPTH``. In lockstep at
  most one state and one command are in flight, so the control path never drops one; the
  recorder, which is not in the loop, reads with a far deeper queue (nodes/recorder.py), so a
  recorder far behind loses nothing either.
* ``realtime``: the 2 kHz streams (states, wrench, commands, signals) BEST_EFFORT with a short
  queue (a late sample is worth less than the next one: the control path's own subscriptions
  keep only the newest, ``CONTROL_DEPTH``); low-rate topics stay RELIABLE.
* ``ros2_control`` (the controller's ``loop.qos`` only, no simulator mode): as ``realtime``,
  except the command topics (``TopicSpec.command``), RELIABLE KEEP_LAST 1 VOLATILE: what an
  effort forward-command controller (ros2_controllers' ``~/commands``, SystemDefaultsQoS, which
  is RELIABLE on Cyclone DDS) and a ros1_bridge accept. The state subscriptions stay
  BEST_EFFORT, which matches any publisher (joint_state_broadcaster's reliable transient-local
  one included).

Signal messages (``~/...``, published by the controller once per control step, stamped with
the stamp of the state the step used) use standard messages only:

* ``~/q_d``, ``~/theta_d`` (sensor_msgs/JointState, names = the ``joints`` parameter):
  position, velocity, effort = the signal and its first two time derivatives
  (q_d, q_d', q_d''; th_d, th_d', th_d'' of eqs. 9, 32, 33).
* ``~/tau_pss`` (JointState): effort = tau_PSS (eq. 16), position = the per-joint bound p_d,
  velocity = th_e' (the PSS divisor).
* ``~/tau`` (JointState): effort = the law's output before any clamp, position = the command
  after torque_scale, the torque limit and the rate limit, velocity = 1.0 where clamped.
* The "named vector" convention for everything that is not one value per joint: a
  sensor_msgs/JointState whose ``name[i]`` labels ``position[i]``; ``velocity`` and ``effort``
  carry what the topic's table below says (zeros when unused, never empty: see SERIALIZATION).
  ``~/gains``: names ``<joint>/<gain>`` for gain in K_PM, K_DM, K_PJ, K_DJ; position = the gain
  in use, velocity = its rate of change (the K' of eq. 38), effort = its target.
  ``~/energy``, ``~/contact``, ``~/timing``: names listed in ``ENERGY_NAMES``,
  ``CONTACT_NAMES``, ``TIMING_NAMES``; position = value; velocity, effort = 0.

SERIALIZATION: rclpy's serialize_message of a message with an EMPTY float64 sequence carries
trailing padding that the rosbags reader rejects, so publishers here always fill every float
array (position, velocity, effort of a JointState, data of a Float64MultiArray).
"""

from __future__ import annotations

from dataclasses import dataclass

from umvic_ros.control.gains.gainset import GAIN_NAMES  # noqa: F401  (the ~/gains layout: T.GAIN_NAMES)

LOCKSTEP = "lockstep"
REALTIME = "realtime"
ROS2_CONTROL = "ros2_control"
#: the simulator's modes (and the recorder's)
MODES = (LOCKSTEP, REALTIME)
#: the QoS profiles of ``qos_fields`` (the controller's ``loop.qos`` besides ``auto``)
QOS_MODES = MODES + (ROS2_CONTROL,)

#: lockstep: the recorder's progress (rosgraph_msgs/Clock: the oldest of the latest stamps it has
#: taken on each stamped stream), which the simulator paces on (its ``pace_topic``)
RECORDER_PROGRESS = "/umvic_recorder/progress"
#: queue depth of every topic in lockstep (far more than can be in flight)
LOCKSTEP_DEPTH = 1000
#: queue depth of the best-effort streams in realtime
REALTIME_DEPTH = 10
#: queue depth of the control path's own subscriptions in realtime (the controller's state
#: inputs, the simulator's commands): a sample not yet taken is replaced by the next one, so a
#: late consumer catches up at once instead of working through a backlog (a recorder keeps
#: ``REALTIME_DEPTH``)
CONTROL_DEPTH = 1


@dataclass(frozen=True)
class TopicSpec:
    """One topic. ``type_name`` is the ROS interface name ("pkg/msg/Type", as rosbags wants).

    ``stream``: a per-step (2 kHz) stream, best effort in realtime. ``latched``: transient-local
    durability (late joiners get the last ``depth`` samples), used for events. ``command``: a
    torque command topic (reliable, depth 1 in ``ros2_control``).
    """

    name: str
    type_name: str
    publisher: str
    stream: bool = True
    latched: bool = False
    depth: int = REALTIME_DEPTH
    doc: str = ""
    command: bool = False

    @property
    def private(self) -> bool:
        """Whether the name is private to the controller node (``~/...``)."""
        return self.name.startswith("~/")

    def resolved(self, controller_node: str = "umvic_controller", namespace: str = "/") -> str:
        """Absolute name, for recorders: ``~/x`` -> ``/<ns>/<controller_node>/x``."""
        ns = namespace.rstrip("/")
        if self.name.startswith("/"):
            return self.name
        if self.private:
            return f"{ns}/{controller_node}/{self.name[2:]}"
        return f"{ns}/{self.name}"


JOINT_STATE = "sensor_msgs/msg/JointState"
FLOAT64_ARRAY = "std_msgs/msg/Float64MultiArray"

# ------------------------------------------------------------------ sim -> controller
JOINT_STATES = TopicSpec("joint_states", JOINT_STATE, "sim",
                         doc="link q (position), q' (velocity); effort = spring torque K (th - q)")
MOTOR_STATES = TopicSpec("motor_states", JOINT_STATE, "sim",
                         doc="motor th (position), th' (velocity); effort = applied motor torque")
WRENCH = TopicSpec("wrench", "geometry_msgs/msg/WrenchStamped", "sim",
                   doc="sensed hand wrench (force N, torque Nm) in base axes, frame_id 'base'")
CLOCK = TopicSpec("/clock", "rosgraph_msgs/msg/Clock", "sim", doc="sim time")
SIM_EVENTS = TopicSpec("sim/events", "std_msgs/msg/String", "sim", stream=False, latched=True, depth=100,
                       doc="JSON of SeaArmSim.events() whenever it changes")
SIM_TRUTH = TopicSpec("sim/truth", FLOAT64_ARRAY, "sim",
                      doc="evaluation signals; layout in umvic_ros.sim.truth (TRUTH_LAYOUT)")

# ----------------------------------------------------------- anyone -> controller
REFERENCE = TopicSpec("reference", "trajectory_msgs/msg/JointTrajectory", "user", stream=False, depth=10,
                      doc="optional reference trajectory, replaces the parameter trajectory")

# ------------------------------------------------------------------ controller -> robot
TORQUE_COMMAND = TopicSpec("torque_command", FLOAT64_ARRAY, "controller",
                           doc="motor torques (Nm) in the order of the `joints` parameter", command=True)
TORQUE_COMMAND_STAMPED = TopicSpec("torque_command_stamped", JOINT_STATE, "controller",
                                   doc="effort = the same torques; header.stamp = stamp of the state used; "
                                       "position = q, velocity = q' of that state", command=True)

# ------------------------------------------------------------------ controller signals
SIG_Q_D = TopicSpec("~/q_d", JOINT_STATE, "controller", doc="q_d, q_d', q_d''")
SIG_THETA_D = TopicSpec("~/theta_d", JOINT_STATE, "controller", doc="th_d, th_d', th_d''")
SIG_TAU_PSS = TopicSpec("~/tau_pss", JOINT_STATE, "controller", doc="effort tau_PSS, position p_d, velocity th_e'")
SIG_GAINS = TopicSpec("~/gains", JOINT_STATE, "controller", doc="<joint>/<gain>: position value, velocity rate, effort target")
SIG_ENERGY = TopicSpec("~/energy", JOINT_STATE, "controller", doc="named vector ENERGY_NAMES")
SIG_CONTACT = TopicSpec("~/contact", JOINT_STATE, "controller", doc="named vector CONTACT_NAMES")
SIG_TIMING = TopicSpec("~/timing", JOINT_STATE, "controller", doc="named vector TIMING_NAMES")
SIG_TAU = TopicSpec("~/tau", JOINT_STATE, "controller",
                    doc="effort = the law's torque BEFORE scale/clamp/rate limit; position = the command "
                        "after them (what torque_command carries, also in shadow mode); velocity = 1.0 "
                        "where the clamp to the torque limit acted, else 0.0")

DIAGNOSTICS = TopicSpec("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "controller, sim", stream=False,
                        depth=10, doc="a few Hz; counts of rejected inputs, trigger window, loop stats")

#: ~/energy (the law's record keys of the same names; 0 where a law has none, gamma 1):
#: tank_on (1: the law runs the energy tank, control/umvic/tank.py; 0: motor_pd, esp, the legacy
#: store); V (eq. 13, J), V_pot (its stiffness part 0.5 th_E^T K_PM th_E + 0.5 q_ES^T K_PJ q_ES: what
#: a gain decrease can release, J), E_psi (the tank, J), V_plus_E_psi (the ledger without the port
#: work, J); powers of the step (W): p_ss (17), p_sse (38), p_sl (what tau_PSS delivers), p_tank
#: (the shaping power into the tank over the last interval), psi_c (sigma Psi_c, the dissipation
#: credit); gamma (the floor's link-term scale, 1 = unchanged); pss_delivered_frac (int |p_sl| /
#: int |p_sse| since reset); cumulative since reset (J): E_in_diss (dissipation credit),
#: E_in_shaping, E_out_shaping (shaping energy into / out of the tank), E_released (abrupt gain
#: decreases), E_spilled (above E_psi_max), E_deficit (legacy store only); E_psi_min (J); counts:
#: floor_steps (the floor changed the law), floor_unmet_steps (it did not suffice),
#: store_empty_steps (steps that ended with E_psi < 0; legacy: at 0)
ENERGY_NAMES = ("tank_on", "V", "V_pot", "E_psi", "V_plus_E_psi", "p_ss", "p_sse", "p_sl", "p_tank", "psi_c",
                "gamma", "pss_delivered_frac", "E_in_diss", "E_in_shaping", "E_out_shaping", "E_released",
                "E_spilled", "E_deficit", "E_psi_min", "floor_steps", "floor_unmet_steps", "store_empty_steps")
#: the value of an ~/energy entry the law's record does not have
ENERGY_ABSENT = {"gamma": 1.0}
#: ~/contact: active (0/1), force_norm = |mean force over the window| (N), force_threshold (N),
#: restore_threshold (N), window_samples, window_s (at the measured wrench rate), events (count)
CONTACT_NAMES = ("active", "force_norm", "force_threshold", "restore_threshold", "window_samples",
                 "window_s", "events")
#: ~/timing (s unless stated): period = time since the previous step (wall), compute = time the
#: step took, state_age = wall now - receive time of the state used, stamp_age = ROS now - state
#: stamp, missed = missed deadlines so far (count), steps (count), mode_code (0 normal, 1 hold,
#: 2 terminal, 3 shadow, 4 held by service)
TIMING_NAMES = ("period", "compute", "state_age", "stamp_age", "missed", "steps", "mode_code")

SIM_TOPICS = (JOINT_STATES, MOTOR_STATES, WRENCH, CLOCK, SIM_EVENTS, SIM_TRUTH)
CONTROLLER_OUTPUTS = (TORQUE_COMMAND, TORQUE_COMMAND_STAMPED)
CONTROLLER_SIGNALS = (SIG_Q_D, SIG_THETA_D, SIG_TAU_PSS, SIG_GAINS, SIG_ENERGY, SIG_CONTACT, SIG_TIMING, SIG_TAU)
ALL_TOPICS = SIM_TOPICS + (REFERENCE,) + CONTROLLER_OUTPUTS + CONTROLLER_SIGNALS + (DIAGNOSTICS,)

SERVICES = {  # std_srvs/srv/Trigger, private to the controller node
    "~/hold": "freeze the reference at the measured pose (the law keeps running) until ~/resume",
    "~/resume": "leave hold: restart from the measured pose with gains ramping in",
    "~/reset_trigger": "clear the contact trigger; K_PJ ramps back to nominal",
    "~/tare_wrench": "take the current window mean as the wrench offset",
}


def qos_fields(spec: TopicSpec, mode: str) -> dict:
    """The QoS of ``spec`` in ``mode`` (one of ``QOS_MODES``) as plain values: history, depth,
    reliability, durability (for rosbags' offered_qos_profiles). Raises ValueError for another
    mode."""
    if mode not in QOS_MODES:
        raise ValueError(f"mode {mode!r}: must be one of {QOS_MODES}")
    if mode == LOCKSTEP:
        reliable, depth = True, max(LOCKSTEP_DEPTH, spec.depth)
    elif mode == ROS2_CONTROL and spec.command:
        reliable, depth = True, 1
    else:
        reliable, depth = (not spec.stream), spec.depth
    return {
        "history": "keep_last",
        "depth": depth,
        "reliability": "reliable" if reliable else "best_effort",
        "durability": "transient_local" if spec.latched else "volatile",
    }
