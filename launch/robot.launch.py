"""Robot bring-up: umvic_controller alone, as a managed node, against the robot's own driver.

    ros2 launch umvic_ros robot.launch.py [params:=FILE] [joint_states:=/robot/joint_states]
        [motor_states:=...] [wrench:=...] [command:=/effort_controller/commands] [namespace:=NS]
        [autostart:=false]
    ros2 lifecycle set /umvic_controller configure     # load and validate: commands nothing
    ros2 lifecycle set /umvic_controller activate      # command from the measured pose

Defaults: config/ros2_control.yaml and ros2_control's topics (joint_state_broadcaster's
/joint_states, an effort_controllers/JointGroupEffortController named effort_controller). With
autostart:=true the node configures and activates itself (Jazzy's launch_ros LifecycleNode has no
autostart of its own).
"""

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import LifecycleNode
from launch_ros.parameter_descriptions import ParameterValue

PKG = "umvic_ros"
CONTROLLER_NODE = "umvic_controller"


def generate_launch_description():
    share = get_package_share_directory(PKG)
    arg = LaunchConfiguration
    return LaunchDescription([
        DeclareLaunchArgument("params", default_value=PathJoinSubstitution([share, "config", "ros2_control.yaml"]),
                              description="controller parameter file (over config/umvic.yaml)"),
        DeclareLaunchArgument("namespace", default_value="", description="namespace of the node"),
        DeclareLaunchArgument("autostart", default_value="false", choices=["true", "false"],
                              description="configure and activate at start"),
        DeclareLaunchArgument("joint_states", default_value="/joint_states",
                              description="sensor_msgs/JointState: q, q', effort = spring torque"),
        DeclareLaunchArgument("motor_states", default_value="/motor_states",
                              description="sensor_msgs/JointState: th, th' (motor_state_source: motor_states)"),
        DeclareLaunchArgument("wrench", default_value="/wrench", description="geometry_msgs/WrenchStamped"),
        DeclareLaunchArgument("command", default_value="/effort_controller/commands",
                              description="std_msgs/Float64MultiArray torque command, one per joint of `joints`"),
        # Jazzy: name and namespace are required
        LifecycleNode(package=PKG, executable="umvic_controller", name=CONTROLLER_NODE, namespace=arg("namespace"),
                      output="screen",
                      parameters=[arg("params"), {"autostart": ParameterValue(arg("autostart"), value_type=bool)}],
                      remappings=[("joint_states", arg("joint_states")), ("motor_states", arg("motor_states")),
                                  ("wrench", arg("wrench")), ("torque_command", arg("command"))]),
    ])
