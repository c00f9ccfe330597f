# First runs of umvic_controller on a real Baxter (left arm), over the values of config/umvic.yaml:
#   ros2 launch umvic_ros robot.launch.py \
#       params:=$(ros2 pkg prefix umvic_ros)/share/umvic_ros/config/baxter_hardware.yaml \
#       joint_states:=/robot/joint_states wrench:=<the relay's WrenchStamped> command:=<the relay's command>
#   ros2 lifecycle set /umvic_controller configure && ros2 lifecycle set /umvic_controller activate
# (the bridge to Baxter's ROS 1 topics, the gravity-compensation suppression and the 0.2 s command
# timeout: README, "On a real Baxter: the hardware contract"). The order of the first runs:
#   1. shadow: true (below): the law runs on the robot's states and publishes its signals, it
#      commands nothing; compare ~/tau with what Baxter needs (its efforts while it holds in
#      position mode) and check that no input is refused (/diagnostics).
#   2. ros2 param set /umvic_controller shadow false: torque mode at torque_scale 0.5 with the arm
#      supported (below 1 the command carries only that share of g(q): unsupported, the arm sags).
#   3. ros2 param set /umvic_controller torque_scale 1.0 (rate limited, below).
# What the numbers below were chosen by: docs/decisions/torque-rate-limit.md.
umvic_controller:
  ros__parameters:
    shadow: true              # compute and publish the signals, command nothing (first run)
    torque_scale: 0.5         # conservative share of the command once shadow is off (runtime: raise to 1.0)
    # Baxter publishes the link angle and the SEA deflection torque, no motor angle: th = q + effort / K
    motor_state_source: spring_torque
    loop:
      mode: state_triggered   # one step per /robot/joint_states (set robot/joint_state_publish_rate to 500)
      rate_hz: 500.0          # Hz, the joint_states rate Baxter is set to
      sync: latest            # joint_states and the endpoint wrench carry their own stamps
      require_wrench: false   # step without a wrench (the trigger uses the momentum observer, trigger.wrench_source)
      qos: ros2_control       # commands reliable keep-last 1 (a bridge or relay takes it), states best effort
    safety:
      # stop: publish nothing after hold_time; Baxter leaves torque mode 0.2 s after the last command
      # and holds its position (zero would drop the arm: Baxter's gravity compensation is suppressed)
      terminal_action: stop
      # Nm/s: 0.5 Nm per 0.5 ms, 1 Nm per Baxter state at 500 Hz. Binds at the contact trigger's abrupt
      # gain decreases (up to 2.6 Nm in one step) and on ESP's fast changes; UMVIC's free-motion
      # command moves at most 630 Nm/s (docs/decisions/torque-rate-limit.md, measured)
      torque_rate_max: 1000.0
    trajectory:
      home: []                # no homing move: hold the pose the arm is in at activation
      pattern: [hold, hold, hold, hold, hold, hold, hold]   # per joint: hold where it is
