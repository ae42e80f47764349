"""rosbags message objects <-> numpy / core types, thin over ``twoview_servo_ros.layouts``.

The same conversions as ``nodes.conversions``, for the Jazzy typestore's message classes
(what ``BagReader`` yields and ``BagWriter`` takes), so bag tools need no rclpy. Stamps are
integer nanoseconds here.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from .. import compressed_image, layouts
from ..core.camera import PinholeCamera
from ..core.geometry_types import TwoViewGeometry
from .io import typestore

IMAGE = 'sensor_msgs/msg/Image'
COMPRESSED_IMAGE = 'sensor_msgs/msg/CompressedImage'
CAMERA_INFO = 'sensor_msgs/msg/CameraInfo'
POINT_CLOUD2 = 'sensor_msgs/msg/PointCloud2'
TWIST = 'geometry_msgs/msg/Twist'
TWIST_STAMPED = 'geometry_msgs/msg/TwistStamped'
FLOAT64_MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'


def _t(name: str) -> Any:
    return typestore().types[name]


def header(stamp_ns: int = 0, frame_id: str = '') -> Any:
    """std_msgs/Header with the stamp from integer nanoseconds."""
    sec, nsec = layouts.ns_to_stamp(stamp_ns)
    stamp = _t('builtin_interfaces/msg/Time')(sec=sec, nanosec=nsec)
    return _t('std_msgs/msg/Header')(stamp=stamp, frame_id=frame_id)


def header_stamp_ns(msg: Any) -> int:
    """Return the header stamp of a stamped message, integer nanoseconds."""
    return layouts.stamp_to_ns(msg.header.stamp.sec, msg.header.stamp.nanosec)


# ----------------------------------------------------------------------------------------------
# Image / CameraInfo


def image_msg_to_array(msg: Any, max_pixels: int = layouts.DEFAULT_MAX_PIXELS) -> np.ndarray:
    """sensor_msgs/Image -> zero-copy view (H, W) or (H, W, C) in the encoding's order."""
    return layouts.image_to_array(msg.height, msg.width, msg.encoding, msg.step, msg.data,
                                  bool(msg.is_bigendian), max_pixels=max_pixels)


def array_to_image_msg(arr: np.ndarray, encoding: str, stamp_ns: int = 0,
                       frame_id: str = '') -> Any:
    """Numpy image, (H, W) or (H, W, C), -> sensor_msgs/Image with packed rows."""
    f = layouts.array_to_image_fields(arr, encoding)
    return _t(IMAGE)(header=header(stamp_ns, frame_id), height=f['height'],
                     width=f['width'], encoding=f['encoding'],
                     is_bigendian=f['is_bigendian'], step=f['step'],
                     data=np.frombuffer(f['data'], np.uint8))


def compressed_msg_to_array(msg: Any) -> tuple[np.ndarray, bool]:
    """sensor_msgs/CompressedImage (JPEG, PNG) -> (uint8 image, is_rgb = False)."""
    return compressed_image.decode(msg.format, msg.data)


def array_to_compressed_msg(arr: np.ndarray, rgb: bool, stamp_ns: int = 0, frame_id: str = '',
                            kind: str = 'jpeg', quality: int = 90) -> Any:
    """uint8 image -> sensor_msgs/CompressedImage (``kind`` jpeg or png)."""
    fmt, data = compressed_image.encode(arr, rgb, kind, quality)
    return _t(COMPRESSED_IMAGE)(header=header(stamp_ns, frame_id), format=fmt,
                                data=np.frombuffer(data, np.uint8))


def camera_info_to_camera(msg: Any) -> PinholeCamera:
    """sensor_msgs/CameraInfo -> PinholeCamera from ``k``; ``ValueError`` if uncalibrated."""
    return layouts.camera_from_k(msg.k, msg.width, msg.height)


def camera_to_camera_info(cam: PinholeCamera, stamp_ns: int = 0, frame_id: str = '') -> Any:
    """Convert a PinholeCamera to sensor_msgs/CameraInfo (plumb_bob, no distortion, P=[K|0])."""
    k, r, p = layouts.camera_to_k_p(cam)
    roi = _t('sensor_msgs/msg/RegionOfInterest')(x_offset=0, y_offset=0, height=0, width=0,
                                                 do_rectify=False)
    return _t(CAMERA_INFO)(header=header(stamp_ns, frame_id), height=int(cam.height),
                           width=int(cam.width), distortion_model='plumb_bob',
                           d=np.zeros(5), k=k, r=r, p=p, binning_x=0, binning_y=0, roi=roi)


# ----------------------------------------------------------------------------------------------
# Float64MultiArray layouts


def _multiarray(data: np.ndarray, dims: Any) -> Any:
    dim_t = _t('std_msgs/msg/MultiArrayDimension')
    layout = _t('std_msgs/msg/MultiArrayLayout')(
        dim=[dim_t(label=lab, size=int(n), stride=int(st)) for lab, n, st in dims],
        data_offset=0)
    return _t(FLOAT64_MULTI_ARRAY)(layout=layout,
                                   data=np.ascontiguousarray(data, np.float64))


def geometry_to_msg(g: TwoViewGeometry) -> Any:
    """Encode a TwoViewGeometry as Float64MultiArray (geometry layout v1, reason in a label)."""
    return _multiarray(layouts.geometry_to_array(g), layouts.geometry_dims(g.reason))


def geometry_from_msg(msg: Any) -> TwoViewGeometry:
    """Float64MultiArray (geometry layout v1) -> TwoViewGeometry; ``ValueError`` if malformed."""
    reason = layouts.reason_from_labels([d.label for d in msg.layout.dim])
    data = layouts.multiarray_payload(msg.data, msg.layout.data_offset)
    return layouts.geometry_from_array(data, reason=reason)


def state_to_msg(state: Mapping[str, Any] | Any) -> Any:
    """Servo state (see ``layouts.state_to_array``) -> Float64MultiArray."""
    return _multiarray(layouts.state_to_array(state), layouts.SERVO_STATE_DIMS)


def state_from_msg(msg: Any) -> dict[str, Any]:
    """Float64MultiArray (servo state layout v1) -> dict (see ``layouts.state_from_array``)."""
    return layouts.state_from_array(layouts.multiarray_payload(msg.data,
                                                               msg.layout.data_offset))


# ----------------------------------------------------------------------------------------------
# Matches (PointCloud2)


def matches_to_msg(cur: np.ndarray, tgt: np.ndarray, score: np.ndarray | None = None,
                   stamp_ns: int = 0, frame_id: str = '') -> Any:
    """Encode matches ``cur``, ``tgt`` (N, 2) px, ``score`` (N,) as sensor_msgs/PointCloud2."""
    data, fields = layouts.matches_to_cloud_bytes(cur, tgt, score)
    n = len(data) // layouts.MATCHES_POINT_STEP
    pf = _t('sensor_msgs/msg/PointField')
    return _t(POINT_CLOUD2)(
        header=header(stamp_ns, frame_id), height=1, width=n,
        fields=[pf(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
                for f in fields],
        is_bigendian=False, point_step=layouts.MATCHES_POINT_STEP,
        row_step=layouts.MATCHES_POINT_STEP * n, data=np.frombuffer(data, np.uint8),
        is_dense=True)


def matches_from_msg(msg: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """sensor_msgs/PointCloud2 -> (cur (N, 2), tgt (N, 2), score (N,)), float32 copies."""
    return layouts.matches_from_cloud(msg.fields, msg.point_step, msg.width, msg.height,
                                      msg.data, bool(msg.is_bigendian))


# ----------------------------------------------------------------------------------------------
# Velocity commands


def twist_to_msg(v: float, w: float, stamped: bool = False, stamp_ns: int = 0,
                 frame_id: str = '') -> Any:
    """(v, w) -> Twist (``linear.x = v``, ``angular.z = w``) or TwistStamped."""
    if not (math.isfinite(v) and math.isfinite(w)):
        raise ValueError(f'velocities must be finite, got v={v!r}, w={w!r}')
    vec = _t('geometry_msgs/msg/Vector3')
    twist = _t(TWIST)(linear=vec(x=float(v), y=0.0, z=0.0),
                      angular=vec(x=0.0, y=0.0, z=float(w)))
    if not stamped:
        return twist
    return _t(TWIST_STAMPED)(header=header(stamp_ns, frame_id), twist=twist)


def twist_from_msg(msg: Any) -> tuple[float, float]:
    """Twist or TwistStamped -> (v, w) = (linear.x, angular.z)."""
    t = msg.twist if hasattr(msg, 'twist') else msg
    return float(t.linear.x), float(t.angular.z)
