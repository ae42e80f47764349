"""rosbag2 recording and reading without rclpy (``rosbags``, ROS 2 Jazzy types).

``io``: ``BagWriter``, ``BagReader``, ``BagError``; ``messages``: rosbags message objects
<-> numpy through ``twoview_servo_ros.layouts``.
"""
from .io import (
    BagError,
    BagMessage,
    BagReader,
    BagWriter,
    TopicSummary,
    qos_profile_yaml,
    typestore,
)

__all__ = ['BagError', 'BagMessage', 'BagReader', 'BagWriter', 'TopicSummary',
           'qos_profile_yaml', 'typestore']
