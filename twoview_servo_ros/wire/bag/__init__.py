"""rosbag2 recording and reading without rclpy (``rosbags``, ROS 2 Jazzy types).

``io``: ``BagWriter``, ``BagReader``, ``BagError``; ``messages``: rosbags message objects
<-> numpy, the codecs of ``twoview_servo_ros.wire.codecs`` bound to the rosbags classes.
"""
from .io import (
    BagError, BagMessage, BagReader, BagWriter, TopicSummary, qos_profile_yaml, typestore,
)

__all__ = ['BagError', 'BagMessage', 'BagReader', 'BagWriter', 'TopicSummary',
           'qos_profile_yaml', 'typestore']
