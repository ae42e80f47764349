"""One codec table for every message this package reads or writes, for any message classes.

``Codecs`` holds each conversion once, written against the messages' fields and building
messages through a ``MessageTypes`` backend: ``nodes.conversions`` binds it to the rclpy
classes, ``bag.messages`` to the rosbags (Jazzy typestore) classes. A codec cannot differ
between the two, and a test serialises both to CDR and compares the bytes. The layouts
themselves (field order, versions, validation) live in ``layouts``; stamps are converted here
only (``stamp_to_sec``, ``sec_to_stamp``, ``stamp_to_ns``, ``ns_to_stamp``, ``header``,
``header_stamp_ns``).

Every encoder builds its message with all fields given (rosbags classes have no defaults) and
takes the header as a message of the same backend (``None`` is a zero stamp and an empty
frame); a header of the other backend is rebuilt from its stamp and frame.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Protocol

import numpy as np

from . import compressed as compressed_image, layouts
from ..core.camera import PinholeCamera
from ..core.frames import Pose2D, paper_to_ros, ros_to_paper
from ..core.geometry_types import TwoViewGeometry
from ..core.lens import Lens

# ROS 2 message type names, as rosbag2 stores them
IMAGE = 'sensor_msgs/msg/Image'
COMPRESSED_IMAGE = 'sensor_msgs/msg/CompressedImage'
CAMERA_INFO = 'sensor_msgs/msg/CameraInfo'
POINT_CLOUD2 = 'sensor_msgs/msg/PointCloud2'
TWIST = 'geometry_msgs/msg/Twist'
TWIST_STAMPED = 'geometry_msgs/msg/TwistStamped'
POSE_STAMPED = 'geometry_msgs/msg/PoseStamped'
FLOAT64_MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'
ODOMETRY = 'nav_msgs/msg/Odometry'
HEADER = 'std_msgs/msg/Header'
TIME = 'builtin_interfaces/msg/Time'

TARGET_FRAME = 'target'  # REP 103 at the target pose: X along its optical axis, Y left, Z up
BASE_FRAME = 'base_link'

# The public codecs: each adapter module (``nodes.conversions``, ``bag.messages``) binds
# exactly these names to its ``Codecs`` instance (a test checks it).
CODEC_NAMES: tuple[str, ...] = (
    'stamp_to_sec', 'sec_to_stamp', 'stamp_to_ns', 'ns_to_stamp', 'header', 'header_stamp_ns',
    'image_msg_to_array', 'array_to_image_msg', 'compressed_msg_to_array',
    'array_to_compressed_msg', 'camera_info_to_camera', 'camera_info_to_lens',
    'camera_to_camera_info',
    'geometry_to_msg', 'geometry_from_msg', 'state_to_msg', 'state_from_msg',
    'matches_to_msg', 'matches_from_msg', 'twist_to_msg', 'twist_from_msg',
    'pose_to_msg', 'pose_from_msg', 'odometry_to_msg', 'odometry_from_msg',
)


def bind(namespace: dict, codecs: 'Codecs') -> None:
    """Bind each of ``CODEC_NAMES`` in ``namespace`` (an adapter module's ``globals()``) to
    the method of ``codecs``: the one list of names, so the two adapters cannot differ."""
    for name in CODEC_NAMES:
        namespace[name] = getattr(codecs, name)


class MessageTypes(Protocol):
    """What a codec needs of a message library: its classes and its array field types."""

    def cls(self, msgtype: str) -> Any:
        """The message class of ``'pkg/msg/Name'``."""

    def new(self, msgtype: str, **fields: Any) -> Any:
        """A message of ``'pkg/msg/Name'`` with every field given."""

    def uint8_seq(self, data: bytes) -> Any:
        """``uint8[]`` field value holding ``data``."""

    def float64_seq(self, values: np.ndarray) -> Any:
        """``float64[]`` (unbounded) field value holding ``values``."""


def _yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` about Z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def _quaternion_yaw(q: Any) -> float:
    """Yaw (rotation about Z) of a quaternion message (x, y, z, w)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


class Codecs:
    """The conversions between this package's values and messages of one ``MessageTypes``."""

    def __init__(self, types: MessageTypes) -> None:
        self.types = types

    # -- stamps and headers ---------------------------------------------------------------
    def stamp_to_sec(self, stamp: Any) -> float:
        """builtin_interfaces/Time -> float seconds."""
        return layouts.stamp_to_sec(stamp.sec, stamp.nanosec)

    def sec_to_stamp(self, t: float) -> Any:
        """Float seconds -> builtin_interfaces/Time (``ValueError`` if not finite)."""
        sec, nsec = layouts.sec_to_stamp(t)
        return self.types.new(TIME, sec=sec, nanosec=nsec)

    def stamp_to_ns(self, stamp: Any) -> int:
        """builtin_interfaces/Time -> integer nanoseconds."""
        return layouts.stamp_to_ns(stamp.sec, stamp.nanosec)

    def ns_to_stamp(self, ns: int) -> Any:
        """Integer nanoseconds -> builtin_interfaces/Time."""
        sec, nsec = layouts.ns_to_stamp(ns)
        return self.types.new(TIME, sec=sec, nanosec=nsec)

    def header(self, stamp_ns: int = 0, frame_id: str = '') -> Any:
        """std_msgs/Header with the stamp from integer nanoseconds."""
        return self.types.new(HEADER, stamp=self.ns_to_stamp(stamp_ns), frame_id=str(frame_id))

    def header_stamp_ns(self, msg: Any) -> int:
        """Return the header stamp of a stamped message, integer nanoseconds."""
        return self.stamp_to_ns(msg.header.stamp)

    def _header(self, header: Any) -> Any:
        """A header of this backend: ``None`` -> zero; another backend's -> rebuilt."""
        if header is None:
            return self.header()
        if isinstance(header, self.types.cls(HEADER)):
            return header
        return self.header(self.stamp_to_ns(header.stamp), header.frame_id)

    # -- sensor_msgs/Image, CompressedImage, CameraInfo -----------------------------------
    def image_msg_to_array(self, msg: Any, max_pixels: int = layouts.DEFAULT_MAX_PIXELS
                           ) -> np.ndarray:
        """sensor_msgs/Image -> zero-copy view (H, W) or (H, W, C) in the encoding's order.

        The view shares ``msg.data``'s memory: copy it before the message is reused.
        Raises ``ValueError`` as ``layouts.image_to_array`` does.
        """
        return layouts.image_to_array(msg.height, msg.width, msg.encoding, msg.step, msg.data,
                                      bool(msg.is_bigendian), max_pixels=max_pixels)

    def array_to_image_msg(self, arr: np.ndarray, encoding: str, header: Any = None) -> Any:
        """Numpy image, (H, W) or (H, W, C), -> sensor_msgs/Image with packed rows."""
        f = layouts.array_to_image_fields(arr, encoding)
        return self.types.new(
            IMAGE, header=self._header(header), height=f['height'], width=f['width'],
            encoding=f['encoding'], is_bigendian=f['is_bigendian'], step=f['step'],
            data=self.types.uint8_seq(f['data']))

    def compressed_msg_to_array(self, msg: Any) -> tuple[np.ndarray, bool]:
        """sensor_msgs/CompressedImage (JPEG, PNG) -> (uint8 image, is_rgb); ``ValueError``
        as ``compressed_image.decode``."""
        return compressed_image.decode(msg.format, msg.data)

    def array_to_compressed_msg(self, arr: np.ndarray, rgb: bool, header: Any = None,
                                kind: str = 'jpeg', quality: int = 90) -> Any:
        """uint8 image -> sensor_msgs/CompressedImage (``kind`` jpeg or png)."""
        fmt, data = compressed_image.encode(arr, rgb, kind, quality)
        return self.types.new(COMPRESSED_IMAGE, header=self._header(header), format=fmt,
                              data=self.types.uint8_seq(data))

    def camera_info_to_camera(self, msg: Any) -> PinholeCamera:
        """sensor_msgs/CameraInfo -> PinholeCamera from ``k``; ``ValueError`` if
        uncalibrated."""
        return layouts.camera_from_k(msg.k, msg.width, msg.height)

    def camera_info_to_lens(self, msg: Any) -> Lens:
        """sensor_msgs/CameraInfo -> its Lens (``distortion_model``, ``d``); ``ValueError``
        (``core.lens.LensError``) naming an unknown model or a wrong coefficient count."""
        return Lens.from_camera_info(str(msg.distortion_model), list(msg.d))

    def camera_to_camera_info(self, cam: PinholeCamera, header: Any = None,
                              lens: Lens = Lens()) -> Any:
        """PinholeCamera -> sensor_msgs/CameraInfo (P = [K | 0]): the lens's model and
        coefficients, or plumb_bob with five zeros for a pinhole (the raw image is the
        rectified one)."""
        k, r, p = layouts.camera_to_k_p(cam)
        roi = self.types.new('sensor_msgs/msg/RegionOfInterest', x_offset=0, y_offset=0,
                             height=0, width=0, do_rectify=False)
        return self.types.new(
            CAMERA_INFO, header=self._header(header), height=int(cam.height),
            width=int(cam.width),
            distortion_model=lens.model if not lens.identity else 'plumb_bob',
            d=self.types.float64_seq(np.array(lens.d) if not lens.identity else np.zeros(5)),
            k=k, r=r, p=p, binning_x=0, binning_y=0,
            roi=roi)

    # -- std_msgs/Float64MultiArray layouts (two_view/geometry, servo/state) --------------
    def _multiarray(self, data: np.ndarray, dims: Any) -> Any:
        new = self.types.new
        layout = new('std_msgs/msg/MultiArrayLayout', data_offset=0, dim=[
            new('std_msgs/msg/MultiArrayDimension', label=lab, size=int(n), stride=int(st))
            for lab, n, st in dims])
        return new(FLOAT64_MULTI_ARRAY, layout=layout, data=self.types.float64_seq(data))

    @staticmethod
    def _payload(msg: Any) -> tuple[np.ndarray, str]:
        """(data after ``layout.data_offset``, the ``reason:`` label's text) of a multiarray."""
        reason = layouts.reason_from_labels([d.label for d in msg.layout.dim])
        return layouts.multiarray_payload(msg.data, msg.layout.data_offset), reason

    def geometry_to_msg(self, g: TwoViewGeometry, stamp: Any = None) -> Any:
        """Encode a TwoViewGeometry as Float64MultiArray (geometry layout v1, reason in a
        label). ``stamp`` (builtin_interfaces/Time), when given, replaces ``g.stamp`` (the
        source image's header stamp)."""
        a = layouts.geometry_to_array(g)
        if stamp is not None:
            a[1] = self.stamp_to_sec(stamp)
        return self._multiarray(a, layouts.geometry_dims(g.reason))

    def geometry_from_msg(self, msg: Any) -> TwoViewGeometry:
        """Float64MultiArray (geometry layout v1) -> TwoViewGeometry; ``ValueError`` if
        malformed."""
        data, reason = self._payload(msg)
        return layouts.geometry_from_array(data, reason=reason)

    def state_to_msg(self, state: Mapping[str, Any] | Any) -> Any:
        """Servo state (mapping or object, see ``layouts.state_to_array``) ->
        Float64MultiArray; its ``reason`` ('' or absent: none) travels in a dim label."""
        reason = layouts.state_reason(state)
        return self._multiarray(layouts.state_to_array(state), layouts.state_dims(reason))

    def state_from_msg(self, msg: Any) -> dict[str, Any]:
        """Float64MultiArray (servo state layout v3, or v2 or v1 of older bags) -> dict of the
        v3 fields (see ``layouts.state_from_array``: an older version's missing ones NaN)
        with ``reason`` ('' when the message carries none)."""
        data, reason = self._payload(msg)
        out = layouts.state_from_array(data)
        out['reason'] = reason
        return out

    # -- sensor_msgs/PointCloud2 (two_view/matches) ---------------------------------------
    def matches_to_msg(self, header: Any, cur: np.ndarray, tgt: np.ndarray,
                       score: np.ndarray | None = None) -> Any:
        """Encode matches ``cur``, ``tgt`` (N, 2) px and ``score`` (N,) as PointCloud2.

        ``header`` should be the source image's header (the matches are of that image).
        """
        data, fields = layouts.matches_to_cloud_bytes(cur, tgt, score)
        n = len(data) // layouts.MATCHES_POINT_STEP
        new = self.types.new
        return new(
            POINT_CLOUD2, header=self._header(header), height=1, width=n,
            fields=[new('sensor_msgs/msg/PointField', name=f.name, offset=f.offset,
                        datatype=f.datatype, count=f.count) for f in fields],
            is_bigendian=False, point_step=layouts.MATCHES_POINT_STEP,
            row_step=layouts.MATCHES_POINT_STEP * n, data=self.types.uint8_seq(data),
            is_dense=True)

    def matches_from_msg(self, msg: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """sensor_msgs/PointCloud2 -> (cur (N, 2), tgt (N, 2), score (N,)), float32 copies."""
        return layouts.matches_from_cloud(msg.fields, msg.point_step, msg.width, msg.height,
                                          msg.data, bool(msg.is_bigendian))

    # -- geometry_msgs/Twist, TwistStamped (cmd_vel) --------------------------------------
    def _twist(self, v: float, w: float) -> Any:
        new, vec = self.types.new, 'geometry_msgs/msg/Vector3'
        return new(TWIST, linear=new(vec, x=float(v), y=0.0, z=0.0),
                   angular=new(vec, x=0.0, y=0.0, z=float(w)))

    def twist_to_msg(self, v: float, w: float, stamped: bool = False,
                     header: Any = None) -> Any:
        """(v, w) -> Twist (``linear.x = v``, ``angular.z = w``) or TwistStamped.

        Non-finite velocities raise ``ValueError``: a NaN must never reach the wheels.
        """
        if not (math.isfinite(v) and math.isfinite(w)):
            raise ValueError(f'velocities must be finite, got v={v!r}, w={w!r}')
        twist = self._twist(v, w)
        if not stamped:
            return twist
        return self.types.new(TWIST_STAMPED, header=self._header(header), twist=twist)

    def twist_from_msg(self, msg: Any) -> tuple[float, float]:
        """Twist or TwistStamped -> (v, w) = (linear.x, angular.z)."""
        t = msg.twist if hasattr(msg, 'twist') else msg
        return float(t.linear.x), float(t.angular.z)

    # -- geometry_msgs/PoseStamped (servo/pose), nav_msgs/Odometry (odom) -----------------
    def _pose(self, pose: Pose2D) -> Any:
        """A paper-frame pose -> geometry_msgs/Pose in the ROS frame (``frames.paper_to_ros``:
        X = z, Y = -x, yaw = phi about Z)."""
        X, Y, yaw = paper_to_ros(Pose2D(*pose))
        qx, qy, qz, qw = _yaw_quaternion(yaw)
        new = self.types.new
        return new('geometry_msgs/msg/Pose',
                   position=new('geometry_msgs/msg/Point', x=float(X), y=float(Y), z=0.0),
                   orientation=new('geometry_msgs/msg/Quaternion', x=qx, y=qy, z=qz, w=qw))

    @staticmethod
    def _paper_pose(pose_msg: Any) -> Pose2D:
        """geometry_msgs/Pose in the ROS frame -> paper-frame Pose2D (yaw from the
        quaternion)."""
        p = pose_msg.position
        return ros_to_paper(p.x, p.y, _quaternion_yaw(pose_msg.orientation))

    def pose_to_msg(self, pose: Pose2D, header: Any = None) -> Any:
        """A paper-frame pose (x, z, phi) -> PoseStamped (in ``TARGET_FRAME`` for
        servo/pose)."""
        return self.types.new(POSE_STAMPED, header=self._header(header), pose=self._pose(pose))

    def pose_from_msg(self, msg: Any) -> Pose2D:
        """PoseStamped -> paper-frame Pose2D."""
        return self._paper_pose(msg.pose)

    def odometry_to_msg(self, pose: Pose2D, v: float, w: float, header: Any = None,
                        child_frame_id: str = BASE_FRAME) -> Any:
        """Paper-frame pose and body velocities (v, w) -> nav_msgs/Odometry (zero
        covariances; ``twist.twist`` in ``child_frame_id``)."""
        new = self.types.new
        cov = new('geometry_msgs/msg/PoseWithCovariance', pose=self._pose(pose),
                  covariance=np.zeros(36))
        twist = new('geometry_msgs/msg/TwistWithCovariance', twist=self._twist(v, w),
                    covariance=np.zeros(36))
        return new(ODOMETRY, header=self._header(header), child_frame_id=str(child_frame_id),
                   pose=cov, twist=twist)

    def odometry_from_msg(self, msg: Any) -> tuple[Pose2D, float, float]:
        """nav_msgs/Odometry -> (paper-frame Pose2D, v, w); the stamp is
        ``header_stamp_ns(msg)``."""
        t = msg.twist.twist
        return self._paper_pose(msg.pose.pose), float(t.linear.x), float(t.angular.z)
