"""rclpy message <-> numpy / core types, thin over ``twoview_servo_ros.layouts``.

Each node converts a message once here, calls the core and converts the result back. The
layouts themselves (field order, versions, validation) live in ``layouts``; this module only
moves fields between ROS message classes and those functions. No ``rclpy.init`` is needed.
"""
from __future__ import annotations

import array
import math
from typing import Any, Mapping

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2, PointField
from std_msgs.msg import Float64MultiArray, Header, MultiArrayDimension

from .. import compressed_image, layouts
from ..core.camera import PinholeCamera
from ..core.frames import Pose2D, paper_to_ros, ros_to_paper
from ..core.geometry_types import TwoViewGeometry


def stamp_to_sec(stamp: Time) -> float:
    """builtin_interfaces/Time -> float seconds."""
    return layouts.stamp_to_sec(stamp.sec, stamp.nanosec)


def sec_to_stamp(t: float) -> Time:
    """Float seconds -> builtin_interfaces/Time."""
    sec, nsec = layouts.sec_to_stamp(t)
    return Time(sec=sec, nanosec=nsec)


# ----------------------------------------------------------------------------------------------
# Image / CameraInfo


def image_msg_to_array(msg: Image, max_pixels: int = layouts.DEFAULT_MAX_PIXELS) -> np.ndarray:
    """sensor_msgs/Image -> zero-copy view (H, W) or (H, W, C) in the encoding's order.

    The view shares ``msg.data``'s memory: copy it before the message is reused.
    Raises ``ValueError`` as ``layouts.image_to_array`` does.
    """
    return layouts.image_to_array(msg.height, msg.width, msg.encoding, msg.step, msg.data,
                                  bool(msg.is_bigendian), max_pixels=max_pixels)


def array_to_image_msg(arr: np.ndarray, encoding: str, header: Header | None = None) -> Image:
    """Numpy image, (H, W) or (H, W, C), -> sensor_msgs/Image with packed rows."""
    f = layouts.array_to_image_fields(arr, encoding)
    msg = Image(height=f['height'], width=f['width'], encoding=f['encoding'],
                is_bigendian=f['is_bigendian'], step=f['step'])
    msg.data = f['data']  # bytes take the generated setter's fast path
    if header is not None:
        msg.header = header
    return msg


def compressed_msg_to_array(msg: CompressedImage) -> tuple[np.ndarray, bool]:
    """sensor_msgs/CompressedImage (JPEG, PNG) -> (uint8 image, is_rgb); ``ValueError`` as
    ``compressed_image.decode``."""
    return compressed_image.decode(msg.format, msg.data)


def array_to_compressed_msg(arr: np.ndarray, rgb: bool, header: Header | None = None,
                            kind: str = 'jpeg', quality: int = 90) -> CompressedImage:
    """uint8 image -> sensor_msgs/CompressedImage (``kind`` jpeg or png)."""
    fmt, data = compressed_image.encode(arr, rgb, kind, quality)
    msg = CompressedImage(format=fmt)
    msg.data = data
    if header is not None:
        msg.header = header
    return msg


def camera_info_to_camera(msg: CameraInfo) -> PinholeCamera:
    """sensor_msgs/CameraInfo -> PinholeCamera from ``k``; ``ValueError`` if uncalibrated."""
    return layouts.camera_from_k(msg.k, msg.width, msg.height)


def camera_to_camera_info(cam: PinholeCamera, header: Header | None = None) -> CameraInfo:
    """Convert a PinholeCamera to sensor_msgs/CameraInfo (plumb_bob, no distortion, P=[K|0])."""
    k, r, p = layouts.camera_to_k_p(cam)
    msg = CameraInfo(width=int(cam.width), height=int(cam.height),
                     distortion_model='plumb_bob')
    msg.d = array.array('d', [0.0] * 5)
    msg.k, msg.r, msg.p = k, r, p
    if header is not None:
        msg.header = header
    return msg


# ----------------------------------------------------------------------------------------------
# Float64MultiArray layouts


def _multiarray(data: np.ndarray, dims: Any) -> Float64MultiArray:
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=lab, size=int(n), stride=int(st))
                      for lab, n, st in dims]
    msg.layout.data_offset = 0
    msg.data = array.array('d', np.ascontiguousarray(data, np.float64).tobytes())
    return msg


def _multiarray_data(msg: Float64MultiArray) -> np.ndarray:
    return layouts.multiarray_payload(msg.data, msg.layout.data_offset)


def geometry_to_msg(g: TwoViewGeometry, stamp: Time | None = None) -> Float64MultiArray:
    """Encode a TwoViewGeometry as Float64MultiArray (geometry layout v1, reason in a label).

    ``stamp``, when given, replaces ``g.stamp`` (the source image's header stamp).
    """
    a = layouts.geometry_to_array(g)
    if stamp is not None:
        a[1] = stamp_to_sec(stamp)
    return _multiarray(a, layouts.geometry_dims(g.reason))


def geometry_from_msg(msg: Float64MultiArray) -> TwoViewGeometry:
    """Float64MultiArray (geometry layout v1) -> TwoViewGeometry; ``ValueError`` if malformed."""
    reason = layouts.reason_from_labels([d.label for d in msg.layout.dim])
    return layouts.geometry_from_array(_multiarray_data(msg), reason=reason)


def state_to_msg(state: Mapping[str, Any] | Any) -> Float64MultiArray:
    """Servo state (mapping or dataclass, see ``layouts.state_to_array``) -> Float64MultiArray.

    A ``reason`` entry of a mapping travels in a ``reason:`` dim label.
    """
    reason = state.get('reason', '') if isinstance(state, Mapping) else ''
    return _multiarray(layouts.state_to_array(state), layouts.state_dims(reason or ''))


def state_from_msg(msg: Float64MultiArray) -> dict[str, Any]:
    """Float64MultiArray (servo state layout v1) -> dict (see ``layouts.state_from_array``)
    with ``reason`` ('' when the message carries none)."""
    out = layouts.state_from_array(_multiarray_data(msg))
    out['reason'] = layouts.reason_from_labels([d.label for d in msg.layout.dim])
    return out


# ----------------------------------------------------------------------------------------------
# Matches (PointCloud2)


def matches_to_msg(header: Header | None, cur: np.ndarray, tgt: np.ndarray,
                   score: np.ndarray | None = None) -> PointCloud2:
    """Encode matches ``cur``, ``tgt`` (N, 2) px and ``score`` (N,) as sensor_msgs/PointCloud2.

    ``header`` should be the source image's header (the matches are of that image).
    """
    data, fields = layouts.matches_to_cloud_bytes(cur, tgt, score)
    n = len(data) // layouts.MATCHES_POINT_STEP
    msg = PointCloud2(height=1, width=n, is_bigendian=False,
                      point_step=layouts.MATCHES_POINT_STEP,
                      row_step=layouts.MATCHES_POINT_STEP * n, is_dense=True)
    msg.fields = [PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
                  for f in fields]
    msg.data = data
    if header is not None:
        msg.header = header
    return msg


def matches_from_msg(msg: PointCloud2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """sensor_msgs/PointCloud2 -> (cur (N, 2), tgt (N, 2), score (N,)), float32 copies."""
    return layouts.matches_from_cloud(msg.fields, msg.point_step, msg.width, msg.height,
                                      msg.data, bool(msg.is_bigendian))


# ----------------------------------------------------------------------------------------------
# Velocity commands


def twist_to_msg(v: float, w: float, stamped: bool = False,
                 header: Header | None = None) -> Twist | TwistStamped:
    """(v, w) -> Twist (``linear.x = v``, ``angular.z = w``) or TwistStamped with ``header``.

    Non-finite velocities raise ``ValueError``: a NaN must never reach the wheels.
    """
    if not (math.isfinite(v) and math.isfinite(w)):
        raise ValueError(f'velocities must be finite, got v={v!r}, w={w!r}')
    t = Twist()
    t.linear.x, t.angular.z = float(v), float(w)
    if not stamped:
        return t
    msg = TwistStamped(twist=t)
    if header is not None:
        msg.header = header
    return msg


def twist_from_msg(msg: Twist | TwistStamped) -> tuple[float, float]:
    """Twist or TwistStamped -> (v, w) = (linear.x, angular.z)."""
    t = msg.twist if isinstance(msg, TwistStamped) else msg
    return float(t.linear.x), float(t.angular.z)


# ----------------------------------------------------------------------------------------------
# Poses (servo/pose, servo/goal)

TARGET_FRAME = 'target'  # REP 103 at the target pose: X along its optical axis, Y left, Z up


def pose_to_msg(pose: Pose2D, header: Header) -> PoseStamped:
    """A paper-frame pose (x, z, phi) -> PoseStamped in the ROS target frame
    (``X = z``, ``Y = -x``, yaw = phi about Z; ``frames.paper_to_ros``)."""
    X, Y, yaw = paper_to_ros(Pose2D(*pose))
    msg = PoseStamped(header=header)
    msg.pose.position.x, msg.pose.position.y = float(X), float(Y)
    msg.pose.orientation.z = math.sin(yaw / 2.0)
    msg.pose.orientation.w = math.cos(yaw / 2.0)
    return msg


def pose_from_msg(msg: PoseStamped) -> Pose2D:
    """PoseStamped in the target frame -> paper-frame Pose2D (yaw from the quaternion)."""
    q = msg.pose.orientation
    yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
    return ros_to_paper(msg.pose.position.x, msg.pose.position.y, yaw)
