"""rclpy nodes: the only place in umvic_ros that imports rclpy.

``controller_node`` (``umvic_controller``), ``sim_node`` (``sea_arm_sim``); ``topics`` holds the
topic names, types and QoS every part imports; ``conversions`` turns messages into numpy arrays
in model order and back.
"""
