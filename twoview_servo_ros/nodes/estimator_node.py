"""``model_estimator``: matches -> F, H, epipoles and their health (two_view/geometry).

Subscribes ``two_view/matches`` (drop-oldest) and ``camera/camera_info``; publishes
``two_view/geometry`` (Float64MultiArray, ``layouts`` geometry layout v1) whose stamp field is
the source image's stamp (the matches' header). Intrinsics come from camera_info when it is
published, from the ``camera.alpha_x / alpha_y / cx / cy / width / height`` parameters until
then. Estimator settings are the ``estimator.*`` parameters of the params YAML.

Every well-formed matches message yields one geometry message, valid or not (the reason is
in the layout), so the controller always sees each frame; a malformed cloud is logged,
counted and dropped.
"""
from __future__ import annotations

from typing import Optional

from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, PointCloud2
from std_msgs.msg import Float64MultiArray

from ..core import params
from ..core.camera import PinholeCamera
from ..core.estimation import TwoViewEstimator
from . import conversions as conv
from .common import (Diagnostics, SectionParams, declare_with_descriptor, latest_only_qos,
                     run_node)

_DEFAULT_CAMERA = PinholeCamera()


def declare_camera_params(node: Node) -> PinholeCamera:
    """The ``camera.*`` fallback intrinsics (used until camera_info arrives)."""
    vals = {}
    for name, unit in (('alpha_x', 'px'), ('alpha_y', 'px'), ('cx', 'px'), ('cy', 'px'),
                       ('width', 'px'), ('height', 'px')):
        vals[name] = declare_with_descriptor(
            node, f'camera.{name}', getattr(_DEFAULT_CAMERA, name),
            f'fallback intrinsics ({unit}) used until camera/camera_info is received')
    return PinholeCamera(float(vals['alpha_x']), float(vals['alpha_y']), float(vals['cx']),
                         float(vals['cy']), int(vals['width']), int(vals['height']))


class EstimatorNode(Node):
    """Thin shell over ``core.estimation.TwoViewEstimator``."""

    def __init__(self, **kwargs) -> None:
        super().__init__('model_estimator', **kwargs)
        self.params = SectionParams(self, ['estimator'], on_change=self._on_params)
        self.camera = declare_camera_params(self)
        self.camera_from_info = False
        self.diag = Diagnostics(self)
        self.estimator = TwoViewEstimator(self.camera, self.params.configs()['estimator'])
        self.pub = self.create_publisher(Float64MultiArray, 'two_view/geometry',
                                         latest_only_qos())
        self.create_subscription(PointCloud2, 'two_view/matches', self._on_matches,
                                 latest_only_qos())
        self.create_subscription(CameraInfo, 'camera/camera_info', self._on_info,
                                 latest_only_qos())
        self.diag.set_state(Diagnostics.OK, 'waiting for matches (intrinsics from parameters)')

    def _on_params(self, flat: dict) -> None:
        self.estimator = TwoViewEstimator(self.camera, params.build('estimator', flat))

    def _on_info(self, msg: CameraInfo) -> None:
        cam = self.diag.decode(conv.camera_info_to_camera, msg, 'camera_info')
        if cam is None:
            return
        if cam != self.camera or not self.camera_from_info:
            self.get_logger().info(f'intrinsics from camera_info: {cam}')
            self.camera, self.camera_from_info = cam, True
            self.estimator = TwoViewEstimator(cam, self.estimator.config)

    def _on_matches(self, msg: PointCloud2) -> None:
        dec = self.diag.decode(conv.matches_from_msg, msg, 'matches')
        if dec is None:
            return
        cur, tgt, _ = dec
        stamp = conv.stamp_to_sec(msg.header.stamp)
        g = self.estimator(cur, tgt, stamp)
        self.diag.count('frames')
        if not (g.f_valid or g.h_valid):
            self.diag.count('frames_without_model')
        self.diag.set_value('last', f'{g.n_matches} matches, F {g.f_inliers} '
                            f'({"ok" if g.f_valid else "invalid"}), H {g.h_inliers} '
                            f'({"ok" if g.h_valid else "invalid"}) {g.reason}')
        self.pub.publish(conv.geometry_to_msg(g, stamp=msg.header.stamp))


def main(args: Optional[list[str]] = None) -> int:
    return run_node(EstimatorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
