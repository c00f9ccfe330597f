<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>umvic_ros</name>
  <version>0.1.0</version>
  <description>
    UMVIC: power-shaping trajectory tracking and variable impedance control for series-elastic
    (flexible-joint) arms of the Rethink Baxter class, with a MuJoCo stand-in for the robot.
  </description>
  <maintainer email="umvic-ros@example.com">umvic_ros maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>  <!-- umvic_plot -->
  <!-- the managed controller node's lifecycle services; launch/*.launch.py and RViz -->
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>robot_state_publisher</exec_depend>
  <exec_depend>rviz2</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>builtin_interfaces</test_depend>
  <!-- No rosdep key, pip only (the tests that need them skip without them; README, colcon test
       on a robot PC): mujoco (the simulator), rosbags (bags, metrics, figures), mcap and
       mcap-ros2-support (the second bag reader of the tests). -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
