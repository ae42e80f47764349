"""Frame conventions: the one place where the paper frame and the ROS frame meet.

Paper frame (Fig. 1): the target camera sits at the origin; ``x`` is lateral (the target
camera's image-x direction, to the right), ``z`` is along the target's optical axis, ``phi`` is
the robot heading, positive when turned left. Kinematics (eq. 2):
``dx = -sin(phi) v``, ``dz = cos(phi) v``, ``dphi = w``.

The paper frame's y axis points down (camera convention), so a left turn (counter-clockwise seen
from above) is a positive ``phi`` about that downward axis.

ROS world frame (REP 103), with the target pose at the origin: ``X = z``, ``Y = -x``,
``yaw = phi``. ``v`` is ``Twist.linear.x`` and ``w`` is ``Twist.angular.z``.

Camera optical frame: x right, y down, z forward.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


class Pose2D(NamedTuple):
    """Robot pose in the paper frame: metres and radians."""

    x: float
    z: float
    phi: float


def wrap_angle(a: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a))


def paper_to_ros(pose: Pose2D) -> tuple[float, float, float]:
    """Paper pose (x, z, phi) -> ROS planar pose (X, Y, yaw) with the target at the origin."""
    return pose.z, -pose.x, pose.phi


def ros_to_paper(X: float, Y: float, yaw: float) -> Pose2D:
    """ROS planar pose (X, Y, yaw) -> paper pose (x, z, phi)."""
    return Pose2D(-Y, X, wrap_angle(yaw))


def R_w_c(phi: float) -> np.ndarray:
    """Rotation of the camera at heading ``phi`` in the paper frame, shape (3, 3).

    Columns are the camera axes expressed in the paper frame: x_c = (cos, 0, sin),
    y_c = (0, 1, 0), z_c = (-sin, 0, cos), so the optical axis is the heading of eq. 2.
    The paper's ``R`` of eq. 8 is its transpose, ``R_c_w``.
    """
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def world_to_camera(points_w: np.ndarray, pose: Pose2D, height: float = 0.0) -> np.ndarray:
    """Express points of the paper frame, shape (N, 3), in the camera frame of ``pose``.

    ``height`` is the camera's height above the target camera's (the paper assumes both images
    are taken with the same camera, so the default 0 is the planar-motion case).
    """
    C = np.array([pose.x, -height, pose.z])
    return (np.asarray(points_w, float) - C) @ R_w_c(pose.phi)


def unicycle_step(pose: Pose2D, v: float, w: float, dt: float) -> Pose2D:
    """Integrate eq. 2 exactly over ``dt`` for constant (v, w)."""
    x, z, phi = pose
    # d/dt x = -sin(phi) v: x1 = x + (v / w) (cos phi1 - cos phi), written as the chord
    # v dt sinc(w dt / 2) along the mid heading, which is exact for every w and has no
    # cancellation for small |w| (v / w times a difference of near-equal cosines loses
    # precision there)
    half = 0.5 * w * dt
    chord = v * dt * (math.sin(half) / half if abs(half) > 1e-12 else 1.0)
    mid = phi + half
    return Pose2D(x - math.sin(mid) * chord, z + math.cos(mid) * chord,
                  wrap_angle(phi + w * dt))
