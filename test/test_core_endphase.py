"""The pose-based end phase's parts, each alone (``core.endphase``): the observer, the focal
length estimate, the plane distance, the posture law with its re-approach, the tolerances;
then how the end phase and the switching controller compose them."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from twoview_servo_ros.core.controllers import (ControllerConfig, HomographyController,
                                                Measurement, goal_base_to_camera)
from twoview_servo_ros.core.endphase import (FocalLengthEstimate, PlaneScale, PoseEndPhase,
                                             PoseObserver, PostureLaw, PoseVerdict)
from twoview_servo_ros.core.endphase.observer import unicycle
from twoview_servo_ros.core.endphase.posture import REAPPROACH_REACHED
from twoview_servo_ros.core.frames import Pose2D, unicycle_step
from twoview_servo_ros.core.models import epipoles, homography, pose_from_homography
from twoview_servo_ros.core.switching import PolicyConfig, SwitchingController, TieredVerdict
from twoview_servo_ros.core.timeline import MAX_PREDICT_S, CommandTimeline

A = 554.26
FACING = np.array([0.0, 0.0, -1.0])  # the plane 8 m ahead, facing the target camera


def P(x, z, deg):
    return Pose2D(x, z, math.radians(deg))


def _meas(pose, t=0.0, d_pi=8.0, alpha=A, normal=FACING, with_f=False):
    """The exact H (and, ``with_f``, the epipoles) of the camera at ``pose``."""
    H = homography(pose, normal, d_pi, alpha)
    e_cx, e_tx = epipoles(pose, alpha) if with_f else (math.nan, math.nan)
    return Measurement(t, e_cx, e_tx, H[0, 2], H[2, 2], H, with_f, True)


def _turned(deg):
    t = math.radians(deg)
    return np.array([math.sin(t), 0.0, -math.cos(t)])


# ------------------------------------------------------------------ the observer
def test_observer_predicts_with_eq_2_and_reports_the_motion():
    """Lockstep: the command in force since the last frame, one Euler step of eq. 2; the
    first frame has no interval, and frames more than MAX_PREDICT_S apart are not bridged.
    The motion (with the heading reached) is what the plane distance dead-reckons."""
    obs = PoseObserver(ControllerConfig())
    dt, motion = obs.predict(0.0, 0.3, 0.1)
    (t_end, v, phi, w), = motion
    assert math.isnan(dt) and (t_end, v, w) == (0.0, 0.3, 0.1) and math.isnan(phi)
    assert obs.pose is None
    obs.pose = (0.2, -3.0, 0.1)
    dt, motion = obs.predict(0.1, 0.3, 0.1)
    want = unicycle((0.2, -3.0, 0.1), 0.3, 0.1, 0.1)
    assert dt == pytest.approx(0.1) and obs.pose == want
    assert motion == [(0.1, 0.3, want[2], 0.1)]
    obs.predict(0.1 + MAX_PREDICT_S + 1.0, 0.3, 0.1)
    assert obs.pose == want  # not bridged


def test_observer_integrates_each_command_from_its_act_time():
    tl = CommandTimeline()
    tl.add(0.0, 0.2, 0.0)
    tl.add(0.05, 0.0, 0.5)
    obs = PoseObserver(ControllerConfig())
    obs.predict(0.0, 0.0, 0.0, tl)
    obs.pose = (0.0, -2.0, 0.0)
    _, motion = obs.predict(0.1, 9.9, 9.9, tl)  # (v, w) are not used with a timeline
    want = unicycle(unicycle((0.0, -2.0, 0.0), 0.2, 0.0, 0.05), 0.0, 0.5, 0.05)
    assert obs.pose == pytest.approx(want) and len(motion) == 2
    assert [q[1] for q in motion] == [0.2, 0.0]


def test_observer_measures_hs_camera_pose_and_corrects_the_base_pose():
    """Without the heading helpers the measurement is H's own pose; the first correction
    takes it, the next ones move by the per-frame gains; a camera offset is undone."""
    cfg = ControllerConfig(pose_phi_epipoles_m=0.0, pose_phi_h13=False)
    off = (0.3, 0.05)
    obs = PoseObserver(cfg, off)
    cam = P(-0.5, -3.0, 8.0)
    m = _meas(cam)
    meas = obs.measure(m, False, A, -8.0, 0.07)
    assert meas == pytest.approx(tuple(cam), abs=1e-9)
    obs.correct(meas, math.nan)
    assert goal_base_to_camera(obs.pose, off) == pytest.approx(tuple(cam), abs=1e-9)
    before = obs.pose
    moved = (meas[0] + 0.1, meas[1], meas[2])
    obs.correct(moved, 0.1)
    assert obs.pose[0] - before[0] == pytest.approx(cfg.pose_filter_xz * 0.1, rel=1e-6)


def test_observer_heading_from_h13_near_the_goal():
    """Near the goal the heading comes from h13 (the translation term from the observer):
    with H's own h31 a little off, the measured heading is h13's, not h31's."""
    cfg = ControllerConfig(pose_phi_epipoles_m=0.0)
    obs = PoseObserver(cfg)
    true = P(0.01, -0.05, 1.0)
    obs.pose = tuple(true)
    m = _meas(true)
    m.H = m.H.copy()
    m.H[2, 0] += 0.2 / A  # h31 reads the heading 0.2 rad off
    plain = pose_from_homography(m.H, A, -8.0)
    meas = obs.measure(m, False, A, -8.0, 1.0)  # 5 cm from the goal, well inside 1 m
    assert abs(meas[2] - true.phi) < 0.1 * abs(plain[2] - true.phi)


def test_observer_rescales_the_cameras_position_not_the_offset():
    off = (0.3, 0.05)
    obs = PoseObserver(ControllerConfig(), off)
    obs.pose = (0.4, -2.0, 0.3)
    cx, cz, cp = goal_base_to_camera(obs.pose, off)
    obs.rescale(2.0)
    assert goal_base_to_camera(obs.pose, off) == pytest.approx((2 * cx, 2 * cz, cp))
    assert obs.pose[:2] != pytest.approx((0.8, -4.0))  # the base's is not simply doubled


def test_observer_lead_carries_the_pose_to_when_the_command_acts():
    tl = CommandTimeline()
    tl.add(0.0, 0.1, 0.0)
    obs = PoseObserver(ControllerConfig())
    obs.lead(0.0, 0.2, tl)
    assert obs.lead_pose is None and obs.current is None  # no pose yet
    obs.pose = (0.0, -1.0, 0.0)
    obs.lead(0.0, 0.2, tl)
    assert obs.current == pytest.approx((0.0, -0.98, 0.0)) and obs.pose == (0.0, -1.0, 0.0)
    obs.lead(0.0, 0.0, tl)
    assert obs.lead_pose is None and obs.current == obs.pose  # lockstep: no lead


# ------------------------------------------------------------------ the focal length
def _feed(focal, scale, degs, normal=FACING, with_f=False, pose=(-1.0, -6.0)):
    for deg in degs:
        focal.update(_meas(P(pose[0], pose[1], deg), alpha=A * scale, normal=normal,
                           with_f=with_f))
    return focal


def test_focal_estimate_uses_a_short_one_and_a_long_one_only_past_the_band():
    degs = [-20.0, -15.0, 15.0, 20.0] * 50
    short = _feed(FocalLengthEstimate(ControllerConfig(), A), 0.8, degs)
    assert short.scale == pytest.approx(0.8, rel=0.01) and short.estimate == short.scale
    long = _feed(FocalLengthEstimate(ControllerConfig(), A), 1.05, degs)
    assert long.scale == 1.0 and long.estimate == pytest.approx(1.05, rel=0.01)
    far = _feed(FocalLengthEstimate(ControllerConfig(), A), 1.3, degs)
    assert far.scale == pytest.approx(1.3, rel=0.02)


def test_focal_estimate_needs_evidence_and_focal_online():
    few = _feed(FocalLengthEstimate(ControllerConfig(), A), 0.8, [20.0])
    assert few.scale == 1.0 and math.isnan(few.estimate)
    off = _feed(FocalLengthEstimate(ControllerConfig(focal_online=False), A), 0.8,
                [20.0, -20.0] * 50)
    assert off.scale == 1.0 and math.isnan(off.estimate)


def test_focal_estimate_ignores_a_plane_turned_away():
    """With the epipole the tilt shows: such frames are no evidence."""
    degs = [20.0 - 0.04 * k for k in range(100)]
    f = _feed(FocalLengthEstimate(ControllerConfig(), A), 1.0, degs, normal=_turned(20.0),
              with_f=True, pose=(-1.0, -3.0))
    assert f.scale == 1.0 and math.isnan(f.estimate)


def test_law_alpha_is_shortened_by_its_distance_from_the_configured_one():
    f = FocalLengthEstimate(ControllerConfig(focal_margin=0.1), A)
    assert f.law_alpha == A
    f.scale = 1.3
    assert f.law_alpha == pytest.approx(1.3 * 0.9 * A)
    f.scale = 0.97
    assert f.law_alpha == pytest.approx(0.97 * 0.97 * A)


# ------------------------------------------------------------------ the plane distance
def _drive(plane, true_d=-8.0, seconds=20.0, normal=FACING, with_f=False):
    """The camera's exact position from H (in metres of the distance in use) while the
    robot drives the command it is told."""
    pose, v, w, dt = P(-1.0, -6.0, 10.0), 0.2, -0.01, 0.1
    for k in range(int(seconds / dt)):
        t = k * dt
        plane.predict(t, v, pose.phi, w)
        m = _meas(pose, t, -true_d, normal=normal, with_f=with_f)
        meas = pose_from_homography(m.H, A, plane.d)
        plane.update(t, m, meas)
        pose = unicycle_step(pose, v, w, dt)
    return plane


def test_plane_scale_replaces_a_short_prior_and_reports_what_it_learns():
    cfg = ControllerConfig()
    short = _drive(PlaneScale(dataclasses.replace(cfg, d_over_nz=-4.0)))
    assert short.d == pytest.approx(-8.0, rel=0.02)
    assert short.learnt == pytest.approx(-8.0, rel=0.02)
    long = _drive(PlaneScale(dataclasses.replace(cfg, d_over_nz=-16.0)))
    assert long.d == -16.0  # the safe side: the prior stays...
    assert long.learnt == pytest.approx(-8.0, rel=0.02)  # ...and servo/state shows the truth
    fresh = PlaneScale(cfg)
    assert fresh.d == cfg.d_over_nz and math.isnan(fresh.learnt)


def test_plane_scale_learns_only_from_a_facing_plane():
    turned = _drive(PlaneScale(dataclasses.replace(ControllerConfig(), scale_online=True)),
                    true_d=-4.0, normal=_turned(20.0), with_f=True)
    assert turned.d == -8.0 and math.isnan(turned.learnt)


def test_fade_zone_follows_the_farther_of_the_configured_and_the_learnt_distance():
    cfg = ControllerConfig()
    plane = PlaneScale(cfg)
    assert plane.fade_m == cfg.pose_e0 * 8.0
    plane.d = -12.0
    assert plane.fade_m == cfg.pose_e0 * 12.0
    plane.d = -5.0
    assert plane.fade_m == cfg.pose_e0 * 8.0


# ------------------------------------------------------------------ the tolerances
def test_verdict_within_and_outside_are_one_predicate():
    cfg = ControllerConfig(converge_pose_m=0.04, converge_phi_deg=1.0)
    v = PoseVerdict(cfg)
    for pose in [(0.0, 0.0, 0.0), (0.03, 0.0, 0.0), (0.0, 0.04, 0.0), (0.0, 0.0, 0.0175),
                 (0.0, 0.01, math.radians(1.0)), (0.05, 0.0, 0.0), (math.nan, 0.0, 0.0)]:
        assert v.outside(pose) is not v.within(pose)
    assert v.within((0.03, 0.0, 0.0)) and not v.within((0.03, 0.0, 0.0), scale=0.5)
    assert not v.within((0.0, 0.04, 0.0))  # strictly inside
    assert not v.at_goal(None) and v.at_goal((0.0, 0.0, 0.0), 0.25)
    assert v.outside((math.nan, 0.0, 0.0))


# ------------------------------------------------------------------ the posture law
def test_posture_law_heads_for_the_goal_reverses_past_it_and_drives_to_the_via_point():
    cfg = ControllerConfig()
    law = PostureLaw(cfg, PoseVerdict(cfg))
    fade = 0.07
    v, w, info = law.command((0.0, -2.0, 0.0), fade)
    assert v > 0 and abs(w) < 1e-9 and not info['reverse']
    v, _, info = law.command((0.0, 0.5, 0.0), fade)
    assert v < 0 and info['reverse']
    law = PostureLaw(cfg, PoseVerdict(cfg))
    law.via_m = 0.3  # the goal is now the point 0.3 m behind it
    v, _, info = law.command((0.0, -0.1, 0.0), fade)
    assert v < 0 and info['reverse'] and info['e'] == pytest.approx(0.2)


class _Always:
    """A verdict stand-in: the pose always outside the tolerances, or never."""

    def __init__(self, outside):
        self.answer = outside

    def outside(self, pose):
        return self.answer


def _park(law, pose, seconds, fade=0.07):
    for k in range(int(seconds * 10)):
        law.update_via(0.1 * k, pose, fade)
    return law


def test_reapproach_backs_off_only_from_where_the_verdict_refuses():
    """Parked beside the goal (its distance along the heading closed) for reapproach_after_s,
    the law's goal becomes the point reapproach_e0 fade distances behind it, once; never
    where the verdict's own predicate says inside the tolerances."""
    cfg = ControllerConfig(reapproach_after_s=2.0, reapproach_max=1)
    beside = (0.046, 0.0, 0.0)
    law = _park(PostureLaw(cfg, _Always(True)), beside, 1.9)
    assert law.via_m is None
    law = _park(PostureLaw(cfg, _Always(True)), beside, 2.2)
    assert law.via_m == pytest.approx(cfg.reapproach_e0 * 0.07) and law.reapproaches == 1
    assert _park(PostureLaw(cfg, _Always(False)), beside, 30.0).reapproaches == 0
    # the real predicate: 4.6 cm is outside 4 cm, 2.3 cm inside
    assert _park(PostureLaw(cfg, PoseVerdict(cfg)), beside, 2.2).reapproaches == 1
    assert _park(PostureLaw(cfg, PoseVerdict(cfg)), (0.023, 0.0, 0.0), 30.0).reapproaches == 0
    # off the line (the goal ahead along the heading): not parked
    assert _park(PostureLaw(cfg, _Always(True)), (0.0, -0.05, 0.0), 30.0).reapproaches == 0
    assert _park(PostureLaw(dataclasses.replace(cfg, reapproach_e0=0.0), _Always(True)),
                 beside, 30.0).reapproaches == 0


def test_reapproach_ends_near_the_via_point_or_after_its_time_out():
    cfg = ControllerConfig(reapproach_after_s=1.0, reapproach_max=2)
    law = _park(PostureLaw(cfg, _Always(True)), (0.046, 0.0, 0.0), 1.2)
    b = law.via_m
    law.update_via(2.0, (0.046, -b * (1.0 - 0.5 * REAPPROACH_REACHED), 0.0), 0.07)
    assert law.via_m is None and law.reapproaches == 1
    law = _park(PostureLaw(cfg, _Always(True)), (0.046, 0.0, 0.0), 1.2)
    law.update_via(1.2 + 4.0 / cfg.pose_gamma + 0.1, (0.046, 0.0, 0.0), 0.07)
    assert law.via_m is None


# ------------------------------------------------------------------ the composition
def test_end_phase_is_composed_not_a_table_1_law():
    c = PoseEndPhase(ControllerConfig(), A)
    assert not isinstance(c, HomographyController)
    assert c.posture.verdict is c.verdict  # one predicate for the verdict and the re-approach
    assert c.pose_estimate is None and not c.at_goal(0.0, None)


def test_end_phase_takes_the_parts_it_is_given():
    cfg = ControllerConfig(focal_online=False)
    tight = PoseVerdict(dataclasses.replace(cfg, converge_pose_m=0.001))
    c = PoseEndPhase(cfg, A, verdict=tight)
    c.observe(0.0, _meas(P(0.01, -0.01, 0.0)), 0.0, 0.0)
    assert c.pose_estimate == pytest.approx((0.01, -0.01, 0.0), abs=1e-9)
    assert not c.at_goal(0.0, None)  # 1.4 cm: inside 4 cm, not inside the 1 mm given
    assert PoseEndPhase(cfg, A).at_goal(0.0, None) is False  # nothing observed yet


def test_end_phase_rescales_its_observer_when_the_learnt_distance_takes_over():
    """A prior half the truth: once the learnt distance is in use, the observed pose is in
    true metres (exact H, the commanded motion)."""
    cfg = dataclasses.replace(ControllerConfig(), d_over_nz=-4.0)
    c = PoseEndPhase(cfg, A)
    pose, v, w, dt = P(-1.0, -6.0, 10.0), 0.2, -0.01, 0.1
    for k in range(200):
        c.observe(k * dt, _meas(pose, k * dt), v, w)
        pose = unicycle_step(pose, v, w, dt)
    assert c.plane.d == pytest.approx(-8.0, rel=0.02)
    assert c.pose_estimate[:2] == pytest.approx(tuple(pose[:2]), abs=0.05)


def test_switching_controller_says_what_its_end_phase_knows():
    pose_law = SwitchingController(ControllerConfig(), A, PolicyConfig(name='homography'))
    paper = SwitchingController(ControllerConfig(homography_law='paper'), A,
                                PolicyConfig(name='homography'))
    assert paper.end_phase is None and paper.pose_estimate is None
    assert paper.reapproaches == 0 and not paper.reapproaching
    assert paper.plane_d_over_nz == -8.0 and paper.focal_scale == 1.0
    assert pose_law.end_phase is not None and pose_law.pose_estimate is None
    H = homography(P(0.2, -2.0, 3.0), FACING, 8.0, A)
    from twoview_servo_ros.core.geometry_types import TwoViewGeometry
    g = TwoViewGeometry(stamp=0.0, n_matches=200, e_cx=math.nan, e_tx=math.nan, H=H,
                        f_valid=False, h_valid=True, f_inliers=0, h_inliers=200)
    pose_law.step(0.0, g)
    paper.step(0.0, g)
    assert pose_law.pose_estimate == pytest.approx((0.2, -2.0, math.radians(3.0)), abs=1e-6)
    assert paper.pose_estimate is None


# ------------------------------------------------------------------ the tiered verdict
def test_tiered_verdict_alone():
    """A quarter of the tolerances held for converge_hold_s and VERDICT_MIN_FRAMES frames;
    the measure is asked only while live; once given the verdict stays."""
    asked = []

    def inside(scale):
        asked.append(scale)
        return True

    v = TieredVerdict(ControllerConfig(converge_hold_s=2.0))
    for k in range(10):
        assert not v.update(0.1 * k, 0.0, 0.0, False, inside)
    assert asked == []
    k = 0
    while not v.update(1.0 + 0.1 * k, 0.0, 0.0, True, inside):
        k += 1
    assert 2.0 - 1e-9 <= 0.1 * k < 2.2
    assert v.update(5.0, 1.0, 0.0, True, lambda scale: False)  # it stays


# ------------------------------------------------------------------ on servo/state
def _servo_states(config, seconds=20.0):
    """servo/state records of a ServoLoop (homography law alone) fed the exact views of the
    plane 8 m ahead while the robot follows its commands, the last encoded and decoded."""
    from twoview_servo_ros.core.geometry_types import TwoViewGeometry
    from twoview_servo_ros.core.servo import ServoLoop
    from twoview_servo_ros.wire import layouts
    loop = ServoLoop(config, PolicyConfig(name='homography'), A)
    states = [loop.state(0.0, None, 0.0, 0.0)]  # before the start
    loop.start()
    pose = P(-1.5, -6.0, 30.0)  # turned: eq. 9 tells the focal length (phi != 0)
    for k in range(int(seconds * 10)):
        t = 0.1 * k
        H = homography(pose, FACING, 8.0, A)
        g = TwoViewGeometry(stamp=t, n_matches=200, e_cx=math.nan, e_tx=math.nan, H=H,
                            f_valid=False, h_valid=True, f_inliers=0, h_inliers=200)
        v, w, state, _ = loop.step(g)
        states.append(state)
        pose = unicycle_step(pose, v, w, 0.1)
    return states, layouts.state_from_array(layouts.state_to_array(states[-1]))


def test_servo_state_shows_the_learnt_plane_distance_and_focal_length():
    """A prior half the truth: servo/state shows the plane distance learnt (8 m) and the
    focal length estimated (the true one); NaN before the start and before any evidence;
    with Table 1's law, which learns neither, NaN throughout."""
    states, wire = _servo_states(dataclasses.replace(ControllerConfig(), d_over_nz=-4.0))
    assert math.isnan(states[0]['d_over_nz_est']) and math.isnan(states[0]['alpha_x_est'])
    assert math.isnan(states[1]['d_over_nz_est'])  # one frame: no motion yet
    assert wire['d_over_nz_est'] == pytest.approx(-8.0, rel=0.02)
    assert wire['alpha_x_est'] == pytest.approx(A, rel=0.01)
    _, paper = _servo_states(ControllerConfig(homography_law='paper'), seconds=3.0)
    assert math.isnan(paper['d_over_nz_est']) and math.isnan(paper['alpha_x_est'])
