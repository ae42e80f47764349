"""What every part of ``twoview-servo bench`` shares: the recorded approach, the message
codecs, the camera rate, statistics and progress lines."""
from __future__ import annotations

import logging
import math
import os
import time
from typing import Any, Sequence

import cv2
import numpy as np

from ...processes import graph
from ...wire import layouts
from ...core.frames import Pose2D
from ...core.geometry_types import TwoViewGeometry

START = Pose2D(1.0, -3.0, 0.0)  # the recorded approach and the closed loops start here
CAMERA_HZ = 10.0
NODE_MODULES = {m: graph.NODE_OF_MODULE[m] for m in graph.SERVO_CHAIN}  # the nodes timed
DEFAULT_DOMAIN_ID = 183


def stats(values: Sequence[float]) -> dict[str, float]:
    """Median and p99 of ``values`` (NaN for none)."""
    a = np.asarray([v for v in values if math.isfinite(v)], float)
    if a.size == 0:
        return {'median': float('nan'), 'p99': float('nan')}
    return {'median': float(np.median(a)), 'p99': float(np.percentile(a, 99))}


def finite_or_none(x: Any) -> Any:
    """JSON without NaN: non-finite floats become null."""
    if isinstance(x, dict):
        return {k: finite_or_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite_or_none(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


class Log:
    """The bench's progress lines, through ``logging`` (``-q`` turns them off)."""

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet
        self.t0 = time.monotonic()
        self.logger = logging.getLogger('twoview_servo_ros.bench')

    def __call__(self, msg: str) -> None:
        if not self.quiet:
            self.logger.info(f'{time.monotonic() - self.t0:6.1f} s: {msg}')


def pin(cpus: set[int]) -> None:
    """Pin this process (and OpenCV's thread pool) to ``cpus``."""
    os.sched_setaffinity(0, cpus)
    cv2.setNumThreads(len(cpus))


def approach_poses(n: int, start: Pose2D = START, s_end: float = 0.97) -> list[Pose2D]:
    """``n`` poses of a smooth lane change from ``start`` (heading 0) to the target.

    ``x = x0 (1 - (3 s^2 - 2 s^3))``, ``z = z0 (1 - s)``, phi along the tangent (eq. 2:
    ``dx = -sin(phi) v``, ``dz = cos(phi) v``), for ``s`` evenly in ``[0, s_end]``.
    """
    out = []
    for s in np.linspace(0.0, s_end, max(n, 1)):
        x = start.x * (1.0 - (3 * s * s - 2 * s ** 3))
        z = start.z * (1.0 - s)
        dx = -start.x * 6.0 * s * (1.0 - s)
        dz = -start.z
        out.append(Pose2D(float(x), float(z), math.atan2(-dx, dz)))
    return out


class Codec:
    """The per-frame messages of the node chain, encoded and decoded as the nodes do."""

    def __init__(self) -> None:
        try:
            from std_msgs.msg import Header

            from ...nodes import conversions
        except ImportError:
            self.conv = None
            self.kind = 'layouts (rclpy absent)'
        else:
            self.conv = conversions
            self.header = Header(frame_id='camera_optical_frame')
            self.kind = 'rclpy messages'

    def image_msg(self, rgb: np.ndarray) -> Any:
        if self.conv is not None:
            return self.conv.array_to_image_msg(rgb, 'rgb8', self.header)
        return layouts.array_to_image_fields(rgb, 'rgb8')

    def image_array(self, msg: Any) -> np.ndarray:
        """Image message -> (H, W, 3) uint8 view, as the matcher node decodes it."""
        if self.conv is not None:
            return self.conv.image_msg_to_array(msg)
        f = msg
        return layouts.image_to_array(f['height'], f['width'], f['encoding'], f['step'],
                                      f['data'], bool(f['is_bigendian']))

    def matches(self, cur: np.ndarray, tgt: np.ndarray, score: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """Encode the matches as the matcher publishes them and decode them as the estimator."""
        if self.conv is not None:
            msg = self.conv.matches_to_msg(self.header, cur, tgt, score)
            c, t, _ = self.conv.matches_from_msg(msg)
            return c, t
        data, fields = layouts.matches_to_cloud_bytes(cur, tgt, score)
        n = len(data) // layouts.MATCHES_POINT_STEP
        c, t, _ = layouts.matches_from_cloud(fields, layouts.MATCHES_POINT_STEP, n, 1, data,
                                             False)
        return c, t

    def geometry(self, g: TwoViewGeometry) -> TwoViewGeometry:
        """Encode the geometry as the estimator publishes it and decode it as the controller."""
        if self.conv is not None:
            return self.conv.geometry_from_msg(self.conv.geometry_to_msg(g))
        a = layouts.geometry_to_array(g)
        return layouts.geometry_from_array(a, reason=g.reason)

    def twist(self, v: float, w: float) -> None:
        if self.conv is not None:
            self.conv.twist_to_msg(v, w, True, self.header)
