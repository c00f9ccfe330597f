"""rclpy nodes: the only place in umvic_ros that imports rclpy.

``controller_node`` (``umvic_controller``), ``sim_node`` (``sea_arm_sim``), ``recorder`` (a bag
of every topic); ``msgs`` turns messages into the runtime's samples and back, ``declare`` the
schema into ROS parameters, ``spin`` sets up executors and real time, ``profiling`` is opt-in.
"""
