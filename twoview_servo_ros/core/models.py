"""Planar-motion two-view models: epipoles (eq. 3) and homography (eq. 7-9).

Signs follow ``core.frames``. The plane of eq. 7 is ``n^T X = -d_pi`` in the target camera
frame, with ``d_pi > 0``; a plane in front of the target camera, facing it, has ``n_z < 0``
and so ``d_pi / n_z < 0`` (the paper's Prop. 4.1 assumes ``n_z < 0``).
"""
from __future__ import annotations

import math

import numpy as np

from .frames import Pose2D, R_w_c


def epipoles(pose: Pose2D, alpha_x: float) -> tuple[float, float]:
    """(e_cx, e_tx) of eq. 3, centred pixels, for a robot at ``pose``; the target at the origin."""
    x, z, phi = pose
    psi = psi_principal(x, z)
    return alpha_x * math.tan(phi - psi), -alpha_x * math.tan(psi)


def psi_principal(x: float, z: float) -> float:
    """psi = -atan(x / z) on the principal branch (Fig. 1), so rho carries the sign of z."""
    if z == 0.0:
        return -math.copysign(math.pi / 2, x) if x else 0.0
    return -math.atan(x / z)


def homography(pose: Pose2D, n: np.ndarray, d_pi: float, alpha_x: float,
               alpha_y: float | None = None) -> np.ndarray:
    """H of eq. 7 (planar motion, eq. 8-9), centred pixels, ``p_current ~ H p_target``, h22 = 1.

    ``n`` (3,) is the unit normal of the plane ``n^T X = -d_pi`` in the target camera frame.
    """
    ay = alpha_x if alpha_y is None else alpha_y
    K = np.diag([alpha_x, ay, 1.0])
    Kinv = np.diag([1.0 / alpha_x, 1.0 / ay, 1.0])
    R = R_w_c(pose.phi).T  # eq. 8: R maps target-frame directions into the current camera
    c = np.array([pose.x, 0.0, pose.z])
    H = K @ R @ (np.eye(3) + np.outer(c, np.asarray(n, float)) / d_pi) @ Kinv
    return H / H[1, 1]


def homography_elements(pose: Pose2D, d_over_nz: float, alpha_x: float) -> tuple[float, float]:
    """(h13, h33) of eq. 9; they depend on the plane only through ``d_pi / n_z``."""
    x, z, phi = pose
    k = 1.0 / d_over_nz
    h13 = alpha_x * (math.sin(phi) + (x * math.cos(phi) + z * math.sin(phi)) * k)
    h33 = math.cos(phi) + (-x * math.sin(phi) + z * math.cos(phi)) * k
    return h13, h33


def fundamental(pose: Pose2D, alpha_x: float, alpha_y: float | None = None) -> np.ndarray:
    """F with ``p_current^T F p_target = 0`` (centred pixels), Frobenius-normalised."""
    ay = alpha_x if alpha_y is None else alpha_y
    Kinv = np.diag([1.0 / alpha_x, 1.0 / ay, 1.0])
    R = R_w_c(pose.phi).T
    t = -R @ np.array([pose.x, 0.0, pose.z])  # X_c = R X_t + t
    tx = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    F = Kinv.T @ tx @ R @ Kinv
    return F / np.linalg.norm(F)


def pose_from_homography(H: np.ndarray, alpha_x: float, d_over_nz: float = 1.0,
                         phi: float | None = None) -> tuple[float, float, float]:
    """(x, z, phi) of the robot from H under ``n_x = 0`` (plane facing the target camera).

    With ``n_x = 0``, eq. 9 gives ``h11 = cos(phi)`` and ``h31 = -sin(phi) / alpha_x``, and
    rotating ``(h13 / alpha_x - sin phi, h33 - cos phi)`` by ``phi`` gives ``(x, z) n_z / d_pi``;
    ``d_over_nz`` (the configured ``d_pi / n_z``) scales it to metres. With the default 1 the
    position is in units of ``d_pi / n_z``: its direction (psi) does not depend on the scale.
    ``phi`` given (e.g. from the epipoles) replaces the heading H implies.
    """
    H = np.asarray(H, float)
    if phi is None:
        phi = math.atan2(-alpha_x * H[2, 0], H[0, 0])
    c, s = math.cos(phi), math.sin(phi)
    a = H[0, 2] / alpha_x - s
    b = H[2, 2] - c
    u = c * a - s * b  # x n_z / d_pi
    w = s * a + c * b  # z n_z / d_pi
    return u * d_over_nz, w * d_over_nz, phi


def focal_evidence(H: np.ndarray, alpha_x: float) -> tuple[float, float]:
    """One frame's least-squares terms for the focal length from H under ``n_x = 0``.

    Eq. 9 gives ``h11 = cos(phi)`` (no focal length in it) and ``h31 = -sin(phi) / alpha_x``
    (the TRUE focal length), so ``q g^2 = 1 - h11^2`` with ``g = alpha_x h31`` for the
    configured ``alpha_x`` and ``q = (alpha_true / alpha_x)^2``. Returns ``(g^2 (1 - h11^2),
    g^4)``: summed over frames, their ratio is the least-squares ``q``. A frame weighs
    ``sin^4(phi)``: at ``phi = 0`` the focal length is not observable from H.
    """
    g = alpha_x * float(H[2, 0])
    return g * g * (1.0 - float(H[0, 0]) ** 2), g ** 4


def plane_tilt(H: np.ndarray, e_cx: float) -> tuple[float, float]:
    """How far H's plane is from eq. 9's, a plane facing the target camera (``n_x = 0``),
    from H and the current image's epipole ``e_cx`` (eq. 3), whatever the focal length.

    A plane's H is ``A + e_c v^T``: ``A = K R K^-1`` is the rotation about y
    (``A11 = A33 = cos(phi)``, ``A13 = alpha sin(phi)``, ``A31 = -sin(phi) / alpha``, so
    ``A11^2 - A13 A31 = 1``), ``e_c = (e_cx, 0, 1)``, and ``v`` is the plane's normal over
    its distance in pixels, so its ``v1`` is the plane's ``n_x`` term: ``h11 = A11 + e_cx v1``
    and ``h31 = A31 + v1``. Those two identities of A make ``v1`` linear in H's elements:
    ``v1 den = r`` with ``r = 1 - h11^2 + p h31``, ``p = h13 - e_cx (h33 - h11)`` and
    ``den = p - 2 e_cx h11 + e_cx^2 h31``. :func:`focal_evidence` reads ``h11`` as ``A11``
    and ``h31`` as ``A31``; returns the two shares that a tilt puts there:
    ``(v1 / h31, r / (1 - h11^2))``, the first that of ``h31``, the second that of the
    evidence ``1 - h11^2`` (it grows with ``e_cx v1``, the part in ``h11``). Both are 0 for a
    plane facing the target camera. ``den`` vanishes where ``e_cx = alpha tan(phi) / 2``:
    there the two views are symmetric about the baseline and no two-view test sees the tilt
    (nor the focal length, without eq. 9); the first share is then NaN or large. NaN also
    where ``h11^2 >= 1`` or ``h31 = 0``.
    """
    H = np.asarray(H, float)
    h11, h13, h31, h33 = float(H[0, 0]), float(H[0, 2]), float(H[2, 0]), float(H[2, 2])
    e = float(e_cx)
    s2 = 1.0 - h11 * h11
    p = h13 - e * (h33 - h11)  # A13 + e_cx^2 v1
    r = s2 + p * h31
    den = p - 2.0 * e * h11 + e * e * h31
    if not (math.isfinite(r) and math.isfinite(den) and s2 > 0.0 and h31 != 0.0):
        return math.nan, math.nan
    return (r / den / h31 if den != 0.0 else math.nan), r / s2


def psi_phi_from_homography(H: np.ndarray, alpha_x: float) -> tuple[float, float]:
    """(psi, phi) from H under ``n_x = 0`` (see :func:`pose_from_homography`): the ratio
    ``x / z`` does not depend on the unknown scale. Used for psi(t) of eq. 10 when the
    epipoles are not available.
    """
    u, w, phi = pose_from_homography(H, alpha_x)
    return psi_principal(u, w), phi
