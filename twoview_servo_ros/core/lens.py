"""Lens distortion as ``sensor_msgs/CameraInfo`` states it, and the rectified pinhole points.

``camera_info`` carries ``distortion_model`` and ``d``; ROS's models map onto OpenCV's:

- ``plumb_bob``: OpenCV's standard model with 5 coefficients ``(k1, k2, p1, p2, k3)``;
- ``rational_polynomial``: the same with 8 ``(k1, k2, p1, p2, k3, k4, k5, k6)``;
- ``equidistant``: OpenCV's fisheye model with 4 ``(k1, k2, k3, k4)``.

An empty model, or coefficients that are all zero, is a pinhole without distortion. Only the
matched *points* are undistorted (OpenCV ``undistortPoints`` / ``fisheye.undistortPoints``),
never whole images: a few hundred points a frame instead of every pixel.

:class:`Optics` joins the lens with the mount's rotation (``core.mount.R_rectify``): raw pixels
of the real camera -> pixels of the virtual level pinhole camera with the same ``K``, where the
paper's planar-motion models hold (eq. 3, 7-9).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import cv2
import numpy as np

#: distortion_model -> the coefficient counts it takes (ROS camera_info, OpenCV)
LENS_MODELS: dict[str, tuple[int, ...]] = {
    '': (0,), 'plumb_bob': (5,), 'rational_polynomial': (8,), 'equidistant': (4,)}

# undistortPoints' iterative inversion: enough iterations for a 120 deg lens's border
_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)


class LensError(ValueError):
    """A distortion model or coefficients that cannot be used (the message names them)."""


@dataclass(frozen=True)
class Lens:
    """``model`` (a key of :data:`LENS_MODELS`) and its coefficients ``d``."""

    model: str = ''
    d: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, 'd', tuple(float(v) for v in self.d))
        err = lens_error(self.model, self.d)
        if err:
            raise LensError(err)

    @classmethod
    def from_camera_info(cls, model: str, d: Sequence[float]) -> 'Lens':
        """From ``camera_info``'s fields; an all-zero ``d`` of the standard models is no
        distortion (many drivers publish ``plumb_bob`` with five zeros for a rectified
        image). ``equidistant`` with zeros is still a fisheye (r = f theta, not f tan theta).
        """
        d = tuple(float(v) for v in d)
        if model == 'equidistant' and d and all(v == 0.0 for v in d):
            return cls(model, (0.0,) * 4)
        if all(v == 0.0 for v in d) and model in LENS_MODELS:
            return cls()
        return cls(model, d)

    @property
    def identity(self) -> bool:
        """A pinhole: no model, or a standard model whose coefficients are all zero."""
        if self.fisheye:
            return False
        return not self.d or all(v == 0.0 for v in self.d)

    @property
    def fisheye(self) -> bool:
        return self.model == 'equidistant'


def lens_error(model: str, d: Sequence[float]) -> str:
    """Why ``(model, d)`` is refused, or '' when it is fine."""
    if model not in LENS_MODELS:
        return (f'unknown distortion_model {model!r}: expected one of '
                f'{", ".join(repr(m) for m in LENS_MODELS)}')
    try:
        vals = [float(v) for v in d]
    except (TypeError, ValueError):
        return f'distortion coefficients d must be numbers, got {d!r}'
    if not all(math.isfinite(v) for v in vals):
        return f'distortion coefficients d must be finite, got {vals}'
    counts = LENS_MODELS[model]
    if vals and all(v == 0.0 for v in vals) and (model != 'equidistant' or len(vals) == 4):
        return ''  # all zero: no distortion, whatever the count (a fisheye's needs four)
    if len(vals) not in counts:
        want = ' or '.join(str(c) for c in counts)
        return (f'distortion_model {model!r} takes {want} coefficients in d, got '
                f'{len(vals)}')
    return ''


def _pts(px: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(px, np.float64).reshape(-1, 1, 2))


def undistort_points(px: np.ndarray, K: np.ndarray, lens: Lens,
                     R: Optional[np.ndarray] = None,
                     P: Optional[np.ndarray] = None) -> np.ndarray:
    """Distorted pixels (N, 2) of camera ``K`` -> pinhole pixels of camera ``P`` (default
    ``K``), the rays turned by ``R`` (default none): OpenCV's ``undistortPoints`` semantics.
    A ray that ``R`` turns behind the new camera comes out NaN."""
    K = np.asarray(K, np.float64)
    P = K if P is None else np.asarray(P, np.float64)
    p = np.asarray(px, np.float64).reshape(-1, 2)
    if p.shape[0] == 0:
        return p.copy()
    if lens.identity:  # the pinhole: K^-1, R, P in closed form
        n = np.linalg.solve(K, np.vstack([p.T, np.ones(len(p))]))
    elif lens.fisheye:
        u = cv2.fisheye.undistortPoints(_pts(p), K, np.array(lens.d), criteria=_CRITERIA)
        n = np.vstack([u.reshape(-1, 2).T, np.ones(len(p))])
    else:
        u = cv2.undistortPoints(_pts(p), K, np.array(lens.d), criteria=_CRITERIA)
        n = np.vstack([u.reshape(-1, 2).T, np.ones(len(p))])
    if R is not None:
        n = np.asarray(R, np.float64) @ n
    with np.errstate(divide='ignore', invalid='ignore'):
        q = P @ n
        out = (q[:2] / q[2]).T
    out[q[2] <= 1e-9] = np.nan
    return out


def distort_points(px: np.ndarray, K: np.ndarray, lens: Lens,
                   K_src: Optional[np.ndarray] = None) -> np.ndarray:
    """Pinhole pixels (N, 2) of camera ``K_src`` (default ``K``) -> distorted pixels of ``K``:
    the inverse of :func:`undistort_points` without ``R`` (OpenCV's projection)."""
    K = np.asarray(K, np.float64)
    K_src = K if K_src is None else np.asarray(K_src, np.float64)
    p = np.asarray(px, np.float64).reshape(-1, 2)
    if p.shape[0] == 0:
        return p.copy()
    rays = np.linalg.solve(K_src, np.vstack([p.T, np.ones(len(p))])).T
    if lens.identity:
        q = rays @ K.T
        return q[:, :2] / q[:, 2:3]
    obj = np.ascontiguousarray(rays.reshape(-1, 1, 3))
    zero = np.zeros(3)
    if lens.fisheye:
        out, _ = cv2.fisheye.projectPoints(obj, zero, zero, K, np.array(lens.d))
    else:
        out, _ = cv2.projectPoints(obj, zero, zero, K, np.array(lens.d))
    return out.reshape(-1, 2)


def focal_for_hfov(hfov_deg: float, width: int, lens: Lens) -> float:
    """The focal length (px) that puts the horizontal border of a ``width``-pixel image at
    half the field of view ``hfov_deg`` through ``lens`` (its radial terms: on the
    horizontal axis the tangential ones vanish with y = 0 ... to first order, and are
    ignored here)."""
    half = math.radians(hfov_deg) / 2.0
    d = list(lens.d) + [0.0] * 8
    if lens.identity:
        r = math.tan(half)
    elif lens.fisheye:
        k1, k2, k3, k4 = d[:4]
        t2 = half * half
        r = half * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
    else:
        k1, k2, _, _, k3, k4, k5, k6 = d[:8]
        r2 = math.tan(half) ** 2
        num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
        r = math.tan(half) * num / den
    if not r > 0.0:
        raise LensError(f'the lens {lens} folds the border of a {hfov_deg} deg field of view '
                        'back onto the image')
    return (width / 2.0) / r


@dataclass(frozen=True)
class Optics:
    """Raw pixels of the real camera -> pixels of the virtual level pinhole camera.

    ``K``: the intrinsics (3, 3) of both (the virtual camera keeps them, so ``alpha_x`` means
    the same to the controller); ``lens``: the real camera's distortion; ``R``: real ->
    virtual rays (``core.mount.R_rectify``), None when the camera is level.
    """

    K: np.ndarray
    lens: Lens = Lens()
    R: Optional[np.ndarray] = None

    @property
    def identity(self) -> bool:
        return self.lens.identity and (self.R is None or np.array_equal(self.R, np.eye(3)))

    def rectify(self, px: np.ndarray) -> np.ndarray:
        """(N, 2) raw pixels -> (N, 2) virtual pinhole pixels (NaN where the ray turns behind
        the virtual camera). The identity leaves them as they are, bit for bit."""
        if self.identity:
            return np.asarray(px, np.float64).reshape(-1, 2)
        return undistort_points(px, self.K, self.lens, self.R, self.K)


def optics_for(K: np.ndarray, lens: Lens = Lens(), mount=None) -> Optics:
    """The :class:`Optics` of a camera with intrinsics ``K`` (3, 3) and ``lens``, mounted on
    the base as ``mount`` (``core.mount.MountConfig``; None: level)."""
    from .mount import R_rectify  # mount imports nothing of this module's
    R = None if mount is None or mount.level else R_rectify(mount)
    return Optics(np.asarray(K, np.float64), lens, R)
