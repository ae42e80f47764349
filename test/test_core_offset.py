"""The camera's optical centre off the wheel axle: ``offset = (l, s)``, metres forward and left
of the axle midpoint (``base_link``), the camera level and looking along the heading.

The camera centre is ``c = b + l h(phi) + s left(phi)`` with ``h = (-sin phi, cos phi)`` and
``left = (-cos phi, -sin phi)`` in the paper frame, so it moves at ``(v - s w) h + l w left``;
Table 1's laws become ``dy/dt = L N (v, w)`` (``core.controllers``), the pose law's state is the
base pose in the goal-base frame, and the synthetic loop puts its camera at ``base + offset``.
"""
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st
# at the top: imported inside a hypothesis test, its @given tests would nest in this one's
from test_core_control import assert_alignment_reproduces

from twoview_servo_ros.core.controllers import (ControllerConfig, EpipolarController,
                                                HomographyController, Measurement,
                                                camera_to_goal_base, goal_base_to_camera)
from twoview_servo_ros.core.endphase import PoseEndPhase
from twoview_servo_ros.core.frames import Pose2D, unicycle_step
from twoview_servo_ros.core.models import (epipoles, homography, homography_elements,
                                           psi_principal)
from twoview_servo_ros.core.scale import PlaneScaleEstimator
from twoview_servo_ros.core.synthetic import SynthConfig, camera_pose, run_synthetic

A = 554.26
N_PLANE = np.array([0.0, 0.0, -1.0])

offsets = st.tuples(st.floats(-0.5, 0.5), st.floats(-0.3, 0.3))


def P(x, z, deg):
    return Pose2D(x, z, math.radians(deg))


def _cam(base: Pose2D, offset) -> Pose2D:
    """The camera pose in the target camera's frame for a base pose in the goal-base frame."""
    return Pose2D(*goal_base_to_camera(tuple(base), offset))


def _meas(cam: Pose2D, g: float) -> Measurement:
    """The exact outputs (eq. 3, eq. 9) of a camera at ``cam``, plane gain ``g = d_pi / n_z``."""
    e_cx, e_tx = epipoles(cam, A)
    H = homography(cam, N_PLANE, -g, A)
    return Measurement(0.0, e_cx, e_tx, H[0, 2], H[2, 2], H, True, True)


# ------------------------------------------------------------------ kinematics
@settings(max_examples=100, deadline=None)
@given(x=st.floats(-3, 3), z=st.floats(-15, -2), phi=st.floats(-0.5, 0.5),
       v=st.floats(-1, 1), w=st.floats(-0.5, 0.5), off=offsets)
def test_the_camera_moves_forward_at_v_minus_s_w_and_left_at_l_w(x, z, phi, v, w, off):
    """d c / dt = (v - s w) h(phi) + l w left(phi) along eq. 2 (central differences)."""
    l, s = off
    dt = 1e-6
    base = Pose2D(x, z, phi)
    c1 = camera_pose(unicycle_step(base, v, w, dt), off)
    c0 = camera_pose(unicycle_step(base, -v, -w, dt), off)
    h = np.array([-math.sin(phi), math.cos(phi)])
    left = np.array([-math.cos(phi), -math.sin(phi)])
    want = (v - s * w) * h + l * w * left
    got = np.array([c1.x - c0.x, c1.z - c0.z]) / (2 * dt)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-7)


@settings(max_examples=150, deadline=None)
@given(x=st.floats(-3, 3), z=st.floats(-15, -2), phi=st.floats(-0.5, 0.5),
       v=st.floats(-1, 1), w=st.floats(-0.5, 0.5), off=offsets, d_pi=st.floats(3.0, 20.0))
def test_table1_with_offset_matches_finite_differences(x, z, phi, v, w, off, d_pi):
    """The outputs of the camera's analytic models (eq. 3, eq. 9), differentiated along the
    camera's true motion (the base by eq. 2), are ``L_eff (v, w)`` of both laws, with the
    true distance for rho (as test_core_models does for the on-axle laws)."""
    base = Pose2D(x, z, phi)
    cam = _cam(base, off)
    assume(cam.z < -1.0)
    g = -d_pi
    dt = 1e-6
    nxt, prv = _cam(unicycle_step(base, v, w, dt), off), _cam(unicycle_step(base, -v, -w, dt), off)
    m = _meas(cam, g)
    cfg = ControllerConfig(d_over_nz=g)
    # epipolar: rho is the camera's signed distance (the sign of z)
    epi = EpipolarController(cfg, A, camera_offset=off)
    epi.rho = cam.z / math.cos(psi_principal(cam.x, cam.z))
    assume(abs(math.sin(epi.angles(m)[0])) > 1e-2)  # L_eff has cot(phi - psi)
    de = epi.L(m) @ np.array([v, w])
    e1, e0 = epipoles(nxt, A), epipoles(prv, A)
    assert (e1[0] - e0[0]) / (2 * dt) == pytest.approx(de[0], rel=1e-4, abs=1e-4)
    assert (e1[1] - e0[1]) / (2 * dt) == pytest.approx(de[1], rel=1e-4, abs=1e-4)
    # homography: the configured d_over_nz is the true one
    dh = HomographyController(cfg, A, camera_offset=off).L(m) @ np.array([v, w])
    h1, h0 = homography_elements(nxt, g, A), homography_elements(prv, g, A)
    assert (h1[0] - h0[0]) / (2 * dt) == pytest.approx(dh[0], rel=1e-4, abs=1e-4)
    assert (h1[1] - h0[1]) / (2 * dt) == pytest.approx(dh[1], rel=1e-4, abs=1e-6)


def test_the_offset_laws_invert_l_eff():
    """Linv is L_eff^-1 (the epipolar one outside its damping band), and the offset changes
    the command: the laws use it."""
    cfg = ControllerConfig()
    off = (0.3, 0.05)
    for base in (P(-2, -10, -20), P(-8, -20, -10), P(5, -15, 5), P(-3, -6, -40)):
        m = _meas(_cam(base, off), cfg.d_over_nz)
        hom = HomographyController(cfg, A, camera_offset=off)
        np.testing.assert_allclose(hom.L(m) @ hom.Linv(m), np.eye(2), atol=1e-9)
        assert not np.allclose(hom.Linv(m), HomographyController(cfg, A).Linv(m))
    m = _meas(_cam(P(-3, -6, -40), off), cfg.d_over_nz)
    epi = EpipolarController(cfg, A, camera_offset=off)
    assert abs(math.sin(epi.angles(m)[0])) > 10 * math.sin(math.atan(cfg.e_singular_px / A))
    np.testing.assert_allclose(epi.L(m) @ epi.Linv(m), np.eye(2), atol=1e-9)
    assert not np.allclose(epi.Linv(m), EpipolarController(cfg, A).Linv(m))
    # damped through e_cx = 0: bounded
    m.e_cx = 0.0
    assert np.isfinite(epi.Linv(m)).all()


@settings(max_examples=80, deadline=None)
@given(x=st.floats(-3, 3), z=st.floats(-15, -2), phi=st.floats(-0.3, 0.3),
       v=st.floats(-0.5, 0.5), w=st.floats(-0.3, 0.3), off=offsets)
def test_alignment_with_offset_reproduces_the_active_command(x, z, phi, v, w, off):
    """Section 5 with the offset: align() inverts what compute() applies (N^-1 included)."""
    cfg = ControllerConfig()
    cam = _cam(Pose2D(x, z, phi), off)
    assume(cam.z < -1.0)
    assert_alignment_reproduces(cfg, _meas(cam, cfg.d_over_nz), v, w, off)


# ------------------------------------------------------------------ camera <-> base
@given(x=st.floats(-20, 20), z=st.floats(-20, 20), phi=st.floats(-3.1, 3.1), off=offsets)
def test_camera_and_base_poses_round_trip(x, z, phi, off):
    p = (x, z, phi)
    assert camera_to_goal_base(goal_base_to_camera(p, off), off) == pytest.approx(p, abs=1e-9)
    assert goal_base_to_camera(camera_to_goal_base(p, off), off) == pytest.approx(p, abs=1e-9)
    # the synthetic world is the goal-base frame: its camera, seen from the target camera
    # (the camera with the base at the goal; parallel axes), is goal_base_to_camera's
    c, c0 = camera_pose(Pose2D(*p), off), camera_pose(Pose2D(0.0, 0.0, 0.0), off)
    seen = (c.x - c0.x, c.z - c0.z, c.phi)
    assert seen == pytest.approx(goal_base_to_camera(p, off), abs=1e-9)


def test_the_goal_base_pose_maps_to_zero():
    """The target camera (base at the goal) is at (0, 0, 0) in its own frame; the goal base
    pose there is (s, -l): right of the camera when it is mounted left, behind it."""
    off = (0.3, 0.05)
    assert camera_to_goal_base((0.0, 0.0, 0.0), off) == pytest.approx((0.0, 0.0, 0.0))
    assert goal_base_to_camera((0.0, 0.0, 0.0), off) == pytest.approx((0.0, 0.0, 0.0))
    assert camera_pose(Pose2D(0.0, 0.0, 0.0), off) == pytest.approx((-0.05, 0.3, 0.0))
    # the camera turned in place on the target camera's spot: the base is not at the goal
    xb, zb, _ = camera_to_goal_base((0.0, 0.0, math.radians(10)), (0.3, 0.0))
    assert math.hypot(xb, zb) == pytest.approx(2 * 0.3 * math.sin(math.radians(5)))
    assert camera_to_goal_base((1.0, -2.0, 0.3), (0.0, 0.0)) == (1.0, -2.0, 0.3)


@pytest.mark.parametrize('base', [P(-1.0, -4.0, -10), P(0.5, -2.0, 15), P(0.02, -0.03, 3)])
def test_pose_law_estimates_the_base_pose(base):
    """Fed the camera's exact H, the pose law's observer holds the BASE pose in the goal-base
    frame (the h13 heading helper, which reads the camera's position, included)."""
    off = (0.3, 0.05)
    cfg = ControllerConfig(focal_online=False)
    c = PoseEndPhase(cfg, A, camera_offset=off)
    m = _meas(_cam(base, off), cfg.d_over_nz)
    for k in range(3):
        m.t = float(k)
        c.observe(float(k), m, 0.0, 0.0)
    assert c.pose_estimate == pytest.approx(tuple(base), abs=1e-9)
    on_axle = PoseEndPhase(cfg, A)
    on_axle.observe(0.0, m, 0.0, 0.0)
    assert on_axle.pose_estimate == pytest.approx(tuple(_cam(base, off)), abs=1e-9)


def test_pose_law_verdict_at_the_goal_base_pose():
    """The camera at the taught pose (the base at the goal) is at the goal; the camera on the
    taught spot but turned 4 deg (the base 2 cm off and 4 deg) is not."""
    off = (0.3, 0.0)
    cfg = ControllerConfig(focal_online=False)
    for cam, want in ((Pose2D(0.0, 0.0, 0.0), True), (P(0.0, 0.0, 4.0), False)):
        c = PoseEndPhase(cfg, A, camera_offset=off)
        c.observe(0.0, _meas(cam, cfg.d_over_nz), 0.0, 0.0)
        assert c.at_goal(0.0, None) is want


# ------------------------------------------------------------------ the plane distance
def _drive_scale(offset_told, true_d=-8.0, off=(0.3, 0.05), v=0.1, w=0.2, seconds=40.0):
    """H's normalised camera position along a tight turn of the base, fed to an estimator
    with a prior 30 % short; the estimate."""
    est = PlaneScaleEstimator(prior=0.7 * true_d, offset=offset_told)
    base = Pose2D(1.0, -4.0, 0.0)
    dt = 0.1
    for k in range(int(seconds / dt)):
        t = k * dt
        est.predict(t, v, base.phi, w)
        cam = _cam(base, off)
        est.update(t, (cam.x / true_d, cam.z / true_d))
        base = unicycle_step(base, v, w, dt)
    return est.estimate().d_over_nz


def test_plane_scale_dead_reckons_the_camera():
    """On a turn (radius 0.5 m) the camera's motion is not the base's: with the offset the
    estimate is the true distance; without it, it is biased (measured: -8.74 m for -8)."""
    assert _drive_scale((0.3, 0.05)) == pytest.approx(-8.0, rel=0.01)
    assert abs(_drive_scale((0.0, 0.0)) + 8.0) > 0.5
    est = PlaneScaleEstimator(prior=-8.0)
    est.predict(0.0, 0.5, 0.2, 0.3)
    est.predict(0.1, 0.5, 0.2, 0.3)
    ref = PlaneScaleEstimator(prior=-8.0)
    ref.predict(0.0, 0.5, 0.2)
    ref.predict(0.1, 0.5, 0.2)
    assert np.array_equal(est.r, ref.r)  # no offset: w does not enter


# ------------------------------------------------------------------ closed loop
def _run(start, **kw):
    return run_synthetic(SynthConfig(start=P(*start), scene='mixed', noise_px=1.0, **kw)).summary


def _within(s, pos_m=0.05, phi_deg=1.0):
    e = s['final_error']
    return e['position_m'] <= pos_m and e['phi_deg'] <= phi_deg


@pytest.mark.slow
@pytest.mark.parametrize('start', [(-2, -10, -20), (1, -3, 0)])
@pytest.mark.parametrize('offset', [(0.2, 0.0), (0.3, 0.03)])
def test_closed_loop_with_the_camera_off_the_axle(start, offset):
    """sigma = 1 px, seed 0: the BASE ends within 5 cm / 1 deg and the verdict says so.
    Measured: (-2, -10, -20) 4.6 cm / 0.14 deg with (0.2, 0), 4.9 cm / 0.13 deg with
    (0.3, 0.03) (the same seed on the axle: 4.5 cm / 0.13 deg, a lateral residual);
    (1, -3, 0) 1.0 cm / 0.09 deg and 1.4 cm / 0.07 deg."""
    s = _run(start, camera_offset=offset)
    assert s['converged'] and _within(s), s['final_error']


@pytest.mark.slow
def test_a_controller_told_the_camera_is_on_the_axle_does_worse():
    """The camera 0.3 m ahead of the axle, from (1, -3, 0), sigma = 1 px, seed 0: told the
    offset, the base ends 4.4 cm / 0.14 deg off, converged; told (0, 0), the law answers the
    camera's sideways motion with the wrong v and the posture law steers a point that is not a
    unicycle, and the observer's pose is not the base's, so the verdict never comes. Measured:
    before the re-approach 13 cm / 58 deg off, the target lost; with it the robot backs off and
    ends 1.5 cm / 0.02 deg off, but timed out, never claiming it."""
    told = _run((1, -3, 0), camera_offset=(0.3, 0.0))
    assert told['converged'] and _within(told), told['final_error']
    blind = _run((1, -3, 0), camera_offset=(0.3, 0.0), servo_offset=(0.0, 0.0))
    assert not blind['converged'], blind['final_error']


def test_zero_offset_is_the_default_bit_for_bit():
    """offset (0, 0), passed to the servo and the camera, is exactly the run without it."""
    base = dict(start=P(1, -3, 0), noise_px=1.0, duration=15.0)
    a = run_synthetic(SynthConfig(**base)).rows
    b = run_synthetic(SynthConfig(camera_offset=(0.0, 0.0), servo_offset=(0.0, 0.0),
                                  **base)).rows
    assert len(a) == len(b) and repr(a) == repr(b)  # repr: exact floats, NaN equal to NaN
