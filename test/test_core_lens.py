"""The lens and mount rectification against OpenCV's own projection of known points."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from twoview_servo_ros.core.lens import (Lens, LensError, Optics, distort_points,
                                         focal_for_hfov, lens_error, undistort_points)
from twoview_servo_ros.core.mount import (R_LINK_OPTICAL, MountConfig, R_base_optical,
                                          R_rectify)

TYPICAL = Lens('plumb_bob', (-0.25, 0.07, 0.0, 0.0, 0.0))
FISHEYE = Lens('equidistant', (0.02, -0.005, 0.0, 0.0))


def _K(f: float, w: int = 640, h: int = 480) -> np.ndarray:
    return np.array([[f, 0.0, w / 2.0], [0.0, f, h / 2.0 - 1.0], [0.0, 0.0, 1.0]])


def _scene(n: int = 300, seed: int = 0) -> np.ndarray:
    """Points ahead of a camera at the origin (optical frame), up to ~50 deg off axis."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(2.0, 12.0, n)
    return np.stack([rng.uniform(-1.1, 1.1, n) * z, rng.uniform(-0.8, 0.8, n) * z, z], 1)


def _project(X: np.ndarray, K: np.ndarray, lens: Lens, R_cam_from_level=None) -> np.ndarray:
    """OpenCV's projection of level-frame points into a camera turned by R (level -> cam)."""
    rvec = np.zeros(3) if R_cam_from_level is None else cv2.Rodrigues(R_cam_from_level)[0]
    obj = X.reshape(-1, 1, 3).astype(np.float64)
    if lens.fisheye:
        px, _ = cv2.fisheye.projectPoints(obj, rvec.reshape(1, 1, 3), np.zeros((1, 1, 3)),
                                          K, np.array(lens.d))
    else:
        px, _ = cv2.projectPoints(obj, rvec, np.zeros(3), K,
                                  np.array(lens.d) if lens.d else None)
    return px.reshape(-1, 2)


@pytest.mark.parametrize('lens', [TYPICAL, Lens('rational_polynomial',
                                                (-0.3, 0.1, 1e-3, -5e-4, 0.0, 0.05, 0.0, 0.0)),
                                  FISHEYE], ids=['plumb_bob', 'rational', 'equidistant'])
def test_undistort_inverts_opencvs_projection_of_known_points(lens):
    K = _K(focal_for_hfov(90.0 if not lens.fisheye else 120.0, 640, lens))
    X = _scene()
    raw = _project(X, K, lens)
    inside = (raw[:, 0] >= 0) & (raw[:, 0] < 640) & (raw[:, 1] >= 0) & (raw[:, 1] < 480)
    ideal = X[inside, :2] / X[inside, 2:3] @ np.diag([K[0, 0], K[1, 1]]) + K[:2, 2]
    got = undistort_points(raw[inside], K, lens)
    assert inside.sum() > 150
    np.testing.assert_allclose(got, ideal, atol=1e-3)
    # and distort_points is OpenCV's projection
    np.testing.assert_allclose(distort_points(ideal, K, lens), raw[inside], atol=1e-6)


def test_the_distortion_is_real_tens_of_pixels_at_the_border():
    """The typical lens moves border points by tens of pixels: a rectifier that ignored it
    would feed F and H points that far off."""
    K = _K(focal_for_hfov(90.0, 640, TYPICAL))
    corner = np.array([[5.0, 5.0]])
    shift = np.linalg.norm(undistort_points(corner, K, TYPICAL) - corner)
    assert shift > 40.0


@pytest.mark.parametrize('roll,pitch,yaw', [(0, 8, 0), (1.5, 15, 0), (-2, 5, 3)])
@pytest.mark.parametrize('lens', [Lens(), TYPICAL, FISHEYE],
                         ids=['pinhole', 'plumb_bob', 'equidistant'])
def test_rectified_points_are_the_level_cameras(roll, pitch, yaw, lens):
    """A tilted, distorted camera's pixels, rectified, are what a level pinhole at the same
    centre sees: K R K^-1 removes the rotation, undistortPoints the lens (eq. 3, 7-9 hold)."""
    mount = MountConfig(roll_deg=roll, pitch_deg=pitch, yaw_deg=yaw)
    K = _K(focal_for_hfov(90.0, 640, lens))
    R = R_rectify(mount)               # real optical -> level optical
    X_level = _scene(seed=1)
    raw = _project(X_level, K, lens, R.T)   # the real camera sees R^T X
    ok = (raw[:, 0] >= 0) & (raw[:, 0] < 640) & (raw[:, 1] >= 0) & (raw[:, 1] < 480)
    ok &= (X_level @ R)[:, 2] > 0.5
    level = _project(X_level[ok], K, Lens())
    got = Optics(K, lens, R).rectify(raw[ok])
    assert ok.sum() > 100
    np.testing.assert_allclose(got, level, atol=2e-3)


def test_a_pitched_mount_looks_down_and_rectify_lifts_the_horizon():
    m = MountConfig(pitch_deg=8.0)
    np.testing.assert_allclose(R_base_optical(MountConfig()), R_LINK_OPTICAL)
    z_axis = R_base_optical(m)[:, 2]
    assert z_axis[2] == pytest.approx(-math.sin(math.radians(8.0)))  # forward and down
    # a ray at the image centre of the pitched camera points below the level camera's axis
    K = _K(500.0)
    c = Optics(K, Lens(), R_rectify(m)).rectify(np.array([[320.0, 239.0]]))
    assert c[0, 1] == pytest.approx(239.0 + 500.0 * math.tan(math.radians(8.0)), abs=1e-6)


def test_identity_optics_leave_points_bit_for_bit():
    p = np.random.default_rng(3).uniform(0, 640, (50, 2)).astype(np.float32)
    out = Optics(_K(500.0), Lens.from_camera_info('plumb_bob', [0.0] * 5),
                 R_rectify(MountConfig(forward_m=0.2))).rectify(p)
    assert np.array_equal(out, p.astype(np.float64))


@pytest.mark.parametrize('model,d,words', [
    ('fisheye', [0.1] * 4, 'unknown distortion_model'),
    ('plumb_bob', [0.1, 0.2, 0.0], 'takes 5 coefficients'),
    ('equidistant', [0.1] * 5, 'takes 4 coefficients'),
    ('rational_polynomial', [0.1] * 5, 'takes 8'),
    ('plumb_bob', [math.nan, 0, 0, 0, 0], 'finite'),
    ('', [0.1, 0.0, 0.0, 0.0, 0.0], "'' takes 0"),
])
def test_bad_lenses_are_refused_by_name(model, d, words):
    assert words in lens_error(model, d)
    with pytest.raises(LensError, match=words.split()[0]):
        Lens.from_camera_info(model, d)


def test_all_zero_coefficients_are_no_distortion_whatever_the_count():
    assert Lens.from_camera_info('plumb_bob', [0.0] * 5).identity
    assert Lens.from_camera_info('', []).identity
    # a fisheye with zero coefficients is still a fisheye: r = f theta, not f tan(theta)
    fe = Lens.from_camera_info('equidistant', [0.0] * 4)
    assert fe.fisheye and not fe.identity
    K = _K(300.0)
    edge = undistort_points(np.array([[320.0 + 300.0 * math.radians(50.0), 239.0]]), K, fe)
    assert edge[0, 0] - 320.0 == pytest.approx(300.0 * math.tan(math.radians(50.0)), rel=1e-6)
    assert 'takes 4' in lens_error('equidistant', [0.0, 0.0])


@settings(max_examples=40, deadline=None)
@given(k1=st.floats(-0.35, 0.1), k2=st.floats(-0.05, 0.12), p1=st.floats(-2e-3, 2e-3),
       u=st.floats(20, 620), v=st.floats(20, 460))
def test_plumb_bob_round_trip_anywhere_in_the_image(k1, k2, p1, u, v):
    lens = Lens('plumb_bob', (k1, k2, p1, 0.0, 0.0))
    K = _K(400.0)
    # a real lens: the radial map r (1 + k1 r^2 + k2 r^4) rises over the whole image (the
    # corner is at a distorted radius of 1.0 here); past its maximum no ray images there
    r = np.linspace(0.0, 2.5, 2501)
    rd = r * (1.0 + k1 * r ** 2 + k2 * r ** 4)
    top = int(np.argmax(np.diff(rd) <= 0)) if (np.diff(rd) <= 0).any() else len(rd) - 1
    assume(rd[top] > 1.1)
    ideal = undistort_points(np.array([[u, v]]), K, lens)
    assert np.isfinite(ideal).all()
    np.testing.assert_allclose(distort_points(ideal, K, lens), [[u, v]], atol=1e-4)


def test_focal_for_hfov_puts_the_border_at_half_the_field():
    for lens, hfov in ((Lens(), 60.0), (TYPICAL, 90.0), (FISHEYE, 120.0)):
        K = _K(focal_for_hfov(hfov, 640, lens))
        ray = undistort_points(np.array([[640.0, K[1, 2]]]), K, lens, P=np.eye(3))
        assert math.degrees(math.atan(ray[0, 0])) == pytest.approx(hfov / 2.0, abs=1e-4)


def _views(mount: MountConfig, lens: Lens, pose, K: np.ndarray, seed: int = 0):
    """Raw pixels of the scene's points seen from the target (0, 0, 0) and from ``pose`` by
    a camera mounted as ``mount`` with ``lens``, both culled to the image."""
    from twoview_servo_ros.core.frames import Pose2D, world_to_camera
    from twoview_servo_ros.core.synthetic import make_scene
    X = make_scene('mixed', seed)
    R = R_rectify(mount)
    views = []
    for p in (Pose2D(0.0, 0.0, 0.0), pose):
        Xl = world_to_camera(X, p)          # the level camera's frame
        Xr = Xl @ R                         # the real, tilted camera's: R^T X
        front = Xr[:, 2] > 0.3
        px = np.full((len(X), 2), np.nan)
        px[front] = _project(Xr[front], K, lens)
        views.append(px)
    ok = np.isfinite(views[0]).all(1) & np.isfinite(views[1]).all(1)
    for px in views:
        ok &= (px[:, 0] >= 0) & (px[:, 0] < 640) & (px[:, 1] >= 0) & (px[:, 1] < 480)
    return views[1][ok], views[0][ok]


@pytest.mark.parametrize('mount,lens', [
    (MountConfig(pitch_deg=8.0), TYPICAL),
    (MountConfig(pitch_deg=15.0, roll_deg=1.5), FISHEYE)], ids=['typical', 'harsh'])
def test_the_estimator_reads_eq3_and_eq9_through_a_tilted_distorted_camera(mount, lens):
    """F's epipoles (eq. 3) and H's h13, h33 (eq. 9) of the level pinhole model, from a
    camera pitched down with a distorting lens, once the estimator rectifies the points; the
    same points taken as pinhole pixels of a level camera give other values (the 2 deg case
    of the real-camera issue already stopped the robot 6 cm off)."""
    from twoview_servo_ros.core.estimation import EstimatorConfig, TwoViewEstimator
    from twoview_servo_ros.core.camera import PinholeCamera
    from twoview_servo_ros.core.frames import Pose2D
    from twoview_servo_ros.core.lens import optics_for
    from twoview_servo_ros.core.models import epipoles, homography_elements
    f = focal_for_hfov(90.0 if not lens.fisheye else 120.0, 640, lens)
    cam = PinholeCamera(f, f, 320.0, 239.0, 640, 480)
    pose = Pose2D(-1.0, -5.0, math.radians(-12.0))
    cur, tgt = _views(mount, lens, pose, cam.K)
    assert len(cur) > 120
    cfg = EstimatorConfig()
    good = TwoViewEstimator(cam, cfg, optics_for(cam.K, lens, mount))(cur, tgt)
    bad = TwoViewEstimator(cam, cfg)(cur, tgt)
    e_cx, e_tx = epipoles(pose, f)
    h13, h33 = homography_elements(pose, -8.0, f)
    assert good.f_valid and good.h_valid
    assert good.e_cx == pytest.approx(e_cx, abs=0.5)
    assert good.e_tx == pytest.approx(e_tx, abs=0.5)
    assert good.H[0, 2] == pytest.approx(h13, abs=0.5)
    assert good.H[2, 2] == pytest.approx(h33, abs=2e-3)
    wrong = [abs(bad.e_cx - e_cx) if bad.f_valid else math.inf,
             abs(bad.H[0, 2] - h13) if bad.h_valid else math.inf]
    assert max(wrong) > 5.0
