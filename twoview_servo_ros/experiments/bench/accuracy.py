"""Accuracy of an estimate against the analytic planar-motion model (``core.models``): per
frame, per pipeline, on the frames common to two pipelines, and against the plane an
estimate fits (``fit_plane``)."""
from __future__ import annotations

import math
from typing import Any, Optional, Sequence

import numpy as np

from ...core import models
from ...core.camera import PinholeCamera
from ...core.frames import Pose2D
from ...core.geometry_types import TwoViewGeometry


def frame_errors(g: TwoViewGeometry, pose: Pose2D, camera: PinholeCamera,
                 d_over_nz: Optional[float]) -> dict[str, float]:
    """Absolute errors of the estimated outputs against the analytic model (NaN if invalid)."""
    e_cx, e_tx = models.epipoles(pose, camera.alpha_x)
    out = {'e_cx_px': math.nan, 'e_tx_px': math.nan, 'h13_px': math.nan, 'h33': math.nan}
    if g.f_valid:
        out['e_cx_px'] = abs(g.e_cx - e_cx)
        out['e_tx_px'] = abs(g.e_tx - e_tx)
    if g.h_valid and d_over_nz is not None:
        h13, h33 = models.homography_elements(pose, d_over_nz, camera.alpha_x)
        out['h13_px'] = abs(g.h13 - h13)
        out['h33'] = abs(g.h33 - h33)
    return out


def accuracy_summary(rows: list[dict], geoms: list[TwoViewGeometry]) -> dict[str, Any]:
    acc: dict[str, Any] = {}
    for key in ('e_cx_px', 'e_tx_px', 'h13_px', 'h33'):
        vals = [r[key] for r in rows if math.isfinite(r[key])]
        acc[f'{key}_median_abs_error'] = float(np.median(vals)) if vals else math.nan
    n = max(len(geoms), 1)
    acc['f_valid_fraction'] = sum(g.f_valid for g in geoms) / n
    acc['h_valid_fraction'] = sum(g.h_valid for g in geoms) / n
    acc['matches_median'] = float(np.median([g.n_matches for g in geoms])) if geoms else 0.0
    acc['f_inliers_median'] = float(np.median([g.f_inliers for g in geoms])) if geoms else 0.0
    acc['h_inliers_median'] = float(np.median([g.h_inliers for g in geoms])) if geoms else 0.0
    res = [g.f_residual_px for g in geoms if g.f_valid and math.isfinite(g.f_residual_px)]
    acc['f_residual_px_median'] = float(np.median(res)) if res else math.nan
    return acc


def fit_plane(geoms: Sequence[TwoViewGeometry], poses: Sequence[Pose2D], alpha_x: float
              ) -> float:
    """``d_pi / n_z`` of the plane a pipeline's H estimates fit over the run (NaN when no H
    is valid). Per frame with a valid H, eq. 9 gives ``k = n_z / d_pi`` by least squares
    from ``h13 / alpha - sin(phi) = (x cos(phi) + z sin(phi)) k`` and ``h33 - cos(phi) =
    (z cos(phi) - x sin(phi)) k``; the plane is the median of those (an odd frame does not
    move it). The estimator may lock on another plane than the scene's dominant wall (a box
    nearer the camera): the error against the plane it fits is its own accuracy, the error
    against the wall also counts which plane it chose."""
    ks = []
    for g, p in zip(geoms, poses):
        if not g.h_valid:
            continue
        a1 = p.x * math.cos(p.phi) + p.z * math.sin(p.phi)
        a2 = p.z * math.cos(p.phi) - p.x * math.sin(p.phi)
        b1 = g.h13 / alpha_x - math.sin(p.phi)
        b2 = g.h33 - math.cos(p.phi)
        den = a1 * a1 + a2 * a2
        if math.isfinite(b1) and math.isfinite(b2) and den > 1e-6:
            ks.append((a1 * b1 + a2 * b2) / den)
    k = float(np.median(ks)) if ks else math.nan
    return 1.0 / k if math.isfinite(k) and k != 0.0 else math.nan


ERROR_KEYS = ('e_cx_px', 'e_tx_px', 'h13_px', 'h33')


def accuracy_common(frames: dict[str, list[dict]], names: Sequence[str]) -> dict[str, Any]:
    """Median absolute errors of the pipelines ``names`` over the frames valid for all of
    them (per output: F-valid for the epipoles, H-valid for h13, h33), the keys of
    ``accuracy.ours``; the H errors also against each one's fitted plane (``*_fitted``)."""
    rows = [frames[n] for n in names]
    out: dict[str, Any] = {n: {} for n in names}
    for key in ERROR_KEYS + ('h13_px_fit', 'h33_fit'):
        both = [k for k in range(len(rows[0]))
                if all(math.isfinite(r[k][key]) for r in rows)]
        label = (key.replace('_fit', '') + '_fitted') if key.endswith('_fit') else key
        for n, r in zip(names, rows):
            vals = [r[k][key] for k in both]
            out[n][f'{label}_median_abs_error'] = float(np.median(vals)) if vals else math.nan
    out['common_frames'] = sum(all(r[k]['f_valid'] for r in rows) for k in range(len(rows[0])))
    out['common_frames_h'] = sum(all(r[k]['h_valid'] for r in rows)
                                 for k in range(len(rows[0])))
    return out
