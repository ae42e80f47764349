"""Feature matching on a synthetic textured image and its warp by a known homography."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from twoview_servo_ros.core.features import (
    FeatureMatcher,
    MatcherConfig,
    Matches,
    available_detectors,
    to_grey,
)

W, H = 320, 240


def textured(seed: int, w: int = W, h: int = H) -> np.ndarray:
    """An RGB image of random filled circles, rectangles and triangles (distinct shapes)."""
    rng = np.random.default_rng(seed)
    img = np.full((h, w, 3), 128, np.uint8)
    for _ in range(120):
        colour = tuple(int(c) for c in rng.integers(0, 256, 3))
        x, y, s = int(rng.integers(0, w)), int(rng.integers(0, h)), int(rng.integers(3, 25))
        kind = rng.integers(0, 3)
        if kind == 0:
            cv2.circle(img, (x, y), s, colour, -1)
        elif kind == 1:
            cv2.rectangle(img, (x, y), (x + s, y + int(rng.integers(3, 25))), colour, -1)
        else:
            pts = (rng.integers(-s, s + 1, (3, 2)) + [x, y]).astype(np.int32)
            cv2.fillPoly(img, [pts], colour)
    return img


def warp_homography(angle_deg: float = 8.0, tx: float = 15.0, ty: float = -8.0,
                    scale: float = 1.0) -> np.ndarray:
    """H (3, 3) rotating about the image centre, scaling and shifting."""
    c = np.array([[1, 0, W / 2], [0, 1, H / 2], [0, 0, 1.0]])
    a = np.radians(angle_deg)
    R = np.array([[scale * np.cos(a), -scale * np.sin(a), tx],
                  [scale * np.sin(a), scale * np.cos(a), ty], [0, 0, 1.0]])
    return c @ R @ np.linalg.inv(c)


def transfer(Hm: np.ndarray, pts: np.ndarray) -> np.ndarray:
    p = np.c_[pts, np.ones(len(pts))] @ Hm.T
    return p[:, :2] / p[:, 2:]


@pytest.fixture(scope='module')
def target() -> np.ndarray:
    return textured(0)


@pytest.mark.parametrize('detector', available_detectors())
@pytest.mark.parametrize('Hm', [warp_homography(), warp_homography(-12, -20, 10, 0.9),
                                warp_homography(0, 25, 0)], ids=['rot8', 'rot-12s0.9', 'shift'])
def test_matches_agree_with_the_known_warp(target: np.ndarray, detector: str,
                                           Hm: np.ndarray) -> None:
    cur = cv2.warpPerspective(target, Hm, (W, H))  # p_current = H p_target
    fm = FeatureMatcher(MatcherConfig(detector=detector, n_features=500))
    n_tgt = fm.set_target(target)
    m = fm.match(cur)
    assert m.n_target_features == n_tgt == fm.n_target_features
    assert m.current_px.dtype == m.target_px.dtype == m.score.dtype == np.float32
    assert m.current_px.shape == m.target_px.shape == (len(m), 2) and m.score.shape == (len(m),)
    assert len(m) >= 30, (detector, len(m), m.n_current_features, n_tgt)
    err = np.linalg.norm(transfer(Hm, m.target_px) - m.current_px, axis=1)
    assert np.mean(err < 3.0) >= 0.9, (detector, np.mean(err < 3.0))
    assert np.median(err) < 1.5
    assert np.all((m.score >= 0) & (m.score < 0.8)) and np.all(np.diff(m.score) >= 0)


def test_deterministic_and_colour_orders_agree(target: np.ndarray) -> None:
    Hm = warp_homography()
    cur = cv2.warpPerspective(target, Hm, (W, H))
    fm, fm1 = FeatureMatcher(), FeatureMatcher()
    fm.set_target(target)
    fm1.set_target(target)
    a, b = fm.match(cur), fm1.match(cur)
    assert np.array_equal(a.current_px, b.current_px) and np.array_equal(a.score, b.score)
    fm2 = FeatureMatcher()
    fm2.set_target(target[:, :, ::-1].copy(), rgb=False)
    c = fm2.match(cv2.cvtColor(cur, cv2.COLOR_RGB2GRAY))
    assert np.array_equal(a.current_px, c.current_px)
    assert np.array_equal(a.target_px, c.target_px)


def test_options_limit_and_spread(target: np.ndarray) -> None:
    cur = cv2.warpPerspective(target, warp_homography(), (W, H))
    base = FeatureMatcher(MatcherConfig(cross_check=False))
    base.set_target(target)
    loose = base.match(cur)
    strict = FeatureMatcher(MatcherConfig(cross_check=True))
    strict.set_target(target)
    assert len(strict.match(cur)) <= len(loose)
    top = FeatureMatcher(MatcherConfig(max_matches=10))
    top.set_target(target)
    m = top.match(cur)
    assert len(m) == 10
    grid = FeatureMatcher(MatcherConfig(n_features=200, grid_rows=4, grid_cols=4))
    n = grid.set_target(target)
    assert n <= 200
    rows = np.minimum((grid.target_px[:, 1] * 4 / H).astype(int), 3)
    cols = np.minimum((grid.target_px[:, 0] * 4 / W).astype(int), 3)
    counts = np.bincount(rows * 4 + cols, minlength=16)
    assert counts.max() <= 13 + 2  # ceil(200 / 16) per cell; compute() may add few
    assert (counts > 0).sum() >= 12


def test_blank_current_image_gives_empty_matches(target: np.ndarray) -> None:
    fm = FeatureMatcher()
    fm.set_target(target)
    m = fm.match(np.zeros((H, W), np.uint8))
    assert isinstance(m, Matches) and len(m) == 0 and m.n_current_features == 0
    assert m.current_px.shape == (0, 2) and m.current_px.dtype == np.float32


def test_too_few_target_features_and_empty_images() -> None:
    fm = FeatureMatcher(MatcherConfig(min_target_features=8))
    with pytest.raises(ValueError, match=r'target image has 0 features, at least 8'):
        fm.set_target(np.full((H, W, 3), 90, np.uint8))
    with pytest.raises(ValueError, match='empty image'):
        fm.set_target(np.zeros((0, 0), np.uint8))
    with pytest.raises(RuntimeError, match='set_target'):
        fm.match(textured(1))
    fm.set_target(textured(1))
    with pytest.raises(ValueError, match='empty image'):
        fm.match(np.zeros((0, W, 3), np.uint8))
    with pytest.raises(ValueError, match='dtype'):
        fm.match(np.zeros((H, W), np.float32))
    with pytest.raises(ValueError, match='shape'):
        fm.match(np.zeros((H, W, 2), np.uint8))


def test_to_grey_variants() -> None:
    rgb = textured(2)[:20, :30]
    assert to_grey(rgb).shape == (20, 30)
    assert np.array_equal(to_grey(rgb, mono='green'), rgb[:, :, 1])
    rgba = np.dstack([rgb, np.full(rgb.shape[:2], 255, np.uint8)])
    assert np.array_equal(to_grey(rgba), to_grey(rgb))
    assert np.array_equal(to_grey(rgb[:, :, ::-1], rgb=False), to_grey(rgb))
    assert to_grey(np.full((4, 4), 65535, np.uint16)).max() == 255
    assert np.array_equal(to_grey(rgb[:, :, :1]), rgb[:, :, 0])


@pytest.mark.parametrize('kwargs,match', [
    ({'detector': 'surf'}, "detector must be one of .* got 'surf'"),
    ({'n_features': 0}, 'n_features must be an integer >= 1, got 0'),
    ({'n_features': 10.5}, 'n_features'),
    ({'ratio': 0.0}, r'ratio must be in \(0, 1\], got 0.0'),
    ({'ratio': 1.5}, 'ratio'),
    ({'max_matches': -1}, 'max_matches'),
    ({'grid_rows': 0}, 'grid_rows'),
    ({'cross_check': 'yes'}, 'cross_check'),
    ({'mono': 'red'}, "mono must be one of .* got 'red'"),
    ({'orb_scale_factor': 1.0}, 'orb_scale_factor'),
    ({'sift_contrast_threshold': 0.0}, 'sift_contrast_threshold'),
    ({'track_frames': -1}, 'track_frames must be an integer >= 0, got -1'),
    ({'track_frames': 2.5}, 'track_frames'),
    ({'track_min_fraction': 1.5}, r'track_min_fraction must be in \[0, 1\], got 1.5'),
    ({'track_min_fraction': float('nan')}, 'track_min_fraction'),
    ({'n_features': 5, 'min_target_features': 8}, r'min_target_features \(8\) exceeds'),
])
def test_config_validation(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        MatcherConfig(**kwargs)


def test_config_from_dict() -> None:
    c = MatcherConfig.from_dict({'detector': 'orb', 'ratio': 0.7})
    assert c.detector == 'orb' and c.ratio == 0.7 and c.binary
    assert MatcherConfig().detector == 'sift' and not MatcherConfig().binary
    with pytest.raises(ValueError, match=r"unknown matcher settings \['n_feature'\]"):
        MatcherConfig.from_dict({'n_feature': 10})
    assert {'orb', 'sift'} <= set(available_detectors())


@pytest.mark.parametrize('detector', available_detectors())
def test_array_matcher_equals_opencv_bfmatcher(target: np.ndarray, detector: str) -> None:
    """The ratio test and the mutual check on cv2.batchDistance arrays keep exactly the pairs
    that cv2.BFMatcher's knnMatch (k = 2) and a full back-match keep."""
    cur = cv2.warpPerspective(target, warp_homography(-12, -20, 10, 0.9), (W, H))
    fm = FeatureMatcher(MatcherConfig(detector=detector, n_features=500, ratio=0.8))
    fm.set_target(target)
    m = fm.match(cur)
    pts, desc = fm.detect(cur)
    tpts, tdesc = fm.detect(target)
    bf = cv2.BFMatcher(cv2.NORM_HAMMING if fm.config.binary else cv2.NORM_L2, False)
    back = {d.queryIdx: d.trainIdx for d in bf.match(tdesc, desc)}
    ref = set()
    for p in bf.knnMatch(desc, tdesc, k=2):
        if len(p) == 2 and p[1].distance > 0 and p[0].distance / p[1].distance < 0.8 \
                and back.get(p[0].trainIdx) == p[0].queryIdx:
            ref.add((tuple(pts[p[0].queryIdx]), tuple(tpts[p[0].trainIdx])))
    ours = {(tuple(c), tuple(t)) for c, t in zip(m.current_px, m.target_px)}
    assert len(ref) >= 30 and ours == ref


# -- tracking: the matches carried from frame to frame by optical flow

def motion(k: int) -> np.ndarray:
    """Frame k of a smooth motion of the current view: 1.5 px and 0.3 deg a frame."""
    return warp_homography(angle_deg=8.0 + 0.3 * k, tx=15.0 + 1.5 * k, ty=-8.0 + 0.5 * k,
                           scale=1.0 - 0.004 * k)


def sequence(target: np.ndarray, n: int) -> list[np.ndarray]:
    return [cv2.warpPerspective(target, motion(k), (W, H)) for k in range(n)]


def test_tracked_matches_follow_the_known_motion(target: np.ndarray) -> None:
    """Between detections the current points move with the image, and each stays paired with
    its target point: a wrong pairing or a stale point is pixels off the known warp."""
    frames = sequence(target, 8)
    fm = FeatureMatcher(MatcherConfig(track_frames=10))
    fm.set_target(target)
    first = fm.match(frames[0])
    assert not first.tracked and len(first) >= 30
    for k, f in enumerate(frames[1:], 1):
        m = fm.match(f)
        assert m.tracked, k
        assert len(m) >= 0.8 * len(first) and m.n_current_features == len(m)
        err = np.linalg.norm(transfer(motion(k), m.target_px) - m.current_px, axis=1)
        assert np.median(err) < 0.5 and np.mean(err < 3.0) >= 0.9, (k, np.median(err))
        # the points did move: the last frame's would be off by the motion of a frame
        stale = np.linalg.norm(transfer(motion(k - 1), m.target_px) - m.current_px, axis=1)
        assert np.median(stale) > 1.0
        assert m.score.dtype == np.float32 and np.all(np.diff(m.score) >= 0)


def test_detection_every_track_frames_and_when_tracks_are_lost(target: np.ndarray) -> None:
    frames = sequence(target, 9)
    fm = FeatureMatcher(MatcherConfig(track_frames=3))
    fm.set_target(target)
    assert [fm.match(f).tracked for f in frames] == [False, True, True, True] * 2 + [False]
    # a view of another scene: the flow's forward-backward check drops the tracks, and the
    # frame is detected and matched afresh (few or no matches), not carried
    other = fm.match(textured(7))
    assert not other.tracked
    # a jump of 75 px, beyond what the flow follows: the forward flow still reports most
    # points found (wrongly), the backward flow does not bring them home, and the frame is
    # detected: its matches fit the known warp
    fm.match(frames[0])
    jump = warp_homography(8.0, 90.0, -8.0)
    m = fm.match(cv2.warpPerspective(target, jump, (W, H)))
    assert not m.tracked and len(m) >= 30
    assert np.median(np.linalg.norm(transfer(jump, m.target_px) - m.current_px, axis=1)) < 1.5
    # a new target, a reset or a new image size starts with a detection too
    fm.match(frames[0])
    assert fm.match(frames[1]).tracked
    fm.set_target(target)
    assert not fm.match(frames[2]).tracked
    fm.reset_tracking()
    assert not fm.match(frames[3]).tracked
    small = cv2.resize(frames[4], (W // 2, H // 2))
    assert not fm.match(small).tracked


def test_tracking_off_detects_every_frame(target: np.ndarray) -> None:
    frames = sequence(target, 3)
    fm = FeatureMatcher(MatcherConfig(track_frames=0))
    fm.set_target(target)
    fresh = FeatureMatcher(MatcherConfig(track_frames=0))
    fresh.set_target(target)
    for f in frames:
        m = fm.match(f)
        fresh.reset_tracking()
        ref = fresh.match(f)
        assert not m.tracked and np.array_equal(m.current_px, ref.current_px)


def test_tracking_min_fraction_forces_a_detection(target: np.ndarray) -> None:
    """Half of the view covered between two frames: fewer than track_min_fraction of the
    tracks survive, so the frame is detected; with the fraction 0 the survivors are used."""
    frames = sequence(target, 2)
    covered = frames[1].copy()
    covered[:, : W * 2 // 3] = 128
    for frac, tracked in ((0.5, False), (0.0, True)):
        fm = FeatureMatcher(MatcherConfig(track_frames=10, track_min_fraction=frac))
        fm.set_target(target)
        n0 = len(fm.match(frames[0]))
        m = fm.match(covered)
        assert m.tracked == tracked, frac
        if tracked:
            assert 8 <= len(m) < 0.5 * n0
