"""rclpy message <-> numpy / core types: ``wire.codecs.Codecs`` bound to the rclpy classes.

Each node converts a message once here, calls the core and converts the result back. The
codecs are the ones ``wire.bag.messages`` binds to the rosbags classes (``wire.codecs``); the
layouts (field order, versions, validation) live in ``layouts``. No ``rclpy.init`` is needed.
"""
from __future__ import annotations

import array
import importlib
from typing import Any

import numpy as np

from ..wire.codecs import BASE_FRAME, CODEC_NAMES, TARGET_FRAME, Codecs, bind

__all__ = ['BASE_FRAME', 'CODECS', 'TARGET_FRAME', 'RclpyTypes', *CODEC_NAMES]


class RclpyTypes:
    """``wire.codecs.MessageTypes`` of the rclpy (rosidl-generated) message classes."""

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
bind(globals(), CODECS)  # stamp_to_sec, image_msg_to_array, ... (CODEC_NAMES)
