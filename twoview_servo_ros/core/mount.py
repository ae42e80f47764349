"""The camera's pose on the robot base (REP 103 / REP 105), and the virtual level camera.

``base_link`` has x forward, y left, z up, on the drive axle's midpoint at the floor. The
camera's *optical* frame has x right, y down, z forward. A URDF gives the camera as a
``camera_link`` (x forward, y left, z up like the base) at ``xyz`` with ``rpy`` (fixed axes:
roll about x, then pitch about y, then yaw about z, so ``R = Rz(yaw) Ry(pitch) Rx(roll)``;
a positive pitch tilts the camera down), and the optical frame below it by the fixed rotation
:data:`R_LINK_OPTICAL` (the ``camera_optical_joint`` of most URDFs, rpy ``(-pi/2, 0, -pi/2)``).

The paper's models (eq. 3, 7-9) assume the optical centre on the axle and the optical axis
level and forward. A known rotation is removed exactly: every matched point is mapped through
the pure-rotation homography ``K R K^-1`` (:func:`R_rectify`) into a *virtual* camera at the
same centre that is level and looks along the base's x axis. The centre's offset from the
axle remains; the controller's kinematics take it (``core.controllers``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .ranges import range_errors

#: Columns: the optical frame's x (right), y (down), z (forward) in camera_link coordinates.
R_LINK_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class MountConfig:
    """The optical centre in ``base_link`` (m) and camera_link's rotation (deg, URDF rpy).

    ``forward_m``, ``left_m``: the centre's offset from the axle midpoint, x forward and y
    left; ``height_m``: above the floor (the planar-motion models do not need it; the
    simulator does); ``roll_deg``, ``pitch_deg``, ``yaw_deg``: URDF rpy of camera_link, a
    positive pitch looking down. All zero (and any height): the paper's camera.
    """

    forward_m: float = 0.0
    left_m: float = 0.0
    height_m: float = 0.45
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    yaw_deg: float = 0.0

    def __post_init__(self) -> None:
        errs = range_errors('mount', self)
        if errs:
            raise ValueError('; '.join(errs))

    @property
    def offset(self) -> tuple[float, float]:
        """(forward_m, left_m): the optical centre's offset from the axle in the base plane."""
        return float(self.forward_m), float(self.left_m)

    @property
    def level(self) -> bool:
        """No rotation to remove: the camera already is the virtual one."""
        return self.roll_deg == 0.0 and self.pitch_deg == 0.0 and self.yaw_deg == 0.0


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF / REP 103 fixed-axis rpy (radians): ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return Rz @ Ry @ Rx


def R_base_link(mount: MountConfig) -> np.ndarray:
    """camera_link's axes in base_link (columns)."""
    return rpy_matrix(math.radians(mount.roll_deg), math.radians(mount.pitch_deg),
                      math.radians(mount.yaw_deg))


def R_base_optical(mount: MountConfig) -> np.ndarray:
    """The optical frame's axes (x right, y down, z forward) in base_link (columns)."""
    return R_base_link(mount) @ R_LINK_OPTICAL


def R_rectify(mount: MountConfig) -> np.ndarray:
    """Directions in the real optical frame -> the virtual level one (3, 3).

    The virtual camera is the one with no rotation (:data:`R_LINK_OPTICAL` under base_link),
    so a ray ``d`` of the real camera is ``R_LINK_OPTICAL^T R_base_optical d`` there; the
    pixel map is ``K R K^-1`` (OpenCV's ``undistortPoints`` takes it as its ``R``).
    """
    return R_LINK_OPTICAL.T @ R_base_optical(mount)
