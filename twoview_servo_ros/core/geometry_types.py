"""The result types shared by the estimator, the controller and the message codecs."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

NAN3 = np.full((3, 3), np.nan)


@dataclass(frozen=True)
class TwoViewGeometry:
    """F and H between the current and the target image, with their quality scores.

    All image coordinates are pixels centred at the principal point (x right, y down).

    - ``F`` (3, 3): ``p_current^T F p_target = 0``, Frobenius-normalised; NaN when not estimated.
    - ``H`` (3, 3): ``p_current ~ H p_target``, normalised to ``h22 = 1``; NaN when not estimated.
    - ``e_cx``, ``e_tx``: x-coordinates of the epipoles in the current and target image
      (eq. 3), NaN when F is invalid; ``epipole_jump_px`` is the change of (e_cx, e_tx) since the
      previous valid frame (max abs, NaN for the first).
    - inlier counts, ``f_residual_px`` (RMS Sampson distance of the F inliers),
      ``h_residual_px`` (RMS transfer error of the H inliers), ``parallax_px`` (median transfer
      error under H of the F inliers that H rejects; 0 when H explains them all).
    - ``f_valid`` / ``h_valid`` and a short ``reason`` when one is not.
    - ``f_inlier_mask``, ``h_inlier_mask`` (N,) bool over the input matches, for the debug
      image; None when not computed. In-process only: the two_view/geometry layout does not
      carry them (it carries the counts).
    """

    stamp: float
    n_matches: int
    F: np.ndarray = field(default_factory=lambda: NAN3.copy())
    H: np.ndarray = field(default_factory=lambda: NAN3.copy())
    e_cx: float = float('nan')
    e_tx: float = float('nan')
    f_inliers: int = 0
    h_inliers: int = 0
    f_residual_px: float = float('nan')
    h_residual_px: float = float('nan')
    parallax_px: float = float('nan')
    epipole_jump_px: float = float('nan')
    f_valid: bool = False
    h_valid: bool = False
    reason: str = ''
    f_inlier_mask: Optional[np.ndarray] = field(default=None, compare=False, repr=False)
    h_inlier_mask: Optional[np.ndarray] = field(default=None, compare=False, repr=False)

    @property
    def h13(self) -> float:
        return float(self.H[0, 2])

    @property
    def h33(self) -> float:
        return float(self.H[2, 2])

    @property
    def f_inlier_ratio(self) -> float:
        return self.f_inliers / self.n_matches if self.n_matches else 0.0

    @property
    def h_inlier_ratio(self) -> float:
        return self.h_inliers / self.n_matches if self.n_matches else 0.0
