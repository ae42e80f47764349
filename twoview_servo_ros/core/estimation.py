"""F and H from correspondences, with the quality scores the switching policy reads.

Coordinates handed to :func:`estimate` are pixels; they are centred at the principal point
once here, so every F, H and epipole downstream is in centred pixels (as in the control law).
Conventions: ``p_current^T F p_target = 0`` and ``p_current ~ H p_target`` (docs/design.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Sequence

import cv2
import numpy as np

from .camera import PinholeCamera
from .geometry_types import TwoViewGeometry
from .ranges import range_errors
from .timing import Hook, timed

OPENCV_METHODS = {
    'ransac': cv2.RANSAC,
    'lmeds': cv2.LMEDS,
    'magsac': cv2.USAC_MAGSAC,
    'usac_default': cv2.USAC_DEFAULT,
    'usac_accurate': cv2.USAC_ACCURATE,
    'usac_fast': cv2.USAC_FAST,
    'usac_prosac': cv2.USAC_PROSAC,
}
F_METHODS = ('planar',) + tuple(OPENCV_METHODS)
H_METHODS = ('planar',) + tuple(OPENCV_METHODS)


class DegenerateInputError(ValueError):
    """Correspondences that cannot define a model (collinear, coincident, non-finite)."""


@dataclass(frozen=True)
class EstimatorConfig:
    """Robust estimation settings (thresholds in pixels).

    ``f_method='planar'`` fits the planar-motion fundamental matrix (camera y axis along the
    rotation axis, no vertical translation: F = [[0, a, 0], [b, 0, c], [0, d, 0]]) with a
    3-point RANSAC; the OpenCV methods fit a general F. ``h_method='planar'`` fits the
    planar-motion homography of a vertical plane (H = [[h11, 0, h13], [0, 1, 0], [h31, 0, h33]],
    eq. 9 with a level camera) with a 2-point RANSAC: 4 unknowns instead of 8, so under the
    same pixel noise h13 and h33 are several times less noisy. Both planar models need the
    camera's y axis along the rotation axis (camera level, pitch 0); for a tilted camera pick
    one of the OpenCV methods.
    """

    f_method: str = 'planar'
    f_threshold_px: float = 1.5
    h_method: str = 'planar'
    h_threshold_px: float = 2.5
    confidence: float = 0.999
    max_iters: int = 1000
    min_matches: int = 12
    min_inliers: int = 10
    planar_ratio: float = 0.95
    h_prior_keep: float = 0.7
    seed: int = 0

    def __post_init__(self) -> None:
        if self.f_method not in F_METHODS:
            raise ValueError(f'f_method {self.f_method!r} not in {F_METHODS}')
        if self.h_method not in H_METHODS:
            raise ValueError(f'h_method {self.h_method!r} not in {H_METHODS}')
        errs = range_errors('estimator', self)  # the ranges: core/ranges.RANGES
        if errs:
            raise ValueError('; '.join(errs))


def _check_points(cur: np.ndarray, tgt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    cur = np.asarray(cur, np.float64).reshape(-1, 2)
    tgt = np.asarray(tgt, np.float64).reshape(-1, 2)
    if cur.shape != tgt.shape:
        raise ValueError(f'current and target point counts differ: {len(cur)} != {len(tgt)}')
    ok = np.isfinite(cur).all(axis=1) & np.isfinite(tgt).all(axis=1)
    return cur[ok], tgt[ok]


def _spread_ratio(p: np.ndarray) -> float:
    """Smallest over largest singular value of the centred point set (0 = collinear)."""
    q = p - p.mean(axis=0)
    s = np.linalg.svd(q, compute_uv=False)
    return float(s[-1] / s[0]) if s[0] > 0 else 0.0


def sampson_distance(F: np.ndarray, cur: np.ndarray, tgt: np.ndarray) -> np.ndarray:
    """First-order geometric distance (px) of each pair (N,) to ``p_c^T F p_t = 0``."""
    xt = np.column_stack([tgt, np.ones(len(tgt))])
    xc = np.column_stack([cur, np.ones(len(cur))])
    Fxt = xt @ F.T
    Ftxc = xc @ F
    num = np.einsum('ij,ij->i', xc, Fxt)
    den = Fxt[:, 0] ** 2 + Fxt[:, 1] ** 2 + Ftxc[:, 0] ** 2 + Ftxc[:, 1] ** 2
    with np.errstate(divide='ignore', invalid='ignore'):
        return np.abs(num) / np.sqrt(den)


def transfer_error(H: np.ndarray, cur: np.ndarray, tgt: np.ndarray) -> np.ndarray:
    """|H p_t - p_c| in px (N,); inf where H sends a point to infinity."""
    xt = np.column_stack([tgt, np.ones(len(tgt))]) @ H.T
    with np.errstate(divide='ignore', invalid='ignore'):
        proj = xt[:, :2] / xt[:, 2:3]
        err = np.linalg.norm(proj - cur, axis=1)
    err[~np.isfinite(err)] = np.inf
    return err


def _distinct_samples(rng: np.random.Generator, n: int, k: int, m: int) -> np.ndarray:
    """``m`` uniform samples (m, k) of ``k`` distinct indices in ``range(n)``, ``k <= n``.

    The j-th pick is uniform over the ``n - j`` indices not yet taken: a draw ``r`` is moved
    past every earlier pick at or below it, in increasing order. Vectorised over the samples
    (one ``rng.choice`` call per sample cost more than the model fits).
    """
    idx = np.empty((m, k), np.int64)
    for j in range(k):
        r = rng.integers(0, n - j, m)
        taken = np.sort(idx[:, :j], axis=1)
        for c in range(j):
            r = r + (r >= taken[:, c])
        idx[:, j] = r
    return idx


def _null_3x4(M: np.ndarray) -> np.ndarray:
    """Null vectors (m, 4) of a stack of 3x4 matrices (m, 3, 4): the signed 3x3 minors
    (the generalised cross product of the three rows); zero for a rank-deficient sample."""
    cols = ((1, 2, 3), (0, 2, 3), (0, 1, 3), (0, 1, 2))
    return np.stack([(-1) ** i * np.linalg.det(M[:, :, c]) for i, c in enumerate(cols)],
                    axis=1)


def _ransac(n: int, k: int, distances, threshold: float, max_iters: int, confidence: float,
            rng: np.random.Generator) -> tuple[np.ndarray, int]:
    """Batched RANSAC over minimal samples of ``k`` of ``n`` points.

    ``distances(idx)`` maps samples (m, k) to the pixel distance (m, n) of every point under
    each sample's model (inf where the sample gives none). The most inliers win, then the
    lowest truncated cost; the number of iterations adapts to the inlier fraction.
    Returns ``(inlier_mask, inlier_count)`` of the best sample.
    """
    best_mask, best_count, best_cost = np.zeros(n, bool), 0, np.inf
    batch = 64
    it = 0
    needed = max_iters
    while it < min(max_iters, needed):
        m = min(batch, max_iters - it)
        idx = _distinct_samples(rng, n, k, m)
        dist = distances(idx)
        inl = dist < threshold
        cnt = inl.sum(axis=1)
        cost = np.where(cnt > 0, np.minimum(dist, threshold).sum(axis=1), np.inf)
        # the first hypothesis with the most inliers, then the lowest truncated cost
        j = int(np.lexsort((np.arange(m), cost, -cnt))[0])
        if cnt[j] > best_count or (cnt[j] == best_count and cost[j] < best_cost):
            best_mask, best_count, best_cost = inl[j], int(cnt[j]), float(cost[j])
        it += m
        frac = best_count / n
        if 0.0 < frac < 1.0:
            needed = int(math.ceil(math.log(1 - confidence) / math.log(1 - frac ** k)))
        elif frac >= 1.0:
            break
    return best_mask, best_count


def _planar_rows(cur: np.ndarray, tgt: np.ndarray) -> np.ndarray:
    # p_c^T F p_t with F = [[0,a,0],[b,0,c],[0,d,0]] = a u_c v_t + b v_c u_t + c v_c + d v_t
    return np.column_stack([cur[:, 0] * tgt[:, 1], cur[:, 1] * tgt[:, 0], cur[:, 1], tgt[:, 1]])


def _planar_F(params: np.ndarray) -> np.ndarray:
    a, b, c, d = params
    return np.array([[0.0, a, 0.0], [b, 0.0, c], [0.0, d, 0.0]])


def fit_planar_fundamental(cur: np.ndarray, tgt: np.ndarray, threshold: float,
                           max_iters: int, confidence: float, rng: np.random.Generator
                           ) -> tuple[np.ndarray | None, np.ndarray]:
    """3-point RANSAC for the planar-motion F, then least squares on the inliers.

    Returns ``(F, inlier_mask)``; F is None when no hypothesis has enough support.
    """
    n = len(cur)
    if n < 3:
        return None, np.zeros(n, bool)
    # Scale rows for conditioning: u, v ~ 1 after dividing by the mean radius.
    s = max(float(np.sqrt((np.concatenate([cur, tgt]) ** 2).sum(axis=1).mean())), 1e-9)
    cs, ts = cur / s, tgt / s
    A = _planar_rows(cs, ts)
    xt = np.column_stack([ts, np.ones(n)])
    xc = np.column_stack([cs, np.ones(n)])

    def distances(idx: np.ndarray) -> np.ndarray:
        a, b, c, d = _null_3x4(A[idx]).T             # null vectors, (m,) each
        # Sampson distance of every point under every hypothesis at once, in closed form for
        # F = [[0, a, 0], [b, 0, c], [0, d, 0]]: F x_t and F^T x_c
        fx0 = a[:, None] * xt[None, :, 1]
        fx1 = b[:, None] * xt[None, :, 0] + c[:, None]
        fx2 = d[:, None] * xt[None, :, 1]
        ft0 = b[:, None] * xc[None, :, 1]
        ft1 = a[:, None] * xc[None, :, 0] + d[:, None]
        num = xc[None, :, 0] * fx0 + xc[None, :, 1] * fx1 + fx2
        den = fx0 ** 2 + fx1 ** 2 + ft0 ** 2 + ft1 ** 2
        with np.errstate(divide='ignore', invalid='ignore'):
            return np.abs(num) / np.sqrt(den) * s    # (m, n) pixels

    best_mask, best_count = _ransac(n, 3, distances, threshold, max_iters, confidence, rng)
    if best_count < 3:
        return None, best_mask
    mask = best_mask
    weights = np.ones(n)
    for _ in range(5):
        # Sampson-weighted least squares on the inliers: the algebraic residual divided by
        # its gradient norm is the geometric error to first order, so reweighting removes the
        # bias plain algebraic least squares has under pixel noise.
        _, _, vt = np.linalg.svd(A[mask] * weights[mask, None])
        F = _planar_F(vt[-1])
        d = sampson_distance(F, cs, ts) * s
        xt = np.column_stack([ts, np.ones(n)]) @ F.T
        xc = np.column_stack([cs, np.ones(n)]) @ F
        grad = np.sqrt(xt[:, 0] ** 2 + xt[:, 1] ** 2 + xc[:, 0] ** 2 + xc[:, 1] ** 2)
        weights = 1.0 / np.maximum(grad, 1e-12)
        new_mask = d < threshold
        if new_mask.sum() < 3:
            break
        mask = new_mask
    # back to unscaled pixel coordinates: p' = p / s  ->  F_px = S^T F S with S = diag(1/s)
    S = np.diag([1.0 / s, 1.0 / s, 1.0])
    # the row terms c v_c and d v_t carry one 1/s factor less than the bilinear terms
    F = S @ F @ S * s
    return F / np.linalg.norm(F), mask


def _planar_h_system(cur: np.ndarray, tgt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows (2N, 4) and right side (2N,) of the planar-motion homography, unknowns
    (h11, h13, h31, h33), with h22 = 1: for p_c ~ H p_t,
    ``u_c (h31 u_t + h33) - h11 u_t - h13 = 0`` and ``v_c (h31 u_t + h33) = v_t``."""
    ut, vt_ = tgt[:, 0], tgt[:, 1]
    uc, vc = cur[:, 0], cur[:, 1]
    z = np.zeros(len(cur))
    one = np.ones(len(cur))
    A = np.concatenate([np.column_stack([-ut, -one, uc * ut, uc]),
                        np.column_stack([z, z, vc * ut, vc])])
    b = np.concatenate([z, vt_])
    return A, b


def _planar_H(x: np.ndarray) -> np.ndarray:
    h11, h13, h31, h33 = x
    return np.array([[h11, 0.0, h13], [0.0, 1.0, 0.0], [h31, 0.0, h33]])


def fit_planar_homography(cur: np.ndarray, tgt: np.ndarray, threshold: float,
                          max_iters: int, confidence: float, rng: np.random.Generator,
                          prior: np.ndarray | None = None, prior_keep: float = 0.0
                          ) -> tuple[np.ndarray | None, np.ndarray]:
    """2-point RANSAC for the planar-motion H (p_c ~ H p_t), then a refit on the inliers
    that minimises the transfer error (reweighted least squares).

    ``prior`` (the previous frame's H) is kept as the hypothesis while its support is at
    least ``prior_keep`` times the best sample's: a scene with several planes (a wall and the
    faces of objects) then gives the same plane frame after frame instead of whichever won
    this frame's sampling, and the pose read from H does not jump between planes.

    Returns ``(H, inlier_mask)`` with h22 = 1; H is None when no hypothesis has support.
    """
    n = len(cur)
    if n < 2:
        return None, np.zeros(n, bool)
    s = max(float(np.sqrt((np.concatenate([cur, tgt]) ** 2).sum(axis=1).mean())), 1e-9)
    cs, ts = cur / s, tgt / s
    A, b = _planar_h_system(cs, ts)
    ut = ts[:, 0]

    def distances(idx: np.ndarray) -> np.ndarray:
        m = len(idx)
        rows = np.concatenate([idx, idx + n], axis=1)     # (m, 4): the u and v rows
        As, bs = A[rows], b[rows]
        with np.errstate(all='ignore'):
            det = np.linalg.det(As)
            ok = np.abs(det) > 1e-12
            x = np.zeros((m, 4))
            if ok.any():
                x[ok] = np.linalg.solve(As[ok], bs[ok][..., None])[..., 0]
            h11, h13, h31, h33 = x.T
            w = h31[:, None] * ut[None, :] + h33[:, None]      # (m, n)
            pu = (h11[:, None] * ut[None, :] + h13[:, None]) / w
            pv = ts[None, :, 1] / w
            dist = np.hypot(pu - cs[None, :, 0], pv - cs[None, :, 1]) * s
        return np.where(ok[:, None] & (w > 0) & np.isfinite(dist), dist, np.inf)

    best_mask, best_count = _ransac(n, 2, distances, threshold, max_iters, confidence, rng)
    if prior is not None and prior_keep > 0 and np.isfinite(prior).all():
        Hp = np.array([[prior[0, 0], 0.0, prior[0, 2] / s], [0.0, 1.0, 0.0],
                       [prior[2, 0] * s, 0.0, prior[2, 2]]])
        pm = transfer_error(Hp, cs, ts) * s < threshold
        # the same plane as the best sample (most of the prior's support shared): keep the
        # sample, it has more support; another plane: keep the prior while it holds up
        shared = (pm & best_mask).sum() / max(int(pm.sum()), 1)
        if shared < 0.5 and pm.sum() >= 2 and pm.sum() >= prior_keep * best_count:
            best_mask, best_count = pm, int(pm.sum())
    if best_count < 2:
        return None, best_mask
    mask = best_mask
    x = None
    wts = np.ones(n)
    for _ in range(8):
        # Weighted least squares: each row divided by the projective depth (h31 u_t + h33) of
        # its point, so the algebraic residual becomes the transfer error in the current
        # image, times a Tukey weight of that error with a scale from the inliers' own
        # spread: near-plane points that pass the threshold but do not fit (off-plane points
        # with little parallax) are weighted out instead of biasing H.
        sel = np.concatenate([mask, mask])
        ww = np.concatenate([wts, wts])[sel]
        x_new, *_ = np.linalg.lstsq(A[sel] * ww[:, None], b[sel] * ww, rcond=None)
        if not np.isfinite(x_new).all():
            break
        x = x_new
        err = transfer_error(_planar_H(x), cs, ts) * s
        new_mask = err < threshold
        if new_mask.sum() < 2:
            break
        mask = new_mask
        sigma = 1.4826 * float(np.median(err[mask]))
        c = min(threshold, max(4.685 * sigma, 1e-6))
        tukey = np.where(err < c, (1.0 - (err / c) ** 2) ** 2, 0.0)
        depth = np.abs(x[2] * ut + x[3])
        wts = np.sqrt(tukey) / np.maximum(depth, 1e-9)
        mask = mask & (tukey > 0)
        if mask.sum() < 2:
            mask = new_mask
            break
    if x is None:
        return None, best_mask
    # back to pixels: H_px = S H S^-1 with S = diag(s, s, 1); h22 stays 1
    h11, h13, h31, h33 = x
    return np.array([[h11, 0.0, h13 * s], [0.0, 1.0, 0.0], [h31 / s, 0.0, h33]]), mask


def _opencv_fundamental(cur, tgt, cfg: EstimatorConfig):
    method = OPENCV_METHODS[cfg.f_method]
    cv2.setRNGSeed(cfg.seed)
    try:
        F, mask = cv2.findFundamentalMat(tgt, cur, method, cfg.f_threshold_px, cfg.confidence,
                                         cfg.max_iters)
    except cv2.error:  # USAC asserts on some degenerate samples instead of returning None
        return None, np.zeros(len(cur), bool)
    if F is None or F.shape != (3, 3):
        return None, np.zeros(len(cur), bool)
    return F / np.linalg.norm(F), mask.ravel().astype(bool)


def _epipoles(F: np.ndarray) -> tuple[float, float]:
    """x-coordinates of the epipoles (e_cx, e_tx): F e_t = 0 and F^T e_c = 0."""
    _, _, vt = np.linalg.svd(F)
    e_t = vt[-1]
    _, _, vt = np.linalg.svd(F.T)
    e_c = vt[-1]
    with np.errstate(divide='ignore', invalid='ignore'):
        return float(e_c[0] / e_c[2]), float(e_t[0] / e_t[2])


def _fit_homography(cur: np.ndarray, tgt: np.ndarray, config: EstimatorConfig,
                    h_prior: np.ndarray | None) -> tuple[Any, Any]:
    """H (target -> current) and its inlier mask by ``config.h_method``; (None, None) when
    OpenCV finds none."""
    if config.h_method == 'planar':
        return fit_planar_homography(cur, tgt, config.h_threshold_px, config.max_iters,
                                     config.confidence, np.random.default_rng(config.seed),
                                     h_prior, config.h_prior_keep)
    cv2.setRNGSeed(config.seed)
    try:
        return cv2.findHomography(tgt, cur, OPENCV_METHODS[config.h_method],
                                  config.h_threshold_px, maxIters=config.max_iters,
                                  confidence=config.confidence)
    except cv2.error:  # USAC asserts on some degenerate samples instead of returning None
        return None, None


def _fit_fundamental(cur: np.ndarray, tgt: np.ndarray, config: EstimatorConfig
                     ) -> tuple[Any, np.ndarray]:
    """F and its inlier mask by ``config.f_method``."""
    if config.f_method == 'planar':
        return fit_planar_fundamental(cur, tgt, config.f_threshold_px, config.max_iters,
                                      config.confidence, np.random.default_rng(config.seed))
    return _opencv_fundamental(cur, tgt, config)


def estimate(current_px: np.ndarray, target_px: np.ndarray, camera: PinholeCamera,
             config: EstimatorConfig = EstimatorConfig(), stamp: float = 0.0,
             h_prior: np.ndarray | None = None, hooks: Sequence[Hook] = ()
             ) -> TwoViewGeometry:
    """Estimate F and H from matched pixels, current (N, 2) against target (N, 2).

    Never raises on bad data: too few or degenerate correspondences come back as a
    :class:`TwoViewGeometry` with ``f_valid = h_valid = False`` and the ``reason``.
    ``hooks`` are told the time of the robust fits, stages ``H`` and ``F`` (core.timing).
    """
    try:
        cur, tgt = _check_points(current_px, target_px)
    except ValueError as exc:
        return TwoViewGeometry(stamp=stamp, n_matches=0, reason=str(exc))
    n = len(cur)
    if n < config.min_matches:
        return TwoViewGeometry(stamp=stamp, n_matches=n,
                               reason=f'too few matches: {n} < {config.min_matches}')
    cur = camera.centred(cur)
    tgt = camera.centred(tgt)
    spread = min(_spread_ratio(cur), _spread_ratio(tgt))
    if spread < 1e-3:
        return TwoViewGeometry(stamp=stamp, n_matches=n,
                               reason=f'degenerate points: spread ratio {spread:.2e} '
                                      '(collinear or coincident)')
    reasons = []
    # --- homography, target -> current
    H, hmask = timed(hooks, 'H', _fit_homography, cur, tgt, config, h_prior)
    h_valid = False
    h_in = 0
    h_res = float('nan')
    if H is not None and H.shape == (3, 3) and np.isfinite(H).all() and abs(H[1, 1]) > 1e-12:
        H = H / H[1, 1]
        hmask = hmask.ravel().astype(bool)
        h_in = int(hmask.sum())
        err_h = transfer_error(H, cur, tgt)
        h_res = float(np.sqrt(np.mean(err_h[hmask] ** 2))) if h_in else float('nan')
        if h_in < config.min_inliers:
            reasons.append(f'H: {h_in} inliers < {config.min_inliers}')
        elif not H[2, 2] > 0.0:
            reasons.append(f'H: h33 = {H[2, 2]:.3g} <= 0 (plane behind a camera)')
        elif abs(np.linalg.det(H)) < 1e-9:
            reasons.append('H: singular')
        else:
            h_valid = True
    else:
        H = np.full((3, 3), np.nan)
        err_h = np.full(n, np.inf)
        hmask = np.zeros(n, bool)
        reasons.append('H: estimation failed')
    # --- fundamental matrix
    F, fmask = timed(hooks, 'F', _fit_fundamental, cur, tgt, config)
    f_valid = False
    f_in = int(fmask.sum())
    f_res = float('nan')
    e_cx = e_tx = float('nan')
    parallax = float('nan')
    if F is not None and np.isfinite(F).all():
        d = sampson_distance(F, cur, tgt)
        f_res = float(np.sqrt(np.mean(d[fmask] ** 2))) if f_in else float('nan')
        e_cx, e_tx = _epipoles(F)
        off_plane = fmask & ~hmask
        parallax = float(np.median(err_h[off_plane])) if off_plane.any() else 0.0
        if not np.isfinite(parallax):
            parallax = float('nan')
        if f_in < config.min_inliers:
            reasons.append(f'F: {f_in} inliers < {config.min_inliers}')
        elif not (math.isfinite(e_cx) and math.isfinite(e_tx)):
            reasons.append('F: epipole at infinity')
        elif h_valid and int((fmask & hmask).sum()) >= config.planar_ratio * f_in:
            reasons.append(f'F: degenerate, H explains {(fmask & hmask).sum()}/{f_in} '
                           'F inliers (planar scene or short baseline)')
        else:
            f_valid = True
    else:
        F = np.full((3, 3), np.nan)
        reasons.append('F: estimation failed')
    return TwoViewGeometry(stamp=stamp, n_matches=n, F=F, H=H, e_cx=e_cx, e_tx=e_tx,
                           f_inliers=f_in, h_inliers=h_in, f_residual_px=f_res,
                           h_residual_px=h_res, parallax_px=parallax, f_valid=f_valid,
                           h_valid=h_valid, reason='; '.join(reasons),
                           f_inlier_mask=np.asarray(fmask, bool).ravel(), h_inlier_mask=hmask)


class TwoViewEstimator:
    """Stateful wrapper of :func:`estimate`: the epipole jump between frames, and the
    previous H as the prior of the planar fit (``h_prior_keep``).

    ``optics`` (``core.lens.Optics``): the real camera's lens and its rotation on the base.
    Both images' matched pixels, raw as ``two_view/matches`` carries them, are first mapped
    into the virtual level pinhole camera (undistorted, then ``K R K^-1``), so F, H and the
    epipoles are the paper's planar-motion models (eq. 3, 7-9) whatever the mount's tilt
    and the lens. None, or an identity, leaves the pixels as they are.
    """

    def __init__(self, camera: PinholeCamera, config: EstimatorConfig = EstimatorConfig(),
                 optics: Any = None):
        self.camera = camera
        self.config = config
        self.optics = optics
        self.hooks: list[Hook] = []  # timing of the fits, stages H and F (core.timing)
        self._prev: tuple[float, float] | None = None
        self._prev_H: np.ndarray | None = None

    def reset(self) -> None:
        self._prev = None
        self._prev_H = None

    def __call__(self, current_px: np.ndarray, target_px: np.ndarray,
                 stamp: float = 0.0) -> TwoViewGeometry:
        if self.optics is not None and not self.optics.identity:
            current_px = self.optics.rectify(current_px)
            target_px = self.optics.rectify(target_px)
        g = estimate(current_px, target_px, self.camera, self.config, stamp, self._prev_H,
                     self.hooks)
        self._prev_H = np.array(g.H, float) if g.h_valid else None
        if not g.f_valid:
            return g
        jump = float('nan')
        if self._prev is not None:
            jump = max(abs(g.e_cx - self._prev[0]), abs(g.e_tx - self._prev[1]))
        self._prev = (g.e_cx, g.e_tx)
        return replace(g, epipole_jump_px=jump)
