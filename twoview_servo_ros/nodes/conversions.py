"""rclpy message <-> numpy / core types: ``msg_codecs.Codecs`` bound to the rclpy classes.

Each node converts a message once here, calls the core and converts the result back. The
codecs are the ones ``bag.messages`` binds to the rosbags classes (``msg_codecs``); the
layouts (field order, versions, validation) live in ``layouts``. No ``rclpy.init`` is needed.
"""
from __future__ import annotations

import array
import importlib
from typing import Any

import numpy as np

from ..msg_codecs import BASE_FRAME, TARGET_FRAME, Codecs

__all__ = ['BASE_FRAME', 'CODECS', 'TARGET_FRAME', 'RclpyTypes']


class RclpyTypes:
    """``msg_codecs.MessageTypes`` of the rclpy (rosidl-generated) message classes."""

    def __init__(self) -> None:
        self._classes: dict[str, Any] = {}

    def cls(self, msgtype: str) -> Any:
        c = self._classes.get(msgtype)
        if c is None:
            pkg, _, name = msgtype.split('/')
            c = self._classes[msgtype] = getattr(importlib.import_module(f'{pkg}.msg'), name)
        return c

    def new(self, msgtype: str, **fields: Any) -> Any:
        data = fields.pop('data', None)
        msg = self.cls(msgtype)(**fields)
        if data is not None:
            # set after construction: the generated constructor would copy a payload twice
            # (array(typecode, data), then its setter); the setter copies it once
            msg.data = data
        return msg

    @staticmethod
    def uint8_seq(data: bytes) -> bytes:
        return data

    @staticmethod
    def float64_seq(values: np.ndarray) -> array.array:
        return array.array('d', np.ascontiguousarray(values, np.float64).tobytes())


CODECS = Codecs(RclpyTypes())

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
