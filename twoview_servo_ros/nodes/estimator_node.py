"""``model_estimator``: matches -> F, H, epipoles and their health (two_view/geometry).

Subscribes ``two_view/matches`` (drop-oldest) and ``camera/camera_info``; publishes
``two_view/geometry`` (Float64MultiArray, ``layouts`` geometry layout v1) whose stamp field is
the source image's stamp (the matches' header). Intrinsics and the lens come from camera_info
when it is published, from the ``camera.alpha_x / alpha_y / cx / cy / width / height`` and
``camera.distortion_model / d`` parameters until then; a camera_info that changes applies from
the next frame, and is logged. Estimator settings are the ``estimator.*`` parameters of the
params YAML, the camera's pose on the base the ``mount.*`` ones.

``two_view/matches`` carries RAW pixels (as the camera delivered them); this node undistorts
them and rotates them into the virtual level camera (``core.lens.Optics``) before F and H,
so ``two_view/geometry`` is in the virtual camera's centred pixels. A lens it cannot use (an
unknown ``distortion_model``, a wrong coefficient count), from camera_info or parameters, is
refused by name: the diagnostics say ERROR, and every frame's geometry is invalid with that
reason until a good camera_info arrives, so the controller never drives on it.

Every well-formed matches message yields one geometry message, valid or not (the reason is
in the layout), so the controller always sees each frame; a malformed cloud is logged,
counted and dropped.

Debug image (``two_view/debug_image``, rgb8, current | target side by side, drawn by
``core.debug_view``): only while it has a subscriber (checked at each frame) does the node
subscribe ``camera/image_raw`` (``camera/image_raw/compressed`` with ``image_transport:
compressed``, as the matcher), ``target/image`` (latched: the matcher republishes the target
it was taught) and ``servo/state`` (delta, phase), and it draws at most
``debug_image_max_hz`` frames a second of image time (0: never). With no subscriber those
subscriptions are destroyed again, so the debug image costs nothing.
"""
from __future__ import annotations

from typing import Optional

from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2
from std_msgs.msg import Float64MultiArray

from ..wire import layouts
from ..core import params, schema
from ..core.camera import PinholeCamera
from ..core.debug_view import draw_debug_image
from ..core.estimation import TwoViewEstimator
from ..core.geometry_types import TwoViewGeometry
from ..core.lens import Lens, LensError, optics_for
from . import conversions as conv
from .common import (Diagnostics, SectionParams, declare_node_params, latest_only_qos,
                     run_node, transient_local_qos)

DEBUG_IMAGES_KEPT = 4  # current images kept to pair with their matches (by stamp)


def fallback_camera(own: dict) -> PinholeCamera:
    """The ``camera.*`` fallback intrinsics (used until camera_info arrives) from the node's
    declared parameters."""
    return PinholeCamera(float(own['camera.alpha_x']), float(own['camera.alpha_y']),
                         float(own['camera.cx']), float(own['camera.cy']),
                         int(own['camera.width']), int(own['camera.height']))


class EstimatorNode(Node):
    """Thin shell over ``core.estimation.TwoViewEstimator``."""

    def __init__(self, **kwargs) -> None:
        super().__init__('model_estimator', **kwargs)
        self.params = SectionParams(self, ['estimator', 'mount'], on_change=self._on_params)
        own = declare_node_params(self, schema.ESTIMATOR)
        self.camera = fallback_camera(own)
        self.camera_from_info = False
        model = str(own['camera.distortion_model'])
        d = [float(v) for v in own['camera.d']]
        self.lens: Lens = Lens()
        self.lens_error = ''  # why the lens in force was refused ('' when it is in use)
        self.debug_max_hz = float(own['debug_image_max_hz'])
        # the debug image's camera input, as the matcher's: raw or compressed
        self.debug_transport = own['image_transport']
        self.diag = Diagnostics(self)
        self.debug = DebugView(self)
        self._set_lens(model, d, 'parameters')
        self.estimator = self._make_estimator(self.params.configs())
        self.pub = self.create_publisher(Float64MultiArray, 'two_view/geometry',
                                         latest_only_qos())
        self.create_subscription(PointCloud2, 'two_view/matches', self._on_matches,
                                 latest_only_qos())
        self.create_subscription(CameraInfo, 'camera/camera_info', self._on_info,
                                 latest_only_qos())
        if not self.lens_error:
            self.diag.set_state(Diagnostics.OK,
                                'waiting for matches (intrinsics from parameters)')

    def _make_estimator(self, configs: dict) -> TwoViewEstimator:
        return TwoViewEstimator(self.camera, configs['estimator'],
                                optics_for(self.camera.K, self.lens, configs['mount']))

    def _on_params(self, flat: dict) -> None:
        self.estimator = self._make_estimator(
            {'estimator': params.build('estimator', flat), 'mount': params.build('mount', flat)})

    def _set_lens(self, model: str, d: list, source: str) -> bool:
        """Use the lens ``(model, d)`` if it is one (True); else refuse it by name: ERROR on
        the diagnostics, and no geometry until a good one arrives."""
        try:
            lens = Lens.from_camera_info(model, d)
        except LensError as exc:
            err = f'{source}: {exc}'
            if err != self.lens_error:
                self.get_logger().error(f'lens refused, no geometry until a good camera_info: '
                                        f'{err}')
            self.lens_error = err
            self.diag.count('rejected_lens')
            self.diag.set_state(Diagnostics.ERROR, f'lens refused: {err}')
            return False
        if self.lens_error:
            self.diag.set_state(Diagnostics.OK, f'lens from {source}: {lens}')
        elif lens != self.lens:
            self.get_logger().info(f'lens from {source}: {lens}')
        self.lens, self.lens_error = lens, ''
        return True

    def _on_info(self, msg: CameraInfo) -> None:
        cam = self.diag.decode(conv.camera_info_to_camera, msg, 'camera_info')
        if cam is None:
            return
        lens_before = self.lens
        if not self._set_lens(str(msg.distortion_model), list(msg.d), 'camera_info'):
            return
        if cam != self.camera or not self.camera_from_info or self.lens != lens_before:
            self.get_logger().info(f'intrinsics from camera_info: {cam}')
            self.camera, self.camera_from_info = cam, True
            self.estimator = TwoViewEstimator(cam, self.estimator.config,
                                              optics_for(cam.K, self.lens,
                                                         self.params.configs()['mount']))

    def _on_matches(self, msg: PointCloud2) -> None:
        dec = self.diag.decode(conv.matches_from_msg, msg, 'matches')
        if dec is None:
            return
        cur, tgt, _ = dec
        stamp = conv.stamp_to_sec(msg.header.stamp)
        if self.lens_error:  # no model from a lens that cannot be used
            g = TwoViewGeometry(stamp=stamp, n_matches=len(cur),
                                reason=f'lens refused: {self.lens_error}')
        else:
            g = self.estimator(cur, tgt, stamp)
        self.diag.count('frames')
        if not (g.f_valid or g.h_valid):
            self.diag.count('frames_without_model')
        self.diag.set_value('last', f'{g.n_matches} matches, F {g.f_inliers} '
                            f'({"ok" if g.f_valid else "invalid"}), H {g.h_inliers} '
                            f'({"ok" if g.h_valid else "invalid"}) {g.reason}')
        self.pub.publish(conv.geometry_to_msg(g, stamp=msg.header.stamp))
        self.debug.frame(msg.header, cur, tgt, g)


class DebugView:
    """The estimator's ``two_view/debug_image``: subscribed inputs only while it is watched."""

    def __init__(self, node: EstimatorNode) -> None:
        self.node = node
        self.pub = node.create_publisher(Image, 'two_view/debug_image', latest_only_qos())
        self.subs: list = []
        self.images: dict[int, Image] = {}
        self.target: Optional[Image] = None
        self.state: Optional[dict] = None
        self.last_stamp = -float('inf')
        self.drawn = 0

    @property
    def watched(self) -> bool:
        return self.node.debug_max_hz > 0 and self.pub.get_subscription_count() > 0

    def _follow(self, on: bool) -> None:
        n = self.node
        if on and not self.subs:
            compressed = n.debug_transport == 'compressed'
            self.subs = [
                n.create_subscription(CompressedImage if compressed else Image,
                                      'camera/image_raw/compressed' if compressed
                                      else 'camera/image_raw', self._on_image,
                                      latest_only_qos()),
                n.create_subscription(Image, 'target/image', self._on_target,
                                      transient_local_qos()),
                n.create_subscription(Float64MultiArray, 'servo/state', self._on_state,
                                      latest_only_qos())]
        elif not on and self.subs:
            for sub in self.subs:
                n.destroy_subscription(sub)
            self.subs, self.images, self.target, self.state = [], {}, None, None

    def _on_image(self, msg: Image | CompressedImage) -> None:
        self.images[conv.header_stamp_ns(msg)] = msg
        while len(self.images) > DEBUG_IMAGES_KEPT:
            del self.images[min(self.images)]

    def _on_target(self, msg: Image) -> None:
        self.target = msg

    def _on_state(self, msg: Float64MultiArray) -> None:
        self.state = self.node.diag.decode(conv.state_from_msg, msg, 'servo_state')

    def frame(self, header, cur, tgt, g) -> None:
        """Draw the frame of ``header`` if watched, due, and its images are here."""
        watched = self.watched
        self._follow(watched)
        if not watched:
            return
        t = conv.stamp_to_sec(header.stamp)
        if t - self.last_stamp < 1.0 / self.node.debug_max_hz and t >= self.last_stamp:
            return
        img = self.images.get(conv.stamp_to_ns(header.stamp))
        if img is None or self.target is None:
            return
        d = self.node.diag
        if isinstance(img, CompressedImage):
            current = d.decode(conv.compressed_msg_to_array, img, 'debug_images')
        else:
            current = d.decode(conv.image_msg_to_array, img, 'debug_images')
            current = None if current is None else layouts.matcher_input(current, img.encoding)
        target = d.decode(conv.image_msg_to_array, self.target, 'debug_targets')
        if current is None or target is None:
            return
        cur_img, rgb = current
        tgt_img, tgt_rgb = layouts.matcher_input(target, self.target.encoding)
        if tgt_rgb != rgb and tgt_img.ndim == 3:
            tgt_img = tgt_img[..., ::-1]
        st = self.state or {}
        out = draw_debug_image(cur_img, tgt_img, cur, tgt, g, self.node.camera,
                               int(st.get('delta', -1)), str(st.get('phase', '')), rgb)
        self.pub.publish(conv.array_to_image_msg(out, 'rgb8', header))
        self.last_stamp = t
        self.drawn += 1
        d.set_value('debug_images', self.drawn)


def main(args: Optional[list[str]] = None) -> int:
    return run_node(EstimatorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
