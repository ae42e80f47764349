"""Controllers, switching and the synthetic closed loop (paper section 7.1)."""
import math

import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st

from twoview_servo_ros.core.controllers import (ControllerConfig, EpipolarController,
                                                HomographyController, Measurement)
from twoview_servo_ros.core.frames import Pose2D
from twoview_servo_ros.core.geometry_types import TwoViewGeometry
from twoview_servo_ros.core.models import epipoles, homography, pose_from_homography
from twoview_servo_ros.core.p3dx import VelocityLimits, saturate
from twoview_servo_ros.core.switching import (HOMOGRAPHY, NO_MODEL,
                                              SwitchingController, schedule_policy)
from twoview_servo_ros.core.synthetic import SynthConfig, run_synthetic
from twoview_servo_ros.core.trajectories import (EpipolarTrajectory, HomographyTrajectory,
                                                 epipolar_pre_phase_needed)

A = 554.26


def P(x, z, deg):
    return Pose2D(x, z, math.radians(deg))


def _fd(traj, t, **kw):
    h = 1e-5
    (a1, b1), _ = traj(t + h, **kw)
    (a0, b0), _ = traj(t - h, **kw)
    return (a1 - a0) / (2 * h), (b1 - b0) / (2 * h)


@pytest.mark.parametrize('t', [0.5, 5.0, 19.0, 33.0, 41.0, 60.0, 79.0])
def test_epipolar_trajectory_derivatives(t):
    tr = EpipolarTrajectory.plan(0.0, -100.0, -150.0, 40.0, 80.0)
    assert tr.has_pre_phase
    _, d = tr(t)
    fd = _fd(tr, t)
    assert d[0] == pytest.approx(fd[0], rel=1e-4, abs=1e-6)
    assert d[1] == pytest.approx(fd[1], rel=1e-4, abs=1e-6)


def test_epipolar_trajectory_boundaries():
    tr = EpipolarTrajectory.plan(0.0, -100.0, -150.0, 40.0, 80.0)
    (ecx, etx), _ = tr(0.0)
    assert (ecx, etx) == pytest.approx((-100.0, -150.0))
    (ecx, etx), _ = tr(20.0)
    assert etx == pytest.approx(1.1 * -150.0)       # e_tx^d(T1/2): the 10 % increment
    (ecx, etx), _ = tr(40.0)
    assert ecx == pytest.approx(75.0) and etx == pytest.approx(-150.0)  # -e_tx(0)/2
    assert tr(80.0)[0] == (0.0, 0.0) and tr(200.0)[0] == (0.0, 0.0)
    assert not epipolar_pre_phase_needed(-80.0, 110.0)   # skip: T1 = 0
    assert not EpipolarTrajectory.plan(0.0, -80.0, 110.0, 40.0, 80.0).has_pre_phase


def test_homography_trajectory_eq10_to_12():
    tr = HomographyTrajectory.plan(0.0, -200.0, 2.5, 0.3, 40.0, 80.0, goal='paper')
    assert tr.has_pre_phase                       # h13 and psi disagree in sign
    (h13, h33), _ = tr(40.0)
    assert h13 == pytest.approx(200.0 * 2 / 3)    # -2/3 h13(0), eq. 12
    assert h33 == pytest.approx((2.5 + 1) / 2)    # eq. 11 at T2 / 2
    tr = tr.with_psi_T1(0.25)
    (h13, _), (dh13, _) = tr(50.0, psi=0.125, psi_dot=-0.01)
    assert h13 == pytest.approx(200.0 * 2 / 3 * 0.5)    # h13(T1) psi / psi(T1), eq. 10
    assert dh13 == pytest.approx(200.0 * 2 / 3 * -0.01 / 0.25)
    assert tr(80.0, psi=0.1)[0] == (0.0, 1.0)
    _, d = tr(20.0)
    fd = _fd(tr, 20.0)
    assert d == pytest.approx(fd, rel=1e-4, abs=1e-7)


def _meas(pose, t=0.0, d=8.0):
    e = epipoles(pose, A)
    H = homography(pose, np.array([0, 0, -1.0]), d, A)
    return Measurement(t, e[0], e[1], H[0, 2], H[2, 2], H, True, True)


@settings(max_examples=80, deadline=None)
@given(x=st.floats(-3, 3), z=st.floats(-15, -2), phi=st.floats(-0.3, 0.3),
       v=st.floats(-0.5, 0.5), w=st.floats(-0.3, 0.3))
def test_alignment_reproduces_the_active_command(x, z, phi, v, w):
    """Section 5: the inactive law, aligned, commands exactly the active velocities."""
    cfg = ControllerConfig()
    assert_alignment_reproduces(cfg, _meas(Pose2D(x, z, phi)), v, w)


def assert_alignment_reproduces(cfg, m, v, w, offset=(0.0, 0.0)) -> None:
    """Each Table 1 law (camera ``offset`` from the axle), aligned to (v, w) at the
    measurement ``m``, commands (v, w) (outside the epipolar law's damped region)."""
    for ctrl in (EpipolarController(cfg, A, camera_offset=offset),
                 HomographyController(cfg, A, camera_offset=offset)):
        if isinstance(ctrl, HomographyController):
            ctrl.update_psi(0.0, -math.atan(m.e_tx / A))
        ctrl.start(0.0, m)
        if isinstance(ctrl, EpipolarController) and abs(math.sin(math.atan(m.e_cx / A))) < 0.1:
            continue  # damped region: L_F^-1 is not invertible at e_cx = 0 exactly
        ctrl.align(3.0, m, v, w)
        ctrl.activate(3.0)
        vv, ww = ctrl.compute(3.0, m)
        assert vv == pytest.approx(v, abs=1e-9) and ww == pytest.approx(w, abs=1e-9)


def test_linearisation_inverts_table1():
    cfg = ControllerConfig()
    for pose in (P(-2, -10, -20), P(-8, -20, -10), P(5, -15, 5)):
        m = _meas(pose)
        np.testing.assert_allclose(HomographyController(cfg, A).L(m)
                                   @ HomographyController(cfg, A).Linv(m), np.eye(2),
                                   atol=1e-9)
    # the epipolar inverse is exact outside its damping band |sin(phi - psi)| < 10 eps
    m = _meas(P(-3, -6, -40))
    epi = EpipolarController(cfg, A)
    assert abs(math.sin(epi.angles(m)[0])) > 10 * math.sin(math.atan(cfg.e_singular_px / A))
    np.testing.assert_allclose(epi.L(m) @ epi.Linv(m), np.eye(2), atol=1e-9)
    # inside it, v stays bounded through e_cx = 0 (damped, not infinite)
    m0 = _meas(P(-2, -10, -20))
    m0.e_cx = 0.0
    assert np.isfinite(epi.Linv(m0)).all()


def test_controller_never_raises_on_garbage():
    ctrl = SwitchingController(ControllerConfig(), A)
    bad = [TwoViewGeometry(stamp=0.0, n_matches=0, reason='too few matches: 0 < 12'),
           TwoViewGeometry(stamp=0.1, n_matches=50, e_cx=math.nan, e_tx=1.0, f_valid=True),
           TwoViewGeometry(stamp=0.2, n_matches=50, H=np.full((3, 3), np.inf), h_valid=True),
           TwoViewGeometry(stamp=0.3, n_matches=50, H=-np.eye(3), h_valid=True)]
    for k, g in enumerate(bad):
        out = ctrl.step(0.1 * k, g)
        assert (out.v, out.w) == (0.0, 0.0) and out.delta == NO_MODEL and out.reason


@pytest.mark.parametrize('bad', [{'T1': 90.0}, {'k_c': 0.0}, {'rho': -1.0},
                                 {'d_over_nz': 8.0}, {'T2': math.nan}, {'h13_psi_gain': 0.5}])
def test_controller_config_rejects(bad):
    with pytest.raises(ValueError):
        ControllerConfig(**bad)


@settings(max_examples=300, deadline=None)
@given(v=st.floats(allow_nan=True, allow_infinity=True), w=st.floats(allow_nan=True,
       allow_infinity=True), pv=st.floats(-1.2, 1.2), pw=st.floats(-5.2, 5.2),
       dt=st.floats(0.0, 1.0))
def test_saturation_bounds_speed_and_acceleration(v, w, pv, pw, dt):
    lim = VelocityLimits()
    sv, sw = saturate(v, w, pv, pw, dt, lim)
    assert math.isfinite(sv) and math.isfinite(sw)
    assert abs(sv) <= lim.v_max and abs(sw) <= lim.w_max
    if dt > 0:
        assert abs(sv - pv) <= lim.a_max * dt + 1e-12
        assert abs(sw - pw) <= lim.alpha_max * dt + 1e-12


_frame = st.tuples(st.floats(-3.0, 3.0), st.floats(-20.0, 1.0), st.floats(-60.0, 60.0),
                   st.floats(-15.0, 15.0), st.booleans(), st.booleans())


@pytest.mark.slow
@settings(max_examples=200, deadline=None)
@given(st.lists(_frame, min_size=1, max_size=40), st.sampled_from(['pose', 'paper']))
def test_switching_commands_respect_the_limits(frames, law):
    """Random measurement sequences (poses anywhere, epipoles near e_cx = 0, either model
    missing): the switching controller's own output never exceeds |v|, |w| or the
    accelerations of the P3-DX limits."""
    lim = VelocityLimits()
    ctrl = SwitchingController(ControllerConfig(homography_law=law), A, limits=lim)
    pv = pw = 0.0
    for k, (x, z, deg, ecx, f_ok, h_ok) in enumerate(frames):
        pose = P(x, z, deg)
        H = homography(pose, np.array([0.0, 0.0, -1.0]), 8.0, A)
        _, etx = epipoles(pose, A)
        g = TwoViewGeometry(stamp=0.1 * k, n_matches=100, e_cx=ecx, e_tx=etx, H=H,
                            f_valid=f_ok, h_valid=h_ok, f_inliers=80, h_inliers=60)
        out = ctrl.step(0.1 * k, g)
        assert math.isfinite(out.v) and math.isfinite(out.w)
        assert abs(out.v) <= lim.v_max + 1e-12 and abs(out.w) <= lim.w_max + 1e-12
        if k > 0 and out.delta != NO_MODEL and out.phase != 'converged':
            assert abs(out.v - pv) <= lim.a_max * 0.1 + 1e-9
            assert abs(out.w - pw) <= lim.alpha_max * 0.1 + 1e-9
        pv, pw = out.v, out.w


# ------------------------------------------------------------------ closed loop (section 7.1)
def _run(start, **kw):
    return run_synthetic(SynthConfig(start=P(*start), **kw)).summary


STARTS = [(-2, -10, -20), (-8, -20, -10), (5, -15, 5), (1, -3, 0)]


@pytest.mark.slow
@pytest.mark.parametrize('start', STARTS)
def test_switching_mixed_noise_free(start):
    s = _run(start, scene='mixed')
    e = s['final_error']
    assert s['converged']
    assert e['position_m'] <= 0.01 and e['phi_deg'] <= 0.2, e


def _within(s, pos_m=0.05, phi_deg=1.0):
    e = s['final_error']
    return e['position_m'] <= pos_m and e['phi_deg'] <= phi_deg


@pytest.mark.slow
def test_switching_mixed_with_pixel_noise():
    """sigma = 1 px on both images (the target's noise is frozen in, as with a real target
    image), seeds 0-2 of every paper start. The rate is the claim: `twoview-servo sweep`
    measures 96.0 % of random starts within 5 cm and 1 deg (all 12 here); a failure there is
    a lateral residual the end phase gives up on, not a runaway, so every run must still end
    within 10 cm and 5 deg."""
    runs = {(st, seed): _run(st, scene='mixed', noise_px=1.0, seed=seed)
            for st in STARTS for seed in (0, 1, 2)}
    errs = {k: s['final_error'] for k, s in runs.items()}
    assert sum(_within(s) for s in runs.values()) >= 11, errs
    assert all(_within(s, 0.10, 5.0) for s in runs.values()), errs


@pytest.mark.slow
def test_other_scenes_with_pixel_noise():
    """Planar scene: every seed within 5 cm / 1 deg. General scene (no dominant plane, so
    the pose from H is biased; measured 0.8-1.5 cm over seeds 0-3, 0.7-2.5 cm over 4-7):
    every seed within 5 cm / 1 deg too."""
    planar = [_run((-2, -10, -20), scene='planar', noise_px=1.0, seed=k) for k in (0, 1)]
    general = [_run((-2, -10, -20), scene='general', noise_px=1.0, seed=k) for k in range(4)]
    assert all(_within(s) for s in planar), [s['final_error'] for s in planar]
    assert all(_within(s) for s in general), [s['final_error'] for s in general]


@pytest.mark.slow
def test_focal_length_too_long_still_converges():
    """The true focal length 25 % longer than assumed (Fig. 10a)."""
    s = _run((-2, -10, -20), scene='mixed', focal_scale=1.25)
    e = s['final_error']
    assert s['converged'] and e['position_m'] <= 0.05 and e['phi_deg'] <= 1.0, e


@pytest.mark.slow
@pytest.mark.parametrize('focal, start', [(0.75, (-2, -10, -20)), (0.75, (1, -3, 0)),
                                          (1.25, (1, -3, 0)), (0.9, (-8, -20, -10))])
def test_focal_length_25_percent_off_converges(focal, start):
    """The defaults estimate the focal length from H (``focal_online``); the runs that a wrong
    focal length breaks without it (21 cm / 11 deg, 10 cm / 26 deg, 49 cm; x0.9: 8.5 cm /
    30 deg) end within 1 cm and 0.2 deg, converged, and the estimate lands within 1 % of the
    true ratio."""
    r = run_synthetic(SynthConfig(start=P(*start), scene='mixed', focal_scale=focal))
    e = r.summary['final_error']
    assert r.summary['converged'] and e['position_m'] <= 0.01 and e['phi_deg'] <= 0.2, e
    assert r.rows[-1]['focal_scale'] == pytest.approx(focal, rel=0.01)


def _focal_after(scale, degs, band=0.1):
    """The focal scale in use by an end phase fed the exact H of a camera ``scale`` times the
    configured focal length, at headings ``degs`` (one frame each, 1 s apart)."""
    from twoview_servo_ros.core.endphase import PoseEndPhase
    c = PoseEndPhase(ControllerConfig(focal_band=band), A)
    for k, deg in enumerate(degs):
        H = homography(P(-1.0, -6.0, deg), np.array([0.0, 0.0, -1.0]), 8.0, A * scale)
        c.observe(float(k), Measurement(float(k), h13=H[0, 2], h33=H[2, 2], H=H,
                                        h_valid=True), 0.0, 0.0)
    return c.focal.scale


def test_focal_estimate_is_used_on_the_safe_side():
    """A focal length estimated shorter than the configured one is used as it is; a longer
    one only once it is more than ``focal_band`` long (noise alone reads a correct one up to
    7 % long, and a focal length used too short destabilises the posture law), and from then
    on; ``focal_band: 0`` uses the estimate on both sides."""
    degs = [-20.0, -15.0, 15.0, 20.0] * 100
    assert _focal_after(1.05, degs) == 1.0
    assert _focal_after(1.25, degs) == pytest.approx(1.25, rel=0.02)
    assert _focal_after(0.95, degs) == pytest.approx(0.95, rel=0.01)
    assert _focal_after(0.75, degs) == pytest.approx(0.75, rel=0.02)
    assert _focal_after(1.05, degs, band=0.0) == pytest.approx(1.05, rel=0.01)
    assert _focal_after(1.25, degs[:2]) == 1.0  # too little evidence yet: the configured one
    with pytest.raises(ValueError, match='focal_band'):
        ControllerConfig(focal_band=-0.1)


def test_focal_margin_reads_h_with_a_shorter_focal_length():
    """The posture law reads H with an estimated focal length shortened by its distance from
    the configured one, at most ``focal_margin``; the configured one as it is. The estimate
    itself (``focal_scale``) is not shortened."""
    from twoview_servo_ros.core.endphase import PoseEndPhase
    c = PoseEndPhase(ControllerConfig(focal_margin=0.1), A)
    assert c.focal.scale == 1.0 and c.focal.law_alpha == A
    for s, used in ((0.97, 0.97 * 0.97), (0.8, 0.8 * 0.9), (1.3, 1.3 * 0.9)):
        c.focal.scale = s
        assert c.focal.law_alpha == pytest.approx(used * A)
    c.focal.scale = 0.8
    H = homography(P(-1.0, -6.0, 10.0), np.array([0.0, 0.0, -1.0]), 8.0, A)
    m = Measurement(0.0, h13=H[0, 2], h33=H[2, 2], H=H, h_valid=True)
    assert c.pose(m) == pytest.approx(pose_from_homography(H, 0.72 * A, c.plane.d))
    c = PoseEndPhase(ControllerConfig(focal_margin=0.0), A)
    c.focal.scale = 0.8
    assert c.focal.law_alpha == pytest.approx(0.8 * A)
    with pytest.raises(ValueError, match='focal_margin'):
        ControllerConfig(focal_margin=0.6)


@pytest.mark.slow
@pytest.mark.parametrize('focal, start', [(0.9, (-2, -10, -20)), (1.2, (-2, -10, -20))])
def test_focal_length_10_and_20_percent_off_under_noise(focal, start):
    """At sigma = 1 px the focal estimate is a few per cent off either way. Used as it is, it
    lands on the unstable (long) side half the time: these runs ended 10 cm off (x0.9, timed
    out) and 15.5 cm / 47 deg off (x1.2, target lost) before ``focal_margin``."""
    r = run_synthetic(SynthConfig(start=P(*start), scene='mixed', focal_scale=focal,
                                  noise_px=1.0, seed=0))
    e = r.summary['final_error']
    assert e['position_m'] <= 0.05 and e['phi_deg'] <= 1.0, e


@pytest.mark.slow
def test_paper_homography_law_still_available():
    """homography_law: paper keeps Table 1's law with eq. 10-12 (noise-free it converges)."""
    s = _run((-2, -10, -20), scene='mixed',
             controller=ControllerConfig(homography_law='paper'))
    e = s['final_error']
    assert s['converged'] and e['position_m'] <= 0.01 and e['phi_deg'] <= 0.2, e


@pytest.mark.slow
def test_planar_scene_is_homography_throughout():
    r = run_synthetic(SynthConfig(start=P(-2, -10, -20), scene='planar'))
    assert set(r.series('delta').astype(int)) == {HOMOGRAPHY}
    e = r.summary['final_error']
    assert r.summary['converged'] and e['position_m'] <= 0.01 and e['phi_deg'] <= 0.2


@pytest.mark.slow
def test_general_scene_epipolar_then_homography():
    r = run_synthetic(SynthConfig(start=P(-2, -10, -20), scene='general'))
    d = r.series('delta').astype(int)
    assert d[0] == 1 and d[-1] == 0
    e = r.summary['final_error']
    assert r.summary['converged'] and e['position_m'] <= 0.06 and e['phi_deg'] <= 0.3


@pytest.mark.slow
def test_fixed_schedule_switches_are_continuous():
    r = run_synthetic(SynthConfig(start=P(-2, -10, -20), scene='mixed',
                                  policy=schedule_policy([10.0, 20.0, 35.0, 50.0])))
    s = r.summary
    assert len(s['switch_times_s']) >= 4
    peak_v = np.abs(r.series('v_cmd')).max()
    peak_w = np.abs(r.series('w_cmd')).max()
    assert s['max_velocity_jump_at_switch']['v_mps'] <= 0.01 * peak_v
    assert s['max_velocity_jump_at_switch']['w_radps'] <= 0.01 * peak_w
    assert s['converged']


@pytest.mark.slow
def test_principal_point_error_still_converges():
    s = _run((-2, -10, -20), scene='mixed', principal_offset_px=5.0)
    assert s['converged'] and s['final_error']['position_m'] <= 0.02
    assert s['final_error']['phi_deg'] <= 0.5


@pytest.mark.slow
def test_rho_changes_the_pace():
    """rho (the constant replacing the distance) from 0.1 m to 50 m for a 10 m start: the
    servo still converges by its own image-based verdict, to within 1 cm, but at another
    pace: v scales with rho in the epipolar law (Table 1), so with rho = 0.1 m the robot
    covers a small part of the path the 50 m run covers in the first 20 s (measured 0.10 m
    against 2.1 m)."""
    early = {}
    for rho in (0.1, 50.0):
        r = run_synthetic(SynthConfig(start=P(-2, -10, -20), scene='mixed', duration=200.0,
                                      controller=ControllerConfig(rho=rho)))
        s = r.summary
        assert s['converged'] and s['final_error']['position_m'] <= 0.01, (rho, s)
        xz = np.array([(row['x'], row['z']) for row in r.rows if row['t'] <= 20.0])
        early[rho] = float(np.sum(np.hypot(*np.diff(xz, axis=0).T)))
    assert early[0.1] < 0.25 * early[50.0], early


@pytest.mark.slow
def test_same_seed_same_run():
    a = _run((1, -3, 0), scene='mixed', noise_px=1.0, seed=4, duration=20.0)
    b = _run((1, -3, 0), scene='mixed', noise_px=1.0, seed=4, duration=20.0)
    assert a == b


def test_degenerate_scene_stops_the_robot():
    pts = np.column_stack([np.linspace(-3, 3, 30), np.zeros(30), np.full(30, 8.0)])
    s = run_synthetic(SynthConfig(start=P(1, -3, 0), duration=5.0), points=pts).summary
    assert s['path_length_m'] == 0.0 and not s['converged']


# ------------------------------------------------------------------ the posture law on H
@settings(max_examples=200, deadline=None)
@given(st.floats(-3, 3), st.floats(-20, -0.2), st.floats(-40, 40), st.floats(3, 20))
def test_pose_from_homography_inverts_eq9(x, z, deg, d_pi):
    from twoview_servo_ros.core.models import pose_from_homography
    H = homography(P(x, z, deg), np.array([0.0, 0.0, -1.0]), d_pi, A)
    xe, ze, phie = pose_from_homography(H, A, -d_pi)
    assert xe == pytest.approx(x, abs=1e-6) and ze == pytest.approx(z, abs=1e-6)
    assert phie == pytest.approx(math.radians(deg), abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.floats(-3, 3), st.floats(-20, -0.2), st.floats(-40, 40).filter(lambda d: abs(d) > 1),
       st.floats(3, 20), st.floats(0.5, 2.0))
def test_focal_evidence_recovers_the_true_focal_length(x, z, deg, d_pi, scale):
    """H of a camera whose focal length is ``scale`` times the configured one: one frame's
    least-squares terms give scale^2 exactly (eq. 9, n_x = 0)."""
    from twoview_servo_ros.core.models import focal_evidence
    H = homography(P(x, z, deg), np.array([0.0, 0.0, -1.0]), d_pi, A * scale)
    num, den = focal_evidence(H, A)
    assert num / den == pytest.approx(scale ** 2, rel=1e-6)


def _turned_plane(deg_turn):
    """Unit normal of a vertical plane ``deg_turn`` deg away from facing the target camera."""
    t = math.radians(deg_turn)
    return np.array([math.sin(t), 0.0, -math.cos(t)])


@settings(max_examples=200, deadline=None)
@given(st.floats(-3, 3), st.floats(-20, -1), st.floats(-40, 40), st.floats(3, 20),
       st.floats(0.5, 2.0), st.floats(-40, 40))
def test_plane_tilt_reads_the_planes_share_of_h31_and_h11(x, z, deg, d_pi, scale, turn):
    """Exact H and epipole of a camera ``scale`` times the configured focal length: both
    shares are 0 for a plane facing the target camera; for one turned away they are what the
    plane's n_x adds to h31 (``h31 + sin(phi) / alpha_true`` of it) and what it takes from
    ``1 - h11^2`` (``h11 - cos(phi)`` is ``e_cx v1``), whatever the focal length."""
    from hypothesis import assume
    from twoview_servo_ros.core.models import plane_tilt
    pose = P(x, z, deg)
    H = homography(pose, _turned_plane(turn), d_pi, A * scale)
    e_cx = epipoles(pose, A * scale)[0]
    # away from the symmetric views (e_cx = alpha tan(phi) / 2), where it cannot be read
    assume(abs(math.atan(e_cx / (A * scale)) - pose.phi / 2) > math.radians(2))
    assume(abs(H[2, 0]) * A > 1e-3 and 1 - H[0, 0] ** 2 > 1e-6)  # else NaN: no evidence
    v1 = H[2, 0] + math.sin(pose.phi) / (A * scale)
    h11, c = H[0, 0], math.cos(pose.phi)
    assert H[0, 0] - c == pytest.approx(e_cx * v1, rel=1e-6, abs=1e-9)  # the model itself
    # 1 - h11^2 + p h31 with p = A13 + e^2 v1 (A13 = alpha sin phi): exact in v1
    r = 1 - h11 ** 2 + (A * scale * math.sin(pose.phi) + e_cx ** 2 * v1) * H[2, 0]
    tilt, share = plane_tilt(H, e_cx)
    assert tilt == pytest.approx(v1 / H[2, 0], rel=1e-6, abs=1e-6)
    assert share == pytest.approx(r / (1 - h11 ** 2), rel=1e-6, abs=1e-6)
    if turn == 0.0:
        assert abs(tilt) < 1e-6 and abs(share) < 1e-6


def test_focal_estimate_ignores_a_plane_turned_away():
    """A correctly configured camera whose H fits a plane turned away from facing the target
    camera: eq. 9 reads such frames as a wrong focal length, 16-28 % long here (more than
    ``focal_band``: it was used, as in the rendered general scene's lost runs) or 7 % short
    (used as it is), and a plane turned 15 deg, seen far off-axis, as 43 % long (its n_x is a
    small share of h31 and a large one of 1 - h11^2), and one turned 12 deg, seen nearly
    where the views are symmetric, as 7 % short (the reverse). With the epipole the tilt
    shows, they are no evidence and the configured focal length stays; the same frames of a
    plane facing the camera, the camera 20 % short, still give the estimate."""
    from twoview_servo_ros.core.endphase import PoseEndPhase
    from twoview_servo_ros.core.models import focal_evidence

    def run(x, z, turn, scale, deg=20.0):
        c = PoseEndPhase(ControllerConfig(), A)
        num = den = 0.0
        for k in range(100):
            pose = P(x, z, deg - 0.04 * k)
            H = homography(pose, _turned_plane(turn), 8.0, A * scale)
            e_cx, e_tx = epipoles(pose, A * scale)
            n, d = focal_evidence(H, A)
            num, den = num + n, den + d
            c.observe(float(k), Measurement(float(k), e_cx, e_tx, H[0, 2], H[2, 2], H,
                                            True, True), 0.0, 0.0)
        return c.focal.scale, math.sqrt(num / den)

    s, eq9_alone = run(-1.0, -3.0, 20.0, 1.0)
    assert eq9_alone > 1.0 + ControllerConfig().focal_band
    assert s == 1.0
    s, eq9_alone = run(-1.5, -8.0, 30.0, 1.0)
    assert eq9_alone < 0.95
    assert s == 1.0
    s, eq9_alone = run(-3.0, -2.0, 15.0, 1.0, deg=25.0)
    assert eq9_alone > 1.4
    assert s == 1.0
    s, eq9_alone = run(0.5, -3.0, 12.0, 1.0, deg=25.0)
    assert eq9_alone < 0.95
    assert s == 1.0
    s, _ = run(-1.0, -3.0, 0.0, 0.8)
    assert s == pytest.approx(0.8, rel=0.01)


def test_plane_scale_learns_only_from_a_plane_facing_the_target_camera(monkeypatch):
    """``scale_online`` regresses H's position on the commanded motion, and reads the position
    as eq. 9 does (``n_x = 0``). Where the heading is H's own (no structure, or near the
    goal) a plane turned 20 deg puts its ``n_x`` into it: learnt from such frames, the plane
    distance came out 17 % short of the plane's own ``d_pi / n_z``. With the epipole the tilt
    shows (:func:`core.models.plane_tilt`), and those frames are no evidence: the prior (2x
    off) stays, as with ``scale_online`` off. A facing plane is learnt.

    The epipoles' heading would make the turned plane's position exact; its frames are kept
    out all the same, because on rendered images a large tilt is also how an H that fits no
    single plane shows (docs/limitations.md: the verdict trusts the plane distance).
    """
    import dataclasses

    from twoview_servo_ros.core.endphase import PoseEndPhase, plane
    from twoview_servo_ros.core.frames import unicycle_step

    def run(turn, structure):
        cfg = dataclasses.replace(ControllerConfig(), scale_online=True, d_over_nz=-8.0)
        c = PoseEndPhase(cfg, A)
        pose, v, w, dt = P(-1.0, -4.0, 15.0), 0.15, -0.01, 0.1
        for k in range(200):
            H = homography(pose, _turned_plane(turn), 4.0, A)
            e_cx, e_tx = epipoles(pose, A)
            c.observe(k * dt, Measurement(k * dt, e_cx, e_tx, H[0, 2], H[2, 2], H, True, True),
                      v, w, structure)
            pose = unicycle_step(pose, v, w, dt)
        return c.plane.d

    assert run(0.0, False) == pytest.approx(-4.0, rel=0.01)
    assert run(0.0, True) == pytest.approx(-4.0, rel=0.01)
    assert run(20.0, False) == -8.0
    assert run(20.0, True) == -8.0
    turned = -4.0 / math.cos(math.radians(20.0))  # d_pi / n_z of the turned plane
    monkeypatch.setattr(plane, 'SCALE_MAX_TILT', (math.inf, math.inf))
    assert run(20.0, False) / turned < 0.9  # what the test keeps out: 17 % short


def _pose_measurement(x, z, deg, d_pi=8.0):
    H = homography(P(x, z, deg), np.array([0.0, 0.0, -1.0]), d_pi, A)
    return Measurement(0.0, h13=H[0, 2], h33=H[2, 2], H=H, h_valid=True)


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-0.3, 0.3), z=st.floats(-0.6, -0.01), deg=st.floats(-15.0, 15.0),
       k=st.sampled_from([0.5, 2.0]))
@example(x=-0.048, z=-0.3, deg=0.0, k=0.5)  # the x0.5 run from (-2, -10, -20): 4.8 cm beside
def test_posture_law_steers_alike_whatever_plane_distance_is_configured(x, z, deg, k):
    """An error in ``d_over_nz`` rescales the observed pose. The law's angles do not change,
    and its fade-out zone is relative to the configured plane distance (``pose_e0``), so
    the steering is the same and only the speed scales. With the zone fixed in metres, a
    distance set at half the truth doubled the zone in true metres: the run from
    (-2, -10, -20) was left 4.8 cm beside the goal with the bearing faded to 1 %."""
    import dataclasses

    from twoview_servo_ros.core.endphase import PoseEndPhase
    m = _pose_measurement(x, z, deg)  # the true plane at 8 m
    true = PoseEndPhase(ControllerConfig(), A)
    off = PoseEndPhase(dataclasses.replace(ControllerConfig(), d_over_nz=-8.0 * k), A)
    v0, w0, i0 = true.polar(m)
    v1, w1, i1 = off.polar(m)
    assert i1['e'] == pytest.approx(k * i0['e'], rel=1e-9)
    assert w1 == pytest.approx(w0, rel=1e-6, abs=1e-9)
    assert v1 == pytest.approx(k * v0, rel=1e-6, abs=1e-12)


def test_posture_law_heads_for_the_goal_and_reverses_past_it():
    from twoview_servo_ros.core.endphase import PoseEndPhase
    c = PoseEndPhase(ControllerConfig(), A)
    v, w, info = c.polar(_pose_measurement(0.0, -2.0, 0.0))
    assert v > 0 and abs(w) < 1e-9 and not info['reverse']      # straight ahead
    v, w, info = c.polar(_pose_measurement(0.0, 0.5, 0.0))
    assert v < 0 and info['reverse']                              # past it: back up
    c = PoseEndPhase(ControllerConfig(), A)
    v, w, _ = c.polar(_pose_measurement(1.0, -3.0, 0.0))          # goal ahead, to the left
    assert v > 0 and w > 0  # phi > 0 heads towards -x (eq. 2: dx/dt = -v sin phi)


def test_posture_law_is_continuous_with_the_goal_beside_the_robot():
    """Parked 2.4 cm beside the goal, the camera (ahead of the axle) swings ahead of and behind
    it as the robot turns: the observed z crosses 0 and the goal's bearing crosses -90 deg.
    The steering must not jump there (the old law flipped the faded bearing by pi s: w jumped
    by 0.03 rad/s at the crossing, and the rendered run hunted +-1.5 deg in heading)."""
    from twoview_servo_ros.core.endphase import PoseEndPhase
    c = PoseEndPhase(ControllerConfig(), A)
    ws = [c.polar(_pose_measurement(-0.024, z, 0.5))[1] for z in (-2e-4, -1e-4, 1e-4, 2e-4)]
    steps = np.abs(np.diff(ws))
    assert steps.max() < 1e-3, ws
    # and it turns the heading home (w < 0 at phi > 0), not toward the lateral residual
    assert all(w < 0 for w in ws), ws


@pytest.mark.slow
def test_posture_law_stabilises_the_unicycle_from_poses_around_the_goal():
    """Exact pose measurements, eq. 2 integrated: the law alone brings the robot home."""
    from twoview_servo_ros.core.endphase import PoseEndPhase
    from twoview_servo_ros.core.frames import unicycle_step
    # (tolerances: within pose_e0 |d_over_nz| of the goal the bearing fades out, so a start
    # past the goal and off its axis keeps a lateral residual of a few cm and a heading of 1-2 deg)
    for start, tol, tol_deg in [((0.5, -2.0, 10.0), 0.02, 0.5), ((-0.3, -1.0, -15.0), 0.02, 0.5),
                                ((0.0, -3.0, 20.0), 0.02, 0.5), ((0.2, 0.4, 5.0), 0.05, 2.0)]:
        c = PoseEndPhase(ControllerConfig(), A)
        pose, last = P(*start), (0.0, 0.0)
        for k in range(1200):
            m = _pose_measurement(*pose[:2], math.degrees(pose.phi))
            c.observe(k * 0.1, m, *last)
            v, w = saturate(*c.compute(k * 0.1, m), *last, 0.1, VelocityLimits())
            last = (v, w)
            pose = unicycle_step(pose, v, w, 0.1)
        assert math.hypot(pose.x, pose.z) < tol and abs(math.degrees(pose.phi)) < tol_deg, pose


def _switches(policy_name: str, counts, t_end: float = 20.0) -> int:
    """Law switches over ``t_end`` s at 10 Hz of a far view whose F and H inlier counts
    alternate frame by frame as ``counts`` (pairs) says: the pose, and so the models, stay."""
    from twoview_servo_ros.core.switching import PolicyConfig
    pose = P(-1.0, -8.0, 10.0)
    H = homography(pose, np.array([0.0, 0.0, -1.0]), 8.0, A)
    ecx, etx = epipoles(pose, A)
    ctrl = SwitchingController(ControllerConfig(), A, PolicyConfig(name=policy_name))
    for k in range(int(t_end * 10)):
        f, h = counts[k % len(counts)]
        ctrl.step(0.1 * k, TwoViewGeometry(stamp=0.1 * k, n_matches=40, e_cx=ecx, e_tx=etx,
                                           H=H, f_valid=True, h_valid=True, f_inliers=f,
                                           h_inliers=h))
    return len(ctrl.switch_times)


def test_inlier_policy_does_not_chatter_on_hovering_counts():
    """Far views have a few dozen inliers, and their counts jump from frame to frame around
    the margin (here 24 and 26 F inliers against 20 H, the margin at 25): the law must not
    switch at every dwell (the rendered runs that lost the target switched 13-21 times), while
    a clear and lasting change of support still switches it."""
    assert _switches('inliers', [(24, 20), (26, 20)]) <= 1
    # epipolar support for 10 s, then clearly planar: exactly the one switch
    counts = [(40, 20)] * 100 + [(20, 20)] * 100
    assert _switches('inliers', counts) == 1


NO_REAPPROACH = ControllerConfig(reapproach_e0=0.0)


def _plane_view(t, pose):
    """The homography alone, exact, of the plane 8 m ahead seen from ``pose`` at time t."""
    H = homography(pose, np.array([0.0, 0.0, -1.0]), 8.0, A)
    return TwoViewGeometry(stamp=t, n_matches=200, e_cx=math.nan, e_tx=math.nan, H=H,
                           f_valid=False, h_valid=True, f_inliers=0, h_inliers=200)


def _first_verdict_s(pose, t_end: float = 20.0, config: ControllerConfig = ControllerConfig(),
                     phi_noise_deg: float = 0.0, seed: int = 0):
    """Servo time of the first converged verdict for a robot held still at ``pose`` (the
    homography law from the start), None within ``t_end``. The images are exact, except that
    each frame's H reads the heading with Gaussian noise of ``phi_noise_deg`` (image noise)."""
    from twoview_servo_ros.core.switching import PolicyConfig
    rng = np.random.default_rng(seed)
    ctrl = SwitchingController(config, A, PolicyConfig(name='homography'))
    for k in range(int(t_end * 10)):
        t = 0.1 * k
        seen = pose if phi_noise_deg == 0.0 else P(
            pose.x, pose.z, math.degrees(pose.phi) + rng.normal(0.0, phi_noise_deg))
        ctrl.step(t, _plane_view(t, seen))
        if ctrl.converged:
            return t
    return None


def test_verdict_tiers():
    """Inside a quarter of the tolerances (0.8 cm, 0.1 deg) the verdict takes converge_hold_s
    (2 s); inside half of them only (1.5 cm: a run hovering in image noise) it takes 5 times
    that. At 3 cm (inside the whole tolerances) it never fires while the law still drives
    the robot, here at gamma e = 4.5 mm/s: held still, it is not at rest."""
    near, band, out = (_first_verdict_s(P(0.0, z, 0.1)) for z in (-0.008, -0.015, -0.03))
    assert near is not None and 2.0 <= near < 4.0, near
    assert band is not None and 10.0 <= band < 13.0, band
    assert out is None


def _park(start, tiers=None, t_end: float = 60.0, config: ControllerConfig = NO_REAPPROACH,
          phases: set | None = None):
    """A robot moved by its own commands (unicycle, exact images of the plane, homography law
    alone): (servo time of the verdict or None, final pose); ``phases`` collects the phases
    of the controller's outputs."""
    from twoview_servo_ros.core import switching
    from twoview_servo_ros.core.frames import unicycle_step
    from twoview_servo_ros.core.switching import PolicyConfig
    ctrl = SwitchingController(config, A, PolicyConfig(name='homography'))
    saved = switching.VERDICT_TIERS
    if tiers is not None:
        switching.VERDICT_TIERS = tiers
    try:
        pose = start
        for k in range(int(t_end * 10)):
            t = 0.1 * k
            out = ctrl.step(t, _plane_view(t, pose))
            if phases is not None:
                phases.add(out.phase)
            if ctrl.converged:
                return t, pose
            pose = unicycle_step(pose, out.v, out.w, 0.1)
        return None, pose
    finally:
        switching.VERDICT_TIERS = saved


def test_verdict_fires_for_a_robot_parked_beside_the_goal():
    """The posture law cannot remove a small lateral residual (it fades the goal's bearing
    out near the goal): from 3 cm beside and 10 cm before the goal it parks 2.3 cm beside it
    and stays there. That is inside the tolerances (4 cm) and at rest, so the verdict fires;
    without the at-rest tier it never does (so rendered runs parked 1.3-3 cm off timed out).
    Parked 4.6 cm beside the goal, outside the tolerances, it must not fire."""
    from twoview_servo_ros.core.switching import VERDICT_TIERS
    t, pose = _park(P(0.03, -0.1, 0.0))
    assert t is not None and t < 40.0, t
    assert 0.02 < math.hypot(pose.x, pose.z) < 0.03, pose
    moving_tiers = tuple(tier for tier in VERDICT_TIERS if not tier[2])
    assert _park(P(0.03, -0.1, 0.0), tiers=moving_tiers)[0] is None
    t, pose = _park(P(0.06, -0.1, 0.0))
    assert t is None and math.hypot(pose.x, pose.z) > 0.04, (t, pose)


def test_reapproach_removes_a_lateral_residual_the_posture_law_leaves():
    """Parked 4.6 cm beside the goal (outside the tolerances, the verdict rightly silent:
    the test above), the controller backs off to a point behind the goal and drives at it
    anew (``reapproach_*``): it ends within a quarter of the tolerance, with the verdict, and
    said so on its phase. Without it (``reapproach_e0: 0``) it stays parked there."""
    phases: set = set()
    t, pose = _park(P(0.06, -0.1, 0.0), t_end=120.0, config=ControllerConfig(),
                    phases=phases)
    assert t is not None, pose
    assert math.hypot(pose.x, pose.z) < 0.01 and abs(math.degrees(pose.phi)) < 0.25, pose
    assert 'reapproach' in phases
    t, pose = _park(P(0.06, -0.1, 0.0), t_end=120.0)
    assert t is None and math.hypot(pose.x, pose.z) > 0.04, (t, pose)


def test_no_reapproach_inside_the_tolerances():
    """Parked 2.3 cm beside the goal (inside the tolerances, at rest) the verdict fires as
    before, with no back-off first: the re-approach is for what the verdict refuses."""
    phases: set = set()
    t, pose = _park(P(0.03, -0.1, 0.0), config=ControllerConfig(), phases=phases)
    assert t is not None and 'reapproach' not in phases, (t, phases)


def test_at_rest_does_not_depend_on_the_hold_time():
    """With ``converge_hold_s: 0`` (no waiting) the at-rest tier still needs the robot at
    rest: a robot 3 cm before the goal, driven at gamma e = 4.5 mm/s, gets no verdict."""
    import dataclasses
    cfg = dataclasses.replace(ControllerConfig(), converge_hold_s=0.0)
    assert _first_verdict_s(P(0.0, -0.03, 0.1), t_end=10.0, config=cfg) is None


def test_at_rest_sums_the_commands_not_each_frame():
    """Parked 3 cm beside the goal, the heading law answers image noise with a w of either
    sign, 0.03-0.1 deg/s here (the heading read with 0.1 deg of noise), going nowhere: the
    robot is at rest and the verdict fires (read frame by frame, that w crossed the rest bound
    of 0.025 deg/s and synthetic runs parked 2-3 cm off timed out). A heading held 0.3 deg off
    is a steady w of 0.18 deg/s: no verdict."""
    assert _first_verdict_s(P(0.03, 0.0, 0.0), t_end=60.0, phi_noise_deg=0.1) is not None
    assert _first_verdict_s(P(0.03, 0.0, 0.3), t_end=60.0) is None
