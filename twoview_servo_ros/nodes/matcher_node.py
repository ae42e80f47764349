"""``feature_matcher``: current image -> matches against the target image (two_view/matches).

The target ("teach by showing") comes from, in order of precedence over time (the latest
wins): the ``target_image_path`` parameter (read once at start with cv2.imread), the
transient-local ``target/image`` topic, or the ``capture_target`` service (std_srvs/Trigger),
which takes the newest current image as the target (its JSON answer of
``layouts.trigger_message`` holds the image's stamp ``image_stamp_s`` and its ``features``
count). The target's features are computed once.
A target taught by the file or the service is republished on the latched ``target/image``
(its own echo is ignored), so a recorder, the debug image and a restarted matcher see it.

Topics: subscribes ``camera/image_raw`` (drop-oldest, depth 1) and ``target/image``, or with
``image_transport: compressed`` their image_transport twins ``camera/image_raw/compressed``
and ``target/image/compressed`` (sensor_msgs/CompressedImage, JPEG or PNG); publishes
``two_view/matches`` (PointCloud2, header = the source image's header). A bad image (unknown
encoding, empty, step mismatch; JPEG/PNG data that do not decode) is logged (throttled),
counted in diagnostics and produces nothing (the controller's watchdog then stops the robot).
The raw ``target/image`` is subscribed in both modes. Without a target an EMPTY cloud is
published for each image, with a warning and the diagnostics state saying so: "this frame
was seen, nothing matched", which also keeps a lockstep simulation moving while the target
is being taught.
"""
from __future__ import annotations

from typing import Optional

import cv2
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import CompressedImage, Image, PointCloud2
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from ..wire import layouts
from ..core import params, schema
from ..core.features import FeatureMatcher
from ..wire.layouts import trigger_message
from . import conversions as conv
from .common import (LOG_THROTTLE_S, Diagnostics, SectionParams, declare_node_params,
                     latest_only_qos, run_node, transient_local_qos)


class MatcherNode(Node):
    """Thin shell over ``core.features.FeatureMatcher``."""

    def __init__(self, **kwargs) -> None:
        super().__init__('feature_matcher', **kwargs)
        self.params = SectionParams(self, ['matcher'], on_change=self._rebuild)
        own = declare_node_params(self, schema.MATCHER)  # image_transport: raw or compressed
        self.target_path = own['target_image_path']
        best_effort = bool(own['best_effort_input'])
        self.transport = own['image_transport']
        self.diag = Diagnostics(self)
        self.matcher = FeatureMatcher(self.params.configs()['matcher'])
        self._target_image: Optional[tuple[np.ndarray, bool]] = None
        self.target_stamp: Optional[float] = None
        self.last_image: Optional[tuple[np.ndarray, bool, float]] = None
        self.pub = self.create_publisher(PointCloud2, 'two_view/matches', latest_only_qos())
        self.target_pub = self.create_publisher(Image, 'target/image', transient_local_qos())
        self._echoes: set[tuple[int, int, int, int]] = set()  # the targets we published
        if self.transport == 'compressed':
            self.create_subscription(CompressedImage, 'camera/image_raw/compressed',
                                     self._on_compressed, latest_only_qos(best_effort))
            self.create_subscription(CompressedImage, 'target/image/compressed',
                                     self._on_compressed_target, transient_local_qos())
        else:
            self.create_subscription(Image, 'camera/image_raw', self._on_image,
                                     latest_only_qos(best_effort))
        # the raw target topic in both modes: the republished target of a restart comes here
        self.create_subscription(Image, 'target/image', self._on_target_image,
                                 transient_local_qos())
        self.create_service(Trigger, 'capture_target', self._on_capture)
        if self.target_path:
            self._load_target_file(self.target_path)
        if not self.matcher.has_target:
            self.diag.set_state(Diagnostics.WARN, 'waiting for a target image')

    # -- target -------------------------------------------------------------------------
    def _set_target(self, image: np.ndarray, rgb: bool, source: str,
                    stamp: Optional[float] = None) -> int:
        n = self.matcher.set_target(image, rgb)
        self._target_image = (image.copy(), rgb)
        self.target_stamp = stamp
        self.diag.set_value('target_features', n)
        self.diag.set_value('target_source', source)
        self.diag.set_state(Diagnostics.OK, f'target from {source}: {n} features')
        self.get_logger().info(f'target from {source}: {n} features')
        if not source.startswith('topic'):
            self._publish_target(image, rgb, stamp)
        return n

    def _publish_target(self, image: np.ndarray, rgb: bool, stamp: Optional[float]) -> None:
        enc = 'mono8' if image.ndim == 2 else ('rgb8' if rgb else 'bgr8')
        header = Header(frame_id='target')
        header.stamp = conv.sec_to_stamp(stamp if stamp is not None else 0.0)
        msg = conv.array_to_image_msg(image, enc, header)
        self._echoes.add((header.stamp.sec, header.stamp.nanosec, msg.width, msg.height))
        self.target_pub.publish(msg)

    def _load_target_file(self, path: str) -> None:
        img = cv2.imread(path, cv2.IMREAD_COLOR)
        if img is None:
            self.diag.count('target_file_errors')
            self.get_logger().error(f'cannot read target image {path!r}')
            return
        try:
            self._set_target(img, False, f'file {path}')  # cv2.imread gives BGR
        except ValueError as exc:
            self.diag.count('target_rejected')
            self.get_logger().error(f'target image {path!r} rejected: {exc}')

    def _decode(self, msg: Image, what: str) -> Optional[tuple[np.ndarray, bool]]:
        arr = self.diag.decode(conv.image_msg_to_array, msg, what)
        return None if arr is None else layouts.matcher_input(arr, msg.encoding)

    def _on_target_image(self, msg: Image) -> None:
        if (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.width,
                msg.height) in self._echoes:
            return  # our own republished target
        self._take_target(self._decode(msg, 'target_images'), msg.header)

    def _on_compressed_target(self, msg: CompressedImage) -> None:
        self._take_target(self.diag.decode(conv.compressed_msg_to_array, msg,
                                           'target_images'), msg.header, 'compressed ')

    def _take_target(self, dec: Optional[tuple[np.ndarray, bool]], header: Header,
                     kind: str = '') -> None:
        if dec is None:
            return
        try:
            self._set_target(dec[0], dec[1], f'topic {kind}target/image',
                             conv.stamp_to_sec(header.stamp))
        except ValueError as exc:
            self.diag.count('target_rejected')
            self.get_logger().error(f'target image rejected: {exc}')

    def _on_capture(self, request: Trigger.Request, response: Trigger.Response
                    ) -> Trigger.Response:
        if self.last_image is None:
            response.success, response.message = False, trigger_message('no image received yet')
            return response
        img, rgb, stamp = self.last_image
        try:
            n = self._set_target(img, rgb, 'capture_target', stamp)
        except ValueError as exc:
            response.success, response.message = False, trigger_message(str(exc))
            return response
        # the stamp lets a caller check that the target is an image taken after some event
        response.success = True
        response.message = trigger_message(f'target from image stamp {stamp:.9f} ({n} features)',
                                           image_stamp_s=stamp, features=int(n))
        return response

    def _rebuild(self, flat: dict) -> None:
        cfg = params.build('matcher', flat)
        self.matcher = FeatureMatcher(cfg)
        if self._target_image is not None:
            self.matcher.set_target(*self._target_image)

    # -- current images -------------------------------------------------------------------
    def _on_image(self, msg: Image) -> None:
        self._match(self._decode(msg, 'images'), msg.header)

    def _on_compressed(self, msg: CompressedImage) -> None:
        self._match(self.diag.decode(conv.compressed_msg_to_array, msg, 'images'), msg.header)

    def _match(self, dec: Optional[tuple[np.ndarray, bool]], header: Header) -> None:
        if dec is None:
            return
        img, rgb = dec
        stamp = conv.stamp_to_sec(header.stamp)
        if self.last_image is not None and stamp < self.last_image[2]:
            # time went back (a bag replayed again, a camera restarted): not one sequence,
            # so the next match detects instead of tracking from an unrelated frame
            self.matcher.reset_tracking()
        self.last_image = (img, rgb, stamp)
        self.diag.count('images')
        if not self.matcher.has_target:
            self.diag.count('images_without_target')
            self.get_logger().warn('no target image yet (target_image_path, target/image or '
                                   'capture_target): publishing empty matches',
                                   throttle_duration_sec=LOG_THROTTLE_S)
            z = np.zeros((0, 2), np.float32)
            self.pub.publish(conv.matches_to_msg(header, z, z))
            return
        try:
            m = self.matcher.match(img, rgb)
        except ValueError as exc:
            self.diag.count('rejected_images')
            self.get_logger().error(f'image rejected: {exc}',
                                    throttle_duration_sec=LOG_THROTTLE_S)
            return
        self.diag.set_value('last_matches', len(m))
        if m.tracked:
            self.diag.count('tracked_images')
        self.pub.publish(conv.matches_to_msg(header, m.current_px, m.target_px, m.score))


def main(args: Optional[list[str]] = None) -> int:
    return run_node(MatcherNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
