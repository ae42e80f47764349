"""Estimation quality scores and degenerate input."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from twoview_servo_ros.core.camera import PinholeCamera
from twoview_servo_ros.core.estimation import (EstimatorConfig, TwoViewEstimator, estimate,
                                               fit_planar_fundamental)
from twoview_servo_ros.core.frames import Pose2D
from twoview_servo_ros.core.models import epipoles, homography
from twoview_servo_ros.core.synthetic import make_scene

CAM = PinholeCamera.from_fov(60.0)


def _pairs(scene, pose, noise=0.0, seed=0):
    P = make_scene(scene, seed)
    rng = np.random.default_rng(seed)
    t, vt = CAM.project(P, Pose2D(0, 0, 0), noise_px=noise, rng=rng)
    c, vc = CAM.project(P, pose, noise_px=noise, rng=rng)
    m = vt & vc
    return c[m], t[m]


def test_too_few_matches_is_flagged_not_raised():
    c, t = _pairs('mixed', Pose2D(1, -3, 0))
    g = estimate(c[:5], t[:5], CAM)
    assert not g.f_valid and not g.h_valid and 'too few matches: 5' in g.reason


def test_collinear_points_are_degenerate():
    t = np.column_stack([np.linspace(10, 600, 50), np.full(50, 240.0)])
    g = estimate(t + 3.0, t, CAM)
    assert not g.f_valid and not g.h_valid and 'collinear' in g.reason


def test_zero_baseline_flags_F_and_keeps_H():
    c, t = _pairs('general', Pose2D(0, 0, 0.05))  # pure rotation: F undefined
    g = estimate(c, t, CAM)
    assert g.h_valid and not g.f_valid and 'degenerate' in g.reason


def test_planar_scene_flags_F():
    c, t = _pairs('planar', Pose2D(-1, -6, -0.1), noise=0.5)
    g = estimate(c, t, CAM)
    assert g.h_valid and not g.f_valid


def test_mixed_scene_parallax_and_inliers():
    c, t = _pairs('mixed', Pose2D(-2, -10, math.radians(-20)), noise=0.5)
    g = estimate(c, t, CAM)
    assert g.f_valid and g.h_valid
    assert g.f_inliers > 1.3 * g.h_inliers
    assert g.parallax_px > 5.0
    assert g.f_residual_px < 1.5 and g.h_residual_px < 2.5


def test_nan_and_mismatched_input():
    c, t = _pairs('mixed', Pose2D(1, -3, 0))
    c = c.copy()
    c[:3] = np.nan
    g = estimate(c, t, CAM)
    assert g.n_matches == len(t) - 3
    g = estimate(c[:10], t[:11], CAM)
    assert not g.f_valid and 'differ' in g.reason


@pytest.mark.parametrize('method', ['planar', 'magsac', 'ransac', 'usac_accurate'])
def test_methods_recover_epipoles(method):
    pose = Pose2D(1, -3, 0)
    c, t = _pairs('general', pose, noise=0.5, seed=3)
    g = estimate(c, t, CAM, EstimatorConfig(f_method=method))
    e = epipoles(pose, CAM.alpha_x)
    assert g.f_valid, g.reason
    assert math.atan(g.e_cx / CAM.alpha_x) == pytest.approx(math.atan(e[0] / CAM.alpha_x),
                                                            abs=0.02)


def test_seeded_estimation_is_deterministic():
    c, t = _pairs('mixed', Pose2D(-2, -10, -0.3), noise=1.0)
    a = estimate(c, t, CAM, EstimatorConfig(seed=7))
    b = estimate(c, t, CAM, EstimatorConfig(seed=7))
    np.testing.assert_array_equal(a.F, b.F)
    np.testing.assert_array_equal(a.H, b.H)
    r1 = fit_planar_fundamental(c, t, 1.5, 200, 0.99, np.random.default_rng(1))
    r2 = fit_planar_fundamental(c, t, 1.5, 200, 0.99, np.random.default_rng(1))
    np.testing.assert_array_equal(r1[0], r2[0])


def test_epipole_jump_between_frames():
    est = TwoViewEstimator(CAM)
    c, t = _pairs('general', Pose2D(1, -3, 0))
    g1 = est(c, t)
    assert math.isnan(g1.epipole_jump_px)
    c2, t2 = _pairs('general', Pose2D(1, -3, 0.05))
    g2 = est(c2, t2)
    assert g2.epipole_jump_px > 5.0


@pytest.mark.parametrize('field,value', [('f_method', 'nope'), ('f_threshold_px', 0.0),
                                         ('confidence', 1.0), ('min_matches', 3)])
def test_config_validation(field, value):
    with pytest.raises(ValueError, match=field):
        EstimatorConfig(**{field: value})


@settings(max_examples=300, deadline=None, derandomize=True)
@given(n=st.integers(0, 60), seed=st.integers(0, 10_000), dup=st.integers(1, 8),
       method=st.sampled_from(['planar', 'magsac', 'ransac', 'usac_accurate', 'lmeds']),
       scale=st.sampled_from([1e-6, 1e-2, 1.0, 300.0]))
def test_estimate_never_raises(n, seed, dup, method, scale):
    """Random, duplicated and near-degenerate correspondences: a result, never an exception
    (OpenCV's USAC can assert on degenerate samples; that must not escape)."""
    rng = np.random.default_rng(seed)
    base = rng.uniform(0, 1, (max(n // dup, 1), 2)) * scale + 320.0
    cur = np.repeat(base, dup, axis=0)[:n]
    tgt = cur + rng.normal(0, 1, cur.shape) * scale * 0.01
    g = estimate(cur, tgt, CAM, EstimatorConfig(f_method=method, h_method='magsac'))
    assert g.n_matches <= n
    assert not g.f_valid or np.isfinite([g.e_cx, g.e_tx]).all()


# ------------------------------------------------------------------ planar-motion homography
def test_planar_homography_is_exact_without_noise_and_has_its_structure():
    from twoview_servo_ros.core.estimation import fit_planar_homography
    from twoview_servo_ros.core.synthetic import PLANE_Z, make_scene
    pts = make_scene('mixed', 0)
    for pose in [Pose2D(-2, -10, math.radians(-20)), Pose2D(0.3, -1.0, math.radians(3))]:
        tp, tv = CAM.project(pts, Pose2D(0, 0, 0))
        cp, cv = CAM.project(pts, pose)
        b = tv & cv
        g = estimate(cp[b], tp[b], CAM, EstimatorConfig(h_method='planar'))
        Ht = homography(pose, np.array([0.0, 0.0, -1.0]), PLANE_Z, CAM.alpha_x)
        assert g.h_valid
        np.testing.assert_allclose(g.H, Ht / Ht[1, 1], rtol=1e-6, atol=1e-9)
    H, mask = fit_planar_homography(np.zeros((1, 2)), np.zeros((1, 2)), 2.5, 100, 0.99,
                                    np.random.default_rng(0))
    assert H is None and not mask.any()


@pytest.mark.slow
def test_planar_homography_is_less_noisy_than_the_general_one():
    """sigma = 1 px, 20 frames from 10 m: the 4-unknown fit against MAGSAC's 8-unknown fit."""
    from twoview_servo_ros.core.synthetic import PLANE_Z, make_scene
    pts = make_scene('mixed', 0)
    rng = np.random.default_rng(3)
    pose = Pose2D(-2, -10, math.radians(-20))
    Ht = homography(pose, np.array([0.0, 0.0, -1.0]), PLANE_Z, CAM.alpha_x)
    err = {'planar': [], 'magsac': []}
    for _ in range(20):
        tp, tv = CAM.project(pts, Pose2D(0, 0, 0), noise_px=1.0, rng=rng)
        cp, cv = CAM.project(pts, pose, noise_px=1.0, rng=rng)
        b = tv & cv
        for meth in err:
            g = estimate(cp[b], tp[b], CAM, EstimatorConfig(h_method=meth))
            err[meth].append(abs(g.H[2, 2] - Ht[2, 2] / Ht[1, 1]))
    assert np.sqrt(np.mean(np.square(err['planar']))) < np.sqrt(np.mean(np.square(err['magsac'])))
