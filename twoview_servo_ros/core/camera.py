"""Pinhole camera: intrinsics, projection of paper-frame points, culling and pixel noise."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .frames import Pose2D, world_to_camera


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics in pixels; no skew, no distortion.

    ``cx, cy`` is the principal point in pixel coordinates (origin at the top-left pixel's
    corner convention of OpenCV). The control law works in coordinates centred on it.
    """

    alpha_x: float = 500.0
    alpha_y: float = 500.0
    cx: float = 320.0
    cy: float = 240.0
    width: int = 640
    height: int = 480

    def __post_init__(self) -> None:
        vals = (self.alpha_x, self.alpha_y, self.cx, self.cy)
        if not all(math.isfinite(v) for v in vals) or self.alpha_x <= 0 or self.alpha_y <= 0:
            raise ValueError(f'invalid intrinsics: alpha=({self.alpha_x}, {self.alpha_y}), '
                             f'principal point=({self.cx}, {self.cy})')
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f'invalid image size {self.width}x{self.height}')

    @classmethod
    def from_fov(cls, hfov_deg: float, width: int = 640, height: int = 480) -> 'PinholeCamera':
        """Square pixels, centred principal point, horizontal field of view in degrees."""
        a = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        return cls(a, a, width / 2.0, height / 2.0, width, height)

    @classmethod
    def from_K(cls, K: np.ndarray, width: int, height: int) -> 'PinholeCamera':
        K = np.asarray(K, float).reshape(3, 3)
        return cls(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]),
                   int(width), int(height))

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.alpha_x, 0.0, self.cx], [0.0, self.alpha_y, self.cy],
                         [0.0, 0.0, 1.0]])

    def perturbed(self, focal_scale: float = 1.0, principal_offset_px: float = 0.0
                  ) -> 'PinholeCamera':
        """The same camera with its focal length scaled and principal point shifted in x."""
        return PinholeCamera(self.alpha_x * focal_scale, self.alpha_y * focal_scale,
                             self.cx + principal_offset_px, self.cy, self.width, self.height)

    def centred(self, pixels: np.ndarray) -> np.ndarray:
        """Pixel coordinates (N, 2) -> coordinates centred at the principal point (N, 2)."""
        p = np.asarray(pixels, float).reshape(-1, 2)
        return p - np.array([self.cx, self.cy])

    def project(self, points_w: np.ndarray, pose: Pose2D, *, noise_px: float = 0.0,
                rng: np.random.Generator | None = None, min_depth: float = 0.05,
                cull: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Project paper-frame points (N, 3) into the camera at ``pose``.

        Returns ``(pixels, visible)``: pixels (N, 2) in image coordinates (NaN where the point
        is behind the camera) and a boolean mask (N,) of points in front of the camera and,
        when ``cull``, inside the image. Gaussian noise of ``noise_px`` is added to pixels.
        """
        Xc = world_to_camera(points_w, pose)
        z = Xc[:, 2]
        front = z > min_depth
        with np.errstate(divide='ignore', invalid='ignore'):
            u = self.alpha_x * Xc[:, 0] / z + self.cx
            w = self.alpha_y * Xc[:, 1] / z + self.cy
        pix = np.stack([u, w], axis=1)
        pix[~front] = np.nan
        if noise_px > 0.0:
            rng = rng if rng is not None else np.random.default_rng()
            pix = pix + rng.normal(0.0, noise_px, pix.shape)
        visible = front.copy()
        if cull:
            inside = ((pix[:, 0] >= 0) & (pix[:, 0] < self.width)
                      & (pix[:, 1] >= 0) & (pix[:, 1] < self.height))
            visible &= inside
        return pix, visible
