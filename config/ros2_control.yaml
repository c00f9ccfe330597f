# umvic_controller against ros2_control: the joint_state_broadcaster publishes `joint_states`,
# an effort_controllers/JointGroupEffortController named effort_controller takes the torques on
# /effort_controller/commands (std_msgs/Float64MultiArray, one entry per joint of `joints`):
#   ros2 launch umvic_ros robot.launch.py            # this file and that remap are its defaults
#   ros2 run umvic_ros umvic_controller --ros-args --params-file config/ros2_control.yaml \
#       -r torque_command:=/effort_controller/commands
# then `ros2 lifecycle set /umvic_controller configure` and `... activate`.
# joint_states' effort must be the SEA spring torque K (th - q): the broadcaster writes NaN for a
# joint without an effort state interface; map the spring-torque interface with its parameter
# map_interface_to_joint_state.effort. Keys not set here come from config/umvic.yaml.
# The command QoS can also be set through rclpy's QoS overrides, on the name AFTER remapping:
#   qos_overrides: {/effort_controller/commands: {publisher: {reliability: reliable, depth: 1}}}
umvic_controller:
  ros__parameters:
    # no motor angle in joint_states: th = q + effort / K, th' filtered (runtime/inputs.py)
    motor_state_source: spring_torque
    loop:
      mode: state_triggered   # one step, one command, per joint_states (the controller manager's rate)
      rate_hz: 1000.0         # Hz, the expected joint_states rate (the controller manager's update_rate)
      sync: latest            # step on each joint_states (no shared stamps)
      require_wrench: false   # ros2_control publishes no wrench: a step does not wait for one
      qos: ros2_control       # states best effort (matches any publisher), commands reliable keep-last 1
    safety:
      # a forward command controller holds its last command: stop would leave that torque applied
      terminal_action: zero
    trigger:
      # the contact trigger on the momentum observer (from the joint_states effort; observer.frame
      # names the hand of your URDF): no wrench topic needed, none subscribed
      wrench_source: observer
