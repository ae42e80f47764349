"""rosbags message objects <-> numpy / core types: ``wire.codecs.Codecs`` bound to the Jazzy
typestore's classes (what ``BagReader`` yields and ``BagWriter`` takes).

The codecs are the ones ``nodes.conversions`` binds to the rclpy classes, so bag tools need
no rclpy and decode exactly what the nodes encode. Bag tools mostly hold integer nanoseconds:
``header(stamp_ns, frame_id)`` builds the header an encoder takes.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from ..codecs import (
    BASE_FRAME, CAMERA_INFO, COMPRESSED_IMAGE, FLOAT64_MULTI_ARRAY, IMAGE, ODOMETRY, POINT_CLOUD2,
    POSE_STAMPED, TARGET_FRAME, TWIST, TWIST_STAMPED, CODEC_NAMES, Codecs, bind,
)
from .io import typestore

__all__ = ['BASE_FRAME', 'CAMERA_INFO', 'CODECS', 'COMPRESSED_IMAGE', 'FLOAT64_MULTI_ARRAY',
           'IMAGE', 'ODOMETRY', 'POINT_CLOUD2', 'POSE_STAMPED', 'RosbagsTypes', 'TARGET_FRAME',
           'TWIST', 'TWIST_STAMPED', *CODEC_NAMES]


class RosbagsTypes:
    """``wire.codecs.MessageTypes`` of the rosbags ROS 2 Jazzy typestore (numpy arrays)."""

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
bind(globals(), CODECS)  # stamp_to_sec, image_msg_to_array, ... (CODEC_NAMES)
