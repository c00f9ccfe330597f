"""Simulated bring-up: sea_arm_sim + umvic_controller (sim time, autostart) + robot_state_publisher
(TF for RViz), optionally the bag recorder and RViz.

    ros2 launch umvic_ros sim.launch.py [world:=phri] [controller:=umvic] [params:=FILE]
                                        [record:=true bag:=out/bag] [mode:=lockstep] [rviz:=true]

The nodes, executables and parameters are those umvic_experiment starts
(umvic_ros/experiments/runner.py: the same console scripts, the simulator's world, mode,
duration, seed and min_subscribers, the controller's parameter file with use_sim_time, the
controller, loop.mode and autostart); test/test_launch.py checks that by parsing this file.
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

PKG = "umvic_ros"
CONTROLLER_NODE = "umvic_controller"  # umvic_ros.experiments.config.CONTROLLER_NODE
SIM_NODE = "sea_arm_sim"  # umvic_ros.experiments.runner.SIM_NODE
RECORDER_NODE = "umvic_recorder"


def _robot_state_publisher(context):
    """robot_state_publisher with the URDF's text (it takes the description, not a path)."""
    urdf = Path(LaunchConfiguration("urdf").perform(context))
    return [Node(package="robot_state_publisher", executable="robot_state_publisher", name="robot_state_publisher",
                 output="screen", parameters=[{"robot_description": urdf.read_text(), "use_sim_time": True}])]


def generate_launch_description():
    share = get_package_share_directory(PKG)
    arg = LaunchConfiguration
    mode = arg("mode")
    record = arg("record")
    return LaunchDescription([
        DeclareLaunchArgument("world", default_value="free", description="config/worlds/WORLD.yaml: free, phri, bar, "
                              "bar_button"),
        DeclareLaunchArgument("controller", default_value="umvic",
                              description="umvic | umvic_full_model | motor_pd | esp (the controller parameter)"),
        DeclareLaunchArgument("params", default_value=PathJoinSubstitution([share, "config", "umvic.yaml"]),
                              description="controller parameter file (over config/umvic.yaml)"),
        DeclareLaunchArgument("record", default_value="false", choices=["true", "false"],
                              description="record every topic into a bag (umvic_recorder)"),
        DeclareLaunchArgument("bag", default_value="umvic_bag", description="bag directory (must not exist)"),
        DeclareLaunchArgument("mode", default_value="lockstep", choices=["lockstep", "realtime"]),
        DeclareLaunchArgument("duration", default_value="0.0", description="s of sim time; 0: until stopped"),
        DeclareLaunchArgument("seed", default_value="0", description="sensor noise seed"),
        DeclareLaunchArgument("urdf", default_value=PathJoinSubstitution([share, "urdf", "baxter_left_arm.urdf"]),
                              description="URDF for robot_state_publisher"),
        DeclareLaunchArgument("rviz", default_value="false", choices=["true", "false"]),
        Node(package=PKG, executable="sea_arm_sim", name=SIM_NODE, output="screen",
             parameters=[{
                 "world": arg("world"), "mode": mode,
                 "duration": ParameterValue(arg("duration"), value_type=float),
                 "seed": ParameterValue(arg("seed"), value_type=int),
                 # lockstep: the first state once the controller AND the recorder subscribe
                 "min_subscribers": ParameterValue(PythonExpression(["2 if '", record, "' == 'true' else 1"]),
                                                   value_type=int),
                 # lockstep with the recorder: at most pace_lead ahead of what it has taken
                 # (docs/decisions/recorder.md; the topic is umvic_ros.runtime.topics.RECORDER_PROGRESS)
                 "pace_topic": ParameterValue(PythonExpression(
                     [f"'/{RECORDER_NODE}/progress' if '", record, "' == 'true' else ''"]), value_type=str),
             }]),
        Node(package=PKG, executable="umvic_controller", name=CONTROLLER_NODE, output="screen",
             parameters=[arg("params"), {
                 "use_sim_time": True, "autostart": True, "controller": arg("controller"),
                 "loop.mode": PythonExpression(["'state_triggered' if '", mode, "' == 'lockstep' else 'timer'"]),
             }]),
        OpaqueFunction(function=_robot_state_publisher),
        Node(package=PKG, executable="umvic_recorder", name=RECORDER_NODE, output="screen",
             arguments=["--out", arg("bag"), "--mode", mode, "--controller-node", CONTROLLER_NODE],
             condition=IfCondition(record)),
        Node(package="rviz2", executable="rviz2", name="rviz2", output="screen",
             arguments=["-d", PathJoinSubstitution([share, "rviz", "umvic.rviz"])],
             parameters=[{"use_sim_time": True}], condition=IfCondition(arg("rviz"))),
    ])
