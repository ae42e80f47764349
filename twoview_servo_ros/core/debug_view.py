"""The debug image: what the servo sees, current and target side by side.

:func:`draw_debug_image` is pure (numpy + cv2 drawing, no rclpy); the estimator node only
calls it while someone subscribes to ``two_view/debug_image``. It shows

- left the current image, right the target image (the same height; the target is resized
  when it differs), each at its own size, so the result is ``(H, 2 W, 3)`` rgb8;
- every match as a dot in both images and a line from the current dot to where the same
  feature is in the target image, coloured by its role: inlier of both F and H
  (``COLOURS['both']``), of H only, of F only, or an outlier;
- the epipoles ``e_cx`` (current, left) and ``e_tx`` (target, right) as vertical marks on the
  horizon row (planar motion: the epipoles lie on it), clamped to the border with an arrow
  when they fall outside the image;
- a text band: the active model ``delta`` (0 epipolar, 1 homography, -1 none), the phase,
  the match and inlier counts, which models are valid, and the reason when none is.
"""
from __future__ import annotations

from typing import Optional

import cv2
import numpy as np

from .camera import PinholeCamera
from .geometry_types import TwoViewGeometry

COLOURS = {'both': (255, 220, 0), 'h': (0, 220, 0), 'f': (0, 160, 255),
           'outlier': (230, 40, 40), 'epipole': (255, 0, 255), 'text': (255, 255, 255)}
MODEL_NAMES = {-1: 'none', 0: 'epipolar (F)', 1: 'homography (H)'}


def _rgb(img: np.ndarray) -> np.ndarray:
    a = np.asarray(img)
    if a.ndim == 2:
        return cv2.cvtColor(a, cv2.COLOR_GRAY2RGB)
    if a.ndim == 3 and a.shape[2] == 3:
        return np.ascontiguousarray(a)
    if a.ndim == 3 and a.shape[2] == 4:
        return cv2.cvtColor(a, cv2.COLOR_RGBA2RGB)
    raise ValueError(f'expected an (H, W), (H, W, 3) or (H, W, 4) image, got {a.shape}')


def _mask(mask: Optional[np.ndarray], n: int) -> np.ndarray:
    if mask is None or len(mask) != n:
        return np.zeros(n, bool)
    return np.asarray(mask, bool)


def _epipole(canvas: np.ndarray, x0: int, w: int, x: float, y: int) -> None:
    if not np.isfinite(x):
        return
    col = COLOURS['epipole']
    xi = int(round(min(max(x, 0.0), w - 1.0)))
    if 0.0 <= x <= w - 1.0:
        cv2.line(canvas, (x0 + xi, y - 25), (x0 + xi, y + 25), col, 2)
        cv2.circle(canvas, (x0 + xi, y), 6, col, 2)
    else:  # outside the image: an arrow at the border pointing to it
        d = -1 if x < 0 else 1
        tip = (x0 + xi, y)
        cv2.arrowedLine(canvas, (tip[0] - 30 * d, y), tip, col, 2, tipLength=0.4)


def draw_debug_image(current: np.ndarray, target: np.ndarray, current_px: np.ndarray,
                     target_px: np.ndarray, g: Optional[TwoViewGeometry],
                     camera: PinholeCamera, delta: int = -1, phase: str = '',
                     rgb: bool = True) -> np.ndarray:
    """The debug image, (H, 2 W, 3) uint8 RGB, H x W the current image's size.

    ``current``, ``target``: the images (H, W[, C]) uint8, in RGB order when ``rgb``, else
    BGR. ``current_px``, ``target_px`` (N, 2): the matches in OpenCV pixels (not centred).
    ``g``: the geometry of these matches (its inlier masks colour them; None: matches only).
    ``camera``: the principal point places the epipoles (``e_cx`` is centred).
    ``delta``, ``phase``: the controller's active model and phase (servo/state).
    """
    cur = _rgb(current)
    tgt = _rgb(target)
    if not rgb:
        cur, tgt = cur[..., ::-1], tgt[..., ::-1]
    h, w = cur.shape[:2]
    sx = sy = 1.0
    if tgt.shape[:2] != (h, w):
        sx, sy = w / tgt.shape[1], h / tgt.shape[0]
        tgt = cv2.resize(tgt, (w, h), interpolation=cv2.INTER_AREA)
    canvas = np.ascontiguousarray(np.concatenate([cur, tgt], axis=1))
    cp = np.asarray(current_px, float).reshape(-1, 2)
    tp = np.asarray(target_px, float).reshape(-1, 2) * (sx, sy) + (w, 0)
    n = min(len(cp), len(tp))
    fm = _mask(None if g is None else g.f_inlier_mask, n)
    hm = _mask(None if g is None else g.h_inlier_mask, n)
    roles = {'both': fm & hm, 'h': hm & ~fm, 'f': fm & ~hm, 'outlier': ~(fm | hm)}
    ci = np.rint(cp[:n]).astype(np.int32)
    ti = np.rint(tp[:n]).astype(np.int32)
    # outliers first, so the inliers are drawn on top; one polylines call per role (the
    # per-match Python loop and anti-aliased lines cost ~50 ms a frame with 400 matches)
    for role in ('outlier', 'f', 'h', 'both'):
        sel = roles[role]
        if not sel.any():
            continue
        col = COLOURS[role]
        if role != 'outlier':
            cv2.polylines(canvas, list(np.stack([ci[sel], ti[sel]], axis=1)), False, col, 1)
        for x, y in np.concatenate([ci[sel], ti[sel]]).tolist():
            cv2.circle(canvas, (x, y), 3, col, -1)
    if g is not None:
        y = int(round(min(max(camera.cy, 0.0), h - 1.0)))
        _epipole(canvas, 0, w, camera.cx + g.e_cx, y)
        _epipole(canvas, w, w, (camera.cx + g.e_tx) * sx, y)
    lines = [f'model {MODEL_NAMES.get(int(delta), str(delta))}  (delta {int(delta):+d})  '
             f'phase {phase or "?"}']
    if g is not None:
        lines.append(f'{g.n_matches} matches  F {g.f_inliers} {"ok" if g.f_valid else "--"}  '
                     f'H {g.h_inliers} {"ok" if g.h_valid else "--"}')
        if g.reason:
            lines.append(g.reason[:110])
    band = 18 * len(lines) + 6
    canvas[:band] = (canvas[:band] * 0.35).astype(np.uint8)
    for k, text in enumerate(lines):
        cv2.putText(canvas, text, (6, 18 * k + 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    COLOURS['text'], 1, cv2.LINE_AA)
    legend = [('F+H', 'both'), ('H', 'h'), ('F', 'f'), ('out', 'outlier')]
    x = w + 6
    for label, role in legend:
        cv2.circle(canvas, (x + 5, h - 12), 5, COLOURS[role], -1)
        cv2.putText(canvas, label, (x + 14, h - 7), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    COLOURS['text'], 1, cv2.LINE_AA)
        x += 24 + 10 * len(label)
    return canvas
