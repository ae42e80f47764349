"""rosbags message objects <-> numpy / core types: ``msg_codecs.Codecs`` bound to the Jazzy
typestore's classes (what ``BagReader`` yields and ``BagWriter`` takes).

The codecs are the ones ``nodes.conversions`` binds to the rclpy classes, so bag tools need
no rclpy and decode exactly what the nodes encode. Bag tools mostly hold integer nanoseconds:
``header(stamp_ns, frame_id)`` builds the header an encoder takes.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from ..msg_codecs import (BASE_FRAME, CAMERA_INFO, COMPRESSED_IMAGE, FLOAT64_MULTI_ARRAY, IMAGE,
                          ODOMETRY, POINT_CLOUD2, POSE_STAMPED, TARGET_FRAME, TWIST,
                          TWIST_STAMPED, Codecs)
from .io import typestore

__all__ = ['BASE_FRAME', 'CAMERA_INFO', 'CODECS', 'COMPRESSED_IMAGE', 'FLOAT64_MULTI_ARRAY',
           'IMAGE', 'ODOMETRY', 'POINT_CLOUD2', 'POSE_STAMPED', 'RosbagsTypes', 'TARGET_FRAME',
           'TWIST', 'TWIST_STAMPED']


class RosbagsTypes:
    """``msg_codecs.MessageTypes`` of the rosbags ROS 2 Jazzy typestore (numpy arrays)."""

    def __init__(self) -> None:
        self._classes: dict[str, Any] = {}

    def cls(self, msgtype: str) -> Any:
        c = self._classes.get(msgtype)
        if c is None:
            c = self._classes[msgtype] = typestore().types[msgtype]
        return c

    def new(self, msgtype: str, **fields: Any) -> Any:
        return self.cls(msgtype)(**fields)

    @staticmethod
    def uint8_seq(data: bytes) -> np.ndarray:
        return np.frombuffer(data, np.uint8)

    @staticmethod
    def float64_seq(values: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(values, np.float64)


CODECS = Codecs(RosbagsTypes())

stamp_to_sec = CODECS.stamp_to_sec
sec_to_stamp = CODECS.sec_to_stamp
stamp_to_ns = CODECS.stamp_to_ns
ns_to_stamp = CODECS.ns_to_stamp
header = CODECS.header
header_stamp_ns = CODECS.header_stamp_ns
image_msg_to_array = CODECS.image_msg_to_array
array_to_image_msg = CODECS.array_to_image_msg
compressed_msg_to_array = CODECS.compressed_msg_to_array
array_to_compressed_msg = CODECS.array_to_compressed_msg
camera_info_to_camera = CODECS.camera_info_to_camera
camera_to_camera_info = CODECS.camera_to_camera_info
geometry_to_msg = CODECS.geometry_to_msg
geometry_from_msg = CODECS.geometry_from_msg
state_to_msg = CODECS.state_to_msg
state_from_msg = CODECS.state_from_msg
matches_to_msg = CODECS.matches_to_msg
matches_from_msg = CODECS.matches_from_msg
twist_to_msg = CODECS.twist_to_msg
twist_from_msg = CODECS.twist_from_msg
pose_to_msg = CODECS.pose_to_msg
pose_from_msg = CODECS.pose_from_msg
odometry_to_msg = CODECS.odometry_to_msg
odometry_from_msg = CODECS.odometry_from_msg
