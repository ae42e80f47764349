"""Feature detection and matching between the current and the target image.

The target's keypoints and descriptors are computed once (``FeatureMatcher.set_target``);
a *detection* finds features in the current image and matches them against the target's:
brute force, k = 2 nearest neighbours, Lowe's ratio test and an optional mutual (cross)
check. Hamming distance for binary descriptors (ORB, BRISK, AKAZE), L2 for float ones (SIFT,
KAZE).

Between detections the matched points are *tracked*: pyramidal Lucas-Kanade optical flow
finds each match's current point again in this frame, from its place in the detection frame
(started where it was in the last frame, so errors do not add up from frame to frame), and
the target point stays as it was. A track is dropped when the flow fails, leaves the image
or does not come back to where it started (forward-backward check). The next detection
comes after ``track_frames`` tracked frames, or sooner when fewer than
``track_min_fraction`` of the detection's matches are left, when the image size changes, or
after ``reset_tracking``.
Tracking costs a few milliseconds where SIFT's detection costs 80-200 ms on a 640x480 frame.

Pixel coordinates are OpenCV's (x right, y down, the centre of the top-left pixel at (0, 0));
callers centre them at the principal point. Pure numpy/OpenCV: no rclpy here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Mapping

import cv2
import numpy as np

from .ranges import range_errors
from .timing import Hook, timed

# Detector name -> OpenCV factory. Which exist depends on the OpenCV build: the PyPI 5.x
# wheels ship ORB and SIFT only (see ``available_detectors``).
_FACTORIES = {
    'orb': 'ORB_create',
    'sift': 'SIFT_create',
    'brisk': 'BRISK_create',
    'kaze': 'KAZE_create',
    'akaze': 'AKAZE_create',
}
_MONO = ('luma', 'green', 'mean')

# Lucas-Kanade settings of the tracker (OpenCV's tutorial values; a 75 px jump between two
# frames is beyond them, test_features), and the forward-backward check: a track whose
# backward flow ends farther than _FB_PX from its start is dropped.
_LK = dict(winSize=(21, 21), maxLevel=3,
           criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01))
_FB_PX = 1.0
# a tracked set smaller than this (the 8 of the eight-point F) forces a detection
_MIN_TRACKED = 8


def available_detectors() -> tuple[str, ...]:
    """Return the detector names this OpenCV build offers, e.g. ``('orb', 'sift')``."""
    return tuple(name for name, fn in _FACTORIES.items() if hasattr(cv2, fn))


@dataclass(frozen=True)
class MatcherConfig:
    """Detector and matcher settings (the ``matcher`` block of the params YAML).

    - ``detector``: one of ``available_detectors()``.
    - ``n_features``: the strongest keypoints kept per image (by detector response).
    - ``ratio``: Lowe's ratio test, keep a match when ``d1 / d2 < ratio``; in (0, 1].
    - ``cross_check``: also require the target keypoint's best match to be the current one.
    - ``max_matches``: keep the best ``max_matches`` (lowest ratio); 0 keeps all.
    - ``grid_rows`` x ``grid_cols``: spread keypoints over a grid (at most
      ``ceil(n_features / cells)`` per cell, strongest first); 1 x 1 disables it.
    - ``min_target_features``: fewer target keypoints than this is an error.
    - ``mono``: colour to grey: ``'luma'`` (ITU-R 601 weights), ``'green'`` or ``'mean'``.
    - ``orb_*``: ORB pyramid (``scale_factor``, ``n_levels``) and FAST threshold;
      ``sift_contrast_threshold``: SIFT's contrast threshold.
    - ``track_frames``: frames a detection's matches are tracked by optical flow before the
      next detection; 0 detects in every frame.
    - ``track_min_fraction``: detect sooner when fewer than this fraction of the detection's
      matches are still tracked.
    """

    detector: str = 'sift'
    n_features: int = 1000
    ratio: float = 0.8
    cross_check: bool = True
    max_matches: int = 0
    grid_rows: int = 1
    grid_cols: int = 1
    min_target_features: int = 8
    mono: str = 'luma'
    orb_scale_factor: float = 1.2
    orb_n_levels: int = 3  # measured by `twoview-servo bench`: better epipoles than 8
    orb_fast_threshold: int = 20
    sift_contrast_threshold: float = 0.04
    # 3, not 10: a tracked set's error lasts until the next detection, and errors that last
    # 1 s pass the controller's low-pass of the acceleration limits where frame-to-frame
    # noise does not (with 10, 4 of 34 rendered sweep starts failed; with 3 those 4 ended
    # within 1.1 cm)
    track_frames: int = 3
    track_min_fraction: float = 0.5

    def __post_init__(self) -> None:
        avail = available_detectors()
        if self.detector not in avail:
            raise ValueError(f'detector must be one of {avail} (this OpenCV '
                             f'{cv2.__version__}), got {self.detector!r}')
        ints = {'n_features': 1, 'max_matches': 0, 'grid_rows': 1, 'grid_cols': 1,
                'min_target_features': 2, 'orb_n_levels': 1, 'orb_fast_threshold': 1,
                'track_frames': 0}
        for name, lo in ints.items():
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < lo:
                raise ValueError(f'{name} must be an integer >= {lo}, got {val!r}')
        if not (isinstance(self.ratio, (int, float)) and 0.0 < self.ratio <= 1.0):
            raise ValueError(f'ratio must be in (0, 1], got {self.ratio!r}')
        if not isinstance(self.cross_check, (bool, np.bool_)):
            raise ValueError(f'cross_check must be a bool, got {self.cross_check!r}')
        if self.mono not in _MONO:
            raise ValueError(f'mono must be one of {_MONO}, got {self.mono!r}')
        if not (isinstance(self.orb_scale_factor, (int, float))
                and 1.0 < self.orb_scale_factor <= 4.0):
            raise ValueError(f'orb_scale_factor must be in (1, 4], got {self.orb_scale_factor!r}')
        if not (isinstance(self.sift_contrast_threshold, (int, float))
                and 0.0 < self.sift_contrast_threshold < 1.0):
            raise ValueError('sift_contrast_threshold must be in (0, 1), '
                             f'got {self.sift_contrast_threshold!r}')
        if self.min_target_features > self.n_features:
            raise ValueError(f'min_target_features ({self.min_target_features}) exceeds '
                             f'n_features ({self.n_features})')
        errs = range_errors('matcher', self)  # the upper bounds: core/ranges.RANGES
        if errs:
            raise ValueError('; '.join(errs))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> 'MatcherConfig':
        """Build from a parameter mapping; unknown keys are an error (typos must not pass)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f'unknown matcher settings {unknown}; known: {sorted(known)}')
        return cls(**dict(d))

    @property
    def binary(self) -> bool:
        """Whether the descriptors are binary, compared by Hamming distance."""
        return self.detector in ('orb', 'brisk', 'akaze')


@dataclass(frozen=True)
class Matches:
    """Putative correspondences between the current and the target image.

    - ``current_px`` (N, 2) float32, ``target_px`` (N, 2) float32: pixel coordinates.
    - ``score`` (N,) float32: Lowe's ratio ``d1 / d2`` in [0, ratio), lower is better; rows
      are sorted by it (ties by distance, then keypoint index).
    - ``n_current_features``, ``n_target_features``: keypoints with descriptors in each image
      (in a tracked frame: the points tracked into it).
    - ``tracked``: the current points were found by optical flow from the last detection
      (the scores are those of that detection); False: detected and matched in this frame.
    """

    current_px: np.ndarray
    target_px: np.ndarray
    score: np.ndarray
    n_current_features: int
    n_target_features: int
    tracked: bool = False

    def __len__(self) -> int:
        return int(self.score.shape[0])

    @classmethod
    def empty(cls, n_current: int, n_target: int) -> 'Matches':
        z2 = np.zeros((0, 2), np.float32)
        return cls(z2, z2.copy(), np.zeros(0, np.float32), int(n_current), int(n_target))


def _strength_key(k: Any) -> tuple:
    """Strongest first; the rest of the key makes the order total (deterministic)."""
    return (-k.response, k.pt[1], k.pt[0], -k.size, k.angle, k.octave)


def to_grey(image: np.ndarray, rgb: bool = True, mono: str = 'luma') -> np.ndarray:
    """Convert (H, W) / (H, W, 1) mono or (H, W, 3|4) colour to an 8-bit grey (H, W).

    ``rgb`` says the channel order of colour input (False: BGR, as cv2.imread returns it);
    a fourth (alpha) channel is ignored. uint16 input is scaled to 8 bits.
    """
    img = np.asarray(image)
    if img.size == 0:
        raise ValueError(f'empty image, shape {img.shape}')
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise ValueError(f'image dtype must be uint8 or uint16, got {img.dtype}')
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.ndim == 2:
        return np.ascontiguousarray(img)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise ValueError(f'image must be (H, W), (H, W, 1), (H, W, 3) or (H, W, 4), '
                         f'got shape {img.shape}')
    img = img[:, :, :3]
    if mono == 'green':
        return np.ascontiguousarray(img[:, :, 1])
    if mono == 'mean':
        return (img.astype(np.uint16).sum(axis=2) // 3).astype(np.uint8)
    code = cv2.COLOR_RGB2GRAY if rgb else cv2.COLOR_BGR2GRAY
    return cv2.cvtColor(np.ascontiguousarray(img), code)


class FeatureMatcher:
    """Detects features once in the target image and matches each current image against them.

    Not thread-safe: OpenCV's detectors keep state; use one matcher per thread.
    """

    def __init__(self, config: MatcherConfig | None = None) -> None:
        self.config = config if config is not None else MatcherConfig()
        self.hooks: list[Hook] = []  # timing: image_conversion, detect_describe (core.timing)
        self._detector = self._make_detector()
        self._target_px: np.ndarray | None = None
        self._target_desc: np.ndarray | None = None
        self.target_shape: tuple[int, int] | None = None
        self.reset_tracking()

    def reset_tracking(self) -> None:
        """Forget the tracked matches: the next ``match`` detects. Call it when the frames
        stop being a sequence (a new target, a jump in a replayed bag)."""
        self._key_grey: np.ndarray | None = None  # the detection frame, grey
        self._key_px = np.zeros((0, 2), np.float32)  # _trk's points in the detection frame
        self._trk: Matches | None = None  # the matches of the last frame, to be tracked
        self._trk_n0 = 0      # matches of the detection the tracks come from
        self._trk_age = 0     # frames tracked since that detection

    def _make_detector(self) -> Any:
        c = self.config
        # With a grid, over-detect so that sparse cells still get their quota.
        n = c.n_features * (4 if c.grid_rows * c.grid_cols > 1 else 1)
        if c.detector == 'orb':
            return cv2.ORB_create(nfeatures=n, scaleFactor=float(c.orb_scale_factor),
                                  nlevels=int(c.orb_n_levels),
                                  fastThreshold=int(c.orb_fast_threshold))
        if c.detector == 'sift':
            return cv2.SIFT_create(nfeatures=n,
                                   contrastThreshold=float(c.sift_contrast_threshold))
        return getattr(cv2, _FACTORIES[c.detector])()

    @property
    def has_target(self) -> bool:
        return self._target_desc is not None

    @property
    def target_px(self) -> np.ndarray:
        """The target keypoints, (M, 2) float32 pixels."""
        if self._target_px is None:
            raise RuntimeError('no target image set: call set_target() first')
        return self._target_px

    @property
    def n_target_features(self) -> int:
        return 0 if self._target_px is None else int(self._target_px.shape[0])

    def detect(self, image: np.ndarray, rgb: bool = True
               ) -> tuple[np.ndarray, np.ndarray | None]:
        """Keypoints (K, 2) float32 pixels and descriptors (K, D) (None when K = 0)."""
        grey = timed(self.hooks, 'image_conversion', to_grey, image, rgb, self.config.mono)
        return timed(self.hooks, 'detect_describe', self._detect_grey, grey)

    def _detect_grey(self, grey: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        c = self.config
        if c.grid_rows * c.grid_cols == 1 and c.detector in ('orb', 'sift'):
            # The detector keeps the n_features strongest itself: one pass builds the pyramid
            # once (detect then compute built it twice, 0.5 ms of 5 at 640x480 with ORB).
            kps, desc = self._detector.detectAndCompute(grey, None)
            if desc is None or len(kps) == 0:
                return np.zeros((0, 2), np.float32), None
            pts = cv2.KeyPoint_convert(kps).astype(np.float32).reshape(-1, 2)
            resp = np.fromiter((k.response for k in kps), np.float64, len(kps))
            # strongest first, ties by position (lexsort is stable): a deterministic order
            order = np.lexsort((pts[:, 0], pts[:, 1], -resp))[:c.n_features]
            return pts[order], desc[order]
        kps = self._select(list(self._detector.detect(grey, None)), grey.shape)
        if not kps:
            return np.zeros((0, 2), np.float32), None
        kps, desc = self._detector.compute(grey, kps)
        if desc is None or len(kps) == 0:
            return np.zeros((0, 2), np.float32), None
        return cv2.KeyPoint_convert(kps).astype(np.float32).reshape(-1, 2), desc

    def _select(self, kps: list, shape: tuple[int, ...]) -> list:
        """Keep the strongest ``n_features`` keypoints, spread over the grid, in a fixed order."""
        c = self.config
        if not kps:
            return []
        kps.sort(key=_strength_key)
        cells = c.grid_rows * c.grid_cols
        if cells > 1:
            h, w = shape[:2]
            quota = math.ceil(c.n_features / cells)
            used: dict[int, int] = {}
            kept = []
            for k in kps:
                r = min(int(k.pt[1] * c.grid_rows / h), c.grid_rows - 1)
                q = min(int(k.pt[0] * c.grid_cols / w), c.grid_cols - 1)
                cell = r * c.grid_cols + q
                if used.get(cell, 0) < quota:
                    used[cell] = used.get(cell, 0) + 1
                    kept.append(k)
            kps = kept
        return kps[:c.n_features]

    def set_target(self, image: np.ndarray, rgb: bool = True) -> int:
        """Detect and describe the target image once; returns the number of target features.

        ``image``: (H, W) uint8 mono or (H, W, 3) colour (``rgb`` gives the channel order).
        Raises ``ValueError`` on an empty image or fewer than ``min_target_features``.
        """
        pts, desc = self.detect(image, rgb)
        n = int(pts.shape[0])
        if n < self.config.min_target_features:
            raise ValueError(f'target image has {n} features, at least '
                             f'{self.config.min_target_features} needed '
                             f'(detector {self.config.detector!r})')
        self._target_px, self._target_desc = pts, desc
        self.target_shape = tuple(np.asarray(image).shape[:2])
        self.reset_tracking()
        return n

    def match(self, image: np.ndarray, rgb: bool = True) -> Matches:
        """Match the current image, (H, W) mono or (H, W, 3) colour, against the target.

        Tracks the last frame's matches into this one while they last (see the module
        docstring), else detects and matches. A current image with too few features gives
        empty ``Matches`` (a blank view is a runtime event, not an error); an empty array
        raises ``ValueError``.
        """
        if self._target_desc is None or self._target_px is None:
            raise RuntimeError('no target image set: call set_target() first')
        grey = timed(self.hooks, 'image_conversion', to_grey, image, rgb, self.config.mono)
        m = None
        if (self.config.track_frames > 0 and self._trk is not None
                and self._key_grey is not None and self._key_grey.shape == grey.shape
                and self._trk_age < self.config.track_frames):
            m = timed(self.hooks, 'track', self._track, grey)
        if m is None:
            m = self._detect_match(grey)
            self._trk_n0, self._trk_age = len(m), 0
            # a copy: a mono input image may be the caller's buffer, reused next frame
            self._key_grey, self._key_px = grey.copy(), m.current_px.copy()
        else:
            self._trk_age += 1
        self._trk = m if len(m) else None
        return m

    def _track(self, grey: np.ndarray) -> Matches | None:
        """The last frame's matches carried into ``grey`` by optical flow, those that pass
        the checks, in their order; None when too few are left (then a detection runs).
        (OpenCV's Python binding takes images, not prebuilt pyramids: each call builds both.)
        """
        key, last = self._key_grey, self._trk
        assert key is not None and last is not None
        p0 = self._key_px.reshape(-1, 1, 2)
        # from the detection frame, started where the point was in the last frame: the
        # error of a track does not grow frame by frame (chaining the flow from frame to
        # frame drifted 0.2 to 0.5 px in 10 frames and left the demo 2.3 cm beside the goal
        # instead of 1.2 cm)
        guess = last.current_px.reshape(-1, 1, 2).copy()
        p1, st, _ = cv2.calcOpticalFlowPyrLK(key, grey, p0, guess,
                                             flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **_LK)
        p0b, stb, _ = cv2.calcOpticalFlowPyrLK(grey, key, p1, p0.copy(),
                                               flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **_LK)
        p1, p0b = p1.reshape(-1, 2), p0b.reshape(-1, 2)
        h, w = grey.shape[:2]
        fb = np.linalg.norm(p0b - p0.reshape(-1, 2), axis=1)
        keep = ((st.ravel() == 1) & (stb.ravel() == 1) & np.isfinite(fb) & (fb < _FB_PX)
                & (p1[:, 0] >= 0) & (p1[:, 0] <= w - 1) & (p1[:, 1] >= 0)
                & (p1[:, 1] <= h - 1))
        n = int(keep.sum())
        if n < max(_MIN_TRACKED, math.ceil(self.config.track_min_fraction * self._trk_n0)):
            return None
        self._key_px = self._key_px[keep]
        return Matches(p1[keep].astype(np.float32), last.target_px[keep],
                       last.score[keep], n, last.n_target_features, tracked=True)

    def _detect_match(self, grey: np.ndarray) -> Matches:
        """Detect in ``grey`` and match against the target (ratio test, cross check)."""
        assert self._target_desc is not None and self._target_px is not None
        pts, desc = timed(self.hooks, 'detect_describe', self._detect_grey, grey)
        n_cur, n_tgt = int(pts.shape[0]), self.n_target_features
        if desc is None or n_cur == 0:
            return Matches.empty(n_cur, n_tgt)
        qi, ti, dist, score = self._ratio_matches(desc, self._target_desc)
        if self.config.cross_check and qi.size:
            # back-match only the target keypoints the ratio test chose: the same result as
            # matching all of them, at a fraction of the cost
            chosen = np.unique(ti)
            _, back = self._nearest(self._target_desc[chosen], desc, 1)
            best_cur = np.full(n_tgt, -1, np.int64)
            best_cur[chosen] = back[:, 0]
            keep = best_cur[ti] == qi
            qi, ti, dist, score = qi[keep], ti[keep], dist[keep], score[keep]
        order = np.lexsort((ti, qi, dist, score))
        if self.config.max_matches:
            order = order[:self.config.max_matches]
        return Matches(pts[qi[order]].astype(np.float32),
                       self._target_px[ti[order]].astype(np.float32),
                       score[order].astype(np.float32), n_cur, n_tgt)

    def _ratio_matches(self, desc_cur: np.ndarray, desc_tgt: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Return current index, target index, distance and ratio of the matches that pass."""
        e = np.zeros(0, np.int64)
        if desc_tgt.shape[0] < 2:
            return e, e.copy(), np.zeros(0), np.zeros(0)
        dist, idx = self._nearest(desc_cur, desc_tgt, 2)
        d1, d2 = dist[:, 0], dist[:, 1]
        with np.errstate(divide='ignore', invalid='ignore'):
            # d2 == 0 means two identical best candidates: ambiguous, score 1 (rejected).
            score = np.where(d2 > 0, d1 / np.where(d2 > 0, d2, 1.0), 1.0)
        keep = (score < self.config.ratio) & (idx[:, 1] >= 0)
        qi = np.flatnonzero(keep).astype(np.int64)
        return qi, idx[keep, 0].astype(np.int64), d1[keep], score[keep]

    def _nearest(self, query: np.ndarray, train: np.ndarray, k: int
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Brute-force k nearest neighbours as arrays: distances (N, k) float64 and train
        indices (N, k) int64 (-1 where train has fewer than k rows). ``cv2.batchDistance`` is
        the kernel BFMatcher runs, without a DMatch object per neighbour (0.7 ms a frame of
        Python at 1000 x 1000)."""
        binary = self.config.binary
        dist, idx = cv2.batchDistance(query, train, cv2.CV_32S if binary else cv2.CV_32F,
                                      normType=cv2.NORM_HAMMING if binary else cv2.NORM_L2,
                                      K=k)
        return dist.astype(np.float64).reshape(-1, k), idx.astype(np.int64).reshape(-1, k)
