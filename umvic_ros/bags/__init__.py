"""Rosbag2 bags of umvic_ros runs, with the `rosbags` library (no rclpy).

* :class:`BagWriter`: MCAP storage, rosbag2 version 9, offered QoS per topic, custom_data;
  serializes with the ROS 2 Jazzy typestore so every bag reads back with rosbags.
* :class:`BagReader`: topics as numpy time series (:class:`JointStateSeries`, ...).
* :func:`qos_from_fields`: plain QoS values (``umvic_ros.runtime.topics.qos_fields``) ->
  rosbags QoS.
* :func:`from_ros_message`, :func:`cdr_readable`: convert messages of other libraries and
  detect CDR that rosbags cannot read (Fast-CDR's padding of empty float64 arrays).
"""

from .qos import qos_from_fields, qos_to_fields
from .reader import ArraySeries, BagReader, JointStateSeries, TopicInfo, WrenchSeries
from .typestore import cdr_readable, from_ros_message, typestore
from .writer import BagError, BagWriter

__all__ = [
    'ArraySeries',
    'BagError',
    'BagReader',
    'BagWriter',
    'JointStateSeries',
    'TopicInfo',
    'WrenchSeries',
    'cdr_readable',
    'from_ros_message',
    'qos_from_fields',
    'qos_to_fields',
    'typestore',
]
