"""Signs: the analytic models (eq. 3, 9) against OpenCV estimates from projected points,
and the Table 1 derivatives against finite differences along eq. 2."""
import math

import numpy as np
import pytest
from hypothesis import assume, example, given, settings, strategies as st

from twoview_servo_ros.core.camera import PinholeCamera
from twoview_servo_ros.core.estimation import EstimatorConfig, estimate
from twoview_servo_ros.core.frames import Pose2D, paper_to_ros, ros_to_paper, unicycle_step
from twoview_servo_ros.core.models import (epipoles, fundamental, homography,
                                           homography_elements, psi_phi_from_homography,
                                           psi_principal)

CAM = PinholeCamera.from_fov(60.0)
poses = st.builds(Pose2D, st.floats(-3, 3), st.floats(-12, -1.5), st.floats(-0.35, 0.35))


def _cloud(rng, n=150):
    return np.column_stack([rng.uniform(-6, 6, n), rng.uniform(-2, 1.5, n),
                            rng.uniform(2, 14, n)])


def _plane(rng, n=120, d=8.0, tilt=0.0):
    # plane n^T X = -d with n = (sin(tilt) * 0, ..., -cos) facing the target camera
    xs, ys = rng.uniform(-8, 8, n), rng.uniform(-2.5, 1.5, n)
    zs = d + np.tan(tilt) * ys
    return np.column_stack([xs, ys, zs])


@settings(max_examples=40, deadline=None)
@given(pose=poses, seed=st.integers(0, 10_000))
def test_epipoles_match_estimated_F(pose, seed):
    rng = np.random.default_rng(seed)
    P = _cloud(rng)
    tgt, vt = CAM.project(P, Pose2D(0, 0, 0))
    cur, vc = CAM.project(P, pose)
    m = vt & vc
    assume(m.sum() >= 30)  # enough of the points in both views (hypothesis counts it)
    g = estimate(cur[m], tgt[m], CAM, EstimatorConfig(f_method='magsac', planar_ratio=1.0))
    e_cx, e_tx = epipoles(pose, CAM.alpha_x)
    assert g.n_matches == m.sum()
    # compare as angles: far-off epipoles are ill-scaled in pixels
    assert math.atan(g.e_cx / CAM.alpha_x) == pytest.approx(math.atan(e_cx / CAM.alpha_x),
                                                            abs=2e-3)
    assert math.atan(g.e_tx / CAM.alpha_x) == pytest.approx(math.atan(e_tx / CAM.alpha_x),
                                                            abs=2e-3)


@settings(max_examples=40, deadline=None)
@given(pose=poses, seed=st.integers(0, 10_000), d=st.floats(4.0, 15.0))
def test_homography_direction_and_elements(pose, seed, d):
    """p_current ~ H p_target in centred pixels, h22 = 1, matches eq. 9 (docs/design.md)."""
    rng = np.random.default_rng(seed)
    P = _plane(rng, d=d)
    tgt, vt = CAM.project(P, Pose2D(0, 0, 0))
    cur, vc = CAM.project(P, pose)
    m = vt & vc
    assume(m.sum() >= 20)  # enough of the points in both views (hypothesis counts it)
    g = estimate(cur[m], tgt[m], CAM)
    H = homography(pose, np.array([0.0, 0.0, -1.0]), d, CAM.alpha_x)
    assert g.h_valid
    np.testing.assert_allclose(g.H, H, rtol=1e-4, atol=1e-6 * CAM.alpha_x)
    h13, h33 = homography_elements(pose, -d, CAM.alpha_x)  # d_pi / n_z = -d
    assert g.h13 == pytest.approx(h13, abs=1e-3)
    assert g.h33 == pytest.approx(h33, rel=1e-5)
    # the reverse direction is a different matrix: the convention is pinned
    assert not np.allclose(np.linalg.inv(H) / np.linalg.inv(H)[1, 1], H, atol=1e-3)


@settings(max_examples=60, deadline=None)
@given(pose=poses)
def test_fundamental_annihilates_projections_and_epipoles(pose):
    rng = np.random.default_rng(0)
    P = _cloud(rng, 40)
    tgt, vt = CAM.project(P, Pose2D(0, 0, 0), cull=False)
    cur, vc = CAM.project(P, pose, cull=False)
    m = vt & vc
    F = fundamental(pose, CAM.alpha_x)
    xt = np.column_stack([CAM.centred(tgt[m]), np.ones(m.sum())])
    xc = np.column_stack([CAM.centred(cur[m]), np.ones(m.sum())])
    res = np.einsum('ij,jk,ik->i', xc, F, xt)
    assert np.abs(res).max() < 1e-9 * CAM.alpha_x ** 2
    e_cx, e_tx = epipoles(pose, CAM.alpha_x)
    assert np.abs(F @ np.array([e_tx, 0.0, 1.0])).max() < 1e-9 * max(1, abs(e_tx))
    assert np.abs(F.T @ np.array([e_cx, 0.0, 1.0])).max() < 1e-9 * max(1, abs(e_cx))


@settings(max_examples=100, deadline=None)
@given(pose=poses, v=st.floats(-1, 1), w=st.floats(-0.5, 0.5), d=st.floats(3.0, 20.0))
@example(pose=Pose2D(0.0, -2.0, 0.3098310941002351), v=1.0, w=1e-06, d=3.0)  # small |w|:
@example(pose=Pose2D(0.0, -2.0, 0.25), v=1.0, w=1e-06, d=3.0)  # once lost to cancellation
def test_table1_derivatives_match_finite_differences(pose, v, w, d):
    a, dt = CAM.alpha_x, 1e-6
    nxt = unicycle_step(pose, v, w, dt)
    prv = unicycle_step(pose, -v, -w, dt)  # backwards in time
    # epipolar, Table 1 left; rho carries the sign of z
    psi = psi_principal(pose.x, pose.z)
    rho = pose.z / math.cos(psi)
    dd = pose.phi - psi
    de_cx = -a * math.sin(dd) / (rho * math.cos(dd) ** 2) * v + a / math.cos(dd) ** 2 * w
    de_tx = -a * math.sin(dd) / (rho * math.cos(psi) ** 2) * v
    e1, e0 = epipoles(nxt, a), epipoles(prv, a)
    assert (e1[0] - e0[0]) / (2 * dt) == pytest.approx(de_cx, rel=1e-4, abs=1e-4)
    assert (e1[1] - e0[1]) / (2 * dt) == pytest.approx(de_tx, rel=1e-4, abs=1e-4)
    # homography, Table 1 right
    g = -d
    h13, h33 = homography_elements(pose, g, a)
    dh13 = a * h33 * w
    dh33 = v / g - h13 / a * w
    h1, h0 = homography_elements(nxt, g, a), homography_elements(prv, g, a)
    assert (h1[0] - h0[0]) / (2 * dt) == pytest.approx(dh13, rel=1e-4, abs=1e-4)
    assert (h1[1] - h0[1]) / (2 * dt) == pytest.approx(dh33, rel=1e-4, abs=1e-6)


def test_signs_of_rho_and_plane_gain():
    """rho < 0 while the target is ahead; d_pi / n_z < 0 for a plane ahead (docs/design.md)."""
    pose = Pose2D(-2.0, -10.0, math.radians(-20))
    psi = psi_principal(pose.x, pose.z)
    assert pose.z / math.cos(psi) < 0
    H = homography(pose, np.array([0, 0, -1.0]), 8.0, CAM.alpha_x)
    assert H[0, 2] == pytest.approx(homography_elements(pose, -8.0, CAM.alpha_x)[0])
    # third quadrant (x, z < 0, phi - psi >= 0, phi < 0), section 6: e_cx < 0 is the paper's
    # claim for its Fig. 3 example; e_tx > 0, h13 < 0 and h33 > 0 hold for the whole quadrant
    q3 = Pose2D(-1.0, -5.0, math.radians(-5))
    assert q3.phi - psi_principal(q3.x, q3.z) >= 0
    e_cx, e_tx = epipoles(q3, CAM.alpha_x)
    assert e_tx > 0
    h13, h33 = homography_elements(q3, -8.0, CAM.alpha_x)
    assert h13 < 0 and h33 > 0


@settings(max_examples=50, deadline=None)
@given(pose=poses)
def test_psi_phi_from_homography_with_nx_zero(pose):
    H = homography(pose, np.array([0, 0.2, -0.98]) / np.linalg.norm([0, 0.2, -0.98]), 8.0,
                   CAM.alpha_x)
    psi, phi = psi_phi_from_homography(H, CAM.alpha_x)
    assert phi == pytest.approx(pose.phi, abs=1e-9)
    assert psi == pytest.approx(psi_principal(pose.x, pose.z), abs=1e-9)


@given(st.floats(-50, 50), st.floats(-50, 50), st.floats(-3, 3))
def test_frame_round_trip(x, z, phi):
    p = ros_to_paper(*paper_to_ros(Pose2D(x, z, phi)))
    assert p.x == pytest.approx(x) and p.z == pytest.approx(z)
    assert math.cos(p.phi - phi) == pytest.approx(1.0)


def test_unicycle_heading_convention():
    """phi = 0 moves along +z; w > 0 turns left, towards -x (eq. 2)."""
    p = unicycle_step(Pose2D(0, 0, 0), 1.0, 0.0, 1.0)
    assert p.z == pytest.approx(1.0) and p.x == pytest.approx(0.0)
    p = unicycle_step(Pose2D(0, 0, 0), 1.0, 0.5, 1.0)
    assert p.phi > 0 and p.x < 0
