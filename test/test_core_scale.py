"""The online plane-scale estimator (core.scale) and the exit codes of the end reasons."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from twoview_servo_ros.core.frames import Pose2D, unicycle_step
from twoview_servo_ros.core.outcome import END_REASONS, exit_code
from twoview_servo_ros.core.scale import PlaneScaleEstimator


def drive(est: PlaneScaleEstimator, true_d: float, start: Pose2D, v: float, w: float,
          seconds: float, noise: float = 0.0, seed: int = 0) -> float:
    """Feed the estimator a unicycle path: H's normalised position is the true one / true_d."""
    rng = np.random.default_rng(seed)
    pose = start
    dt = 0.1
    for k in range(int(seconds / dt)):
        t = k * dt
        est.predict(t, v, pose.phi)
        u = (pose.x / true_d + rng.normal(0, noise), pose.z / true_d + rng.normal(0, noise))
        est.update(t, u)
        pose = unicycle_step(pose, v, w, dt)
    return est.estimate().d_over_nz


@settings(max_examples=25, deadline=None)
@given(true_d=st.floats(-20.0, -2.0), ratio=st.sampled_from([0.5, 2.0]),
       w=st.floats(-0.05, 0.05))
def test_scale_converges_to_the_true_plane_distance(true_d, ratio, w):
    """A prior 2x off in either direction is corrected by 10 m of commanded motion."""
    est = PlaneScaleEstimator(prior=ratio * true_d)
    d = drive(est, true_d, Pose2D(1.0, -12.0, 0.1), v=0.3, w=w, seconds=35.0)
    assert d == pytest.approx(true_d, rel=0.03)


def test_scale_with_noisy_homography_positions():
    """H's noise (1 % of the plane distance per frame) still gives the scale within 5 %."""
    est = PlaneScaleEstimator(prior=-4.0)
    d = drive(est, -8.0, Pose2D(-2.0, -10.0, -0.3), v=0.25, w=0.01, seconds=30.0,
              noise=0.01, seed=3)
    assert d == pytest.approx(-8.0, rel=0.05)


def test_prior_holds_without_motion():
    """Standing still there is no evidence: the configured value is kept."""
    est = PlaneScaleEstimator(prior=-5.0)
    d = drive(est, -10.0, Pose2D(0.5, -3.0, 0.0), v=0.0, w=0.0, seconds=20.0, noise=0.005)
    assert d == pytest.approx(-5.0, rel=0.02)
    assert est.estimate().evidence_m2 < 0.1


def test_estimate_is_bounded_by_the_ratio():
    est = PlaneScaleEstimator(prior=-2.0, ratio=2.0)
    d = drive(est, -50.0, Pose2D(0.0, -10.0, 0.0), v=0.5, w=0.0, seconds=20.0)
    assert d == pytest.approx(-4.0)


def test_bad_priors_are_rejected():
    for bad in (0.0, 3.0, math.nan):
        with pytest.raises(ValueError, match='negative'):
            PlaneScaleEstimator(prior=bad)


def test_every_end_reason_has_an_exit_code():
    codes = {r: exit_code(r) for r in END_REASONS}
    assert codes == {'converged': 0, 'timed_out': 3, 'target_lost': 3, 'no_model': 3,
                     'interrupted': 130, 'error': 1, 'bad_camera': 2}
    with pytest.raises(ValueError, match='unknown end reason'):
        exit_code('finished')


@pytest.mark.slow
@pytest.mark.parametrize('ratio,scale_online', [(0.5, False), (2.0, False), (0.5, True),
                                                (2.0, True)])
def test_verdict_does_not_fire_while_the_plane_distance_is_off(ratio, scale_online):
    """``d_over_nz`` half or twice the true plane distance biases the pose from H by that
    factor: the verdict may come late or not at all, but it must not fire away from the goal
    (5 cm / 1 deg). With the scale estimated online the estimate ends near the truth."""
    import dataclasses

    from twoview_servo_ros.core.controllers import ControllerConfig
    from twoview_servo_ros.core.metrics import success
    from twoview_servo_ros.core.synthetic import PLANE_Z, SynthConfig, run_synthetic
    ctrl = dataclasses.replace(ControllerConfig(), d_over_nz=-PLANE_Z * ratio,
                               scale_online=scale_online)
    r = run_synthetic(SynthConfig(start=Pose2D(1.0, -3.0, 0.0), controller=ctrl))
    s = r.summary
    assert (not s['converged']) or success(s), s['final_error']
    assert s['end_reason'] in ('converged', 'timed_out')
    if scale_online:  # noise-free: the online scale makes the verdict fire, and honestly
        assert s['converged'] and success(s), s['final_error']


def _law_after_driving(prior, true_d=-8.0, seconds=20.0, **cfg):
    """A posture law fed the exact H of a plane ``true_d`` away (``d_pi / n_z``)
    while the robot drives the command it is told, with ``d_over_nz`` set to ``prior``."""
    import dataclasses

    from twoview_servo_ros.core.controllers import ControllerConfig, Measurement
    from twoview_servo_ros.core.endphase import PoseEndPhase
    from twoview_servo_ros.core.models import homography
    c = PoseEndPhase(
        dataclasses.replace(ControllerConfig(), d_over_nz=prior, **cfg), 554.26)
    pose, v, w, dt = Pose2D(-1.0, -6.0, math.radians(10.0)), 0.2, -0.01, 0.1
    for k in range(int(seconds / dt)):
        H = homography(pose, np.array([0.0, 0.0, -1.0]), -true_d, 554.26)
        c.observe(k * dt, Measurement(k * dt, h13=H[0, 2], h33=H[2, 2], H=H, h_valid=True),
                  v, w)
        pose = unicycle_step(pose, v, w, dt)
    return c


def test_a_plane_distance_configured_too_short_is_replaced_by_the_learnt_one():
    """The end phase's speed is ``gamma e`` in units of the distance in use: a prior half the
    truth halved it and timed out half of 100 random starts. So the distance learnt from the
    commanded motion replaces a prior it finds more than ``scale_band`` too short, and only
    then: a prior too long (the law tolerates the faster end phase) or short by less than the
    band stays, bit for bit. ``scale_band: 3`` never replaces it (the estimate stays within
    4x); ``scale_online`` uses the estimate on both sides."""
    from twoview_servo_ros.core.controllers import ControllerConfig

    def _plane_distance_in_use(prior, **kw):
        return _law_after_driving(prior, **kw).plane.d

    assert _plane_distance_in_use(-4.0) == pytest.approx(-8.0, rel=0.02)
    assert _plane_distance_in_use(-2.5) == pytest.approx(-8.0, rel=0.02)
    assert _plane_distance_in_use(-16.0) == -16.0
    assert _plane_distance_in_use(-6.0) == -6.0  # 8 / 6 = 1.33: inside the band
    assert _plane_distance_in_use(-6.0, scale_band=0.2) == pytest.approx(-8.0, rel=0.02)
    assert _plane_distance_in_use(-4.0, scale_band=3.0) == -4.0
    assert _plane_distance_in_use(-16.0, scale_online=True) == pytest.approx(-8.0, rel=0.02)
    assert _plane_distance_in_use(-4.0, seconds=0.5) == -4.0  # no motion yet: the prior
    for bad in (-0.1, 3.5, math.nan):
        with pytest.raises(ValueError, match='scale_band'):
            ControllerConfig(scale_band=bad)


@pytest.mark.slow
@pytest.mark.parametrize('start', [(-2, -10, -20), (-8, -20, -10), (5, -15, 5)])
def test_a_plane_distance_set_at_half_the_truth_still_homes_and_says_so(start):
    """The plane distance set at half the truth, sigma = 1 px: with the prior's units
    the end phase ran at half speed and all three runs timed out (3.0-3.7 cm off, the verdict
    silent). With the learnt distance in use they converge, within 5 cm / 1 deg."""
    import dataclasses

    from twoview_servo_ros.core.controllers import ControllerConfig
    from twoview_servo_ros.core.metrics import success
    from twoview_servo_ros.core.synthetic import PLANE_Z, SynthConfig, run_synthetic
    ctrl = dataclasses.replace(ControllerConfig(), d_over_nz=-0.5 * PLANE_Z)
    s = run_synthetic(SynthConfig(start=Pose2D(start[0], start[1], math.radians(start[2])),
                                  controller=ctrl, noise_px=1.0, seed=0)).summary
    assert s['converged'] and success(s), (s['end_reason'], s['final_error'])


def test_the_fade_out_zone_stays_put_in_true_metres_when_the_learnt_distance_takes_over():
    """The observer's units change when the learnt distance replaces a short prior; the zone
    in which the goal's bearing fades out (``pose_e0`` of the plane distance) must not: with
    the zone left at the prior's, half the truth halved it in true metres, and runs parked
    with the heading 1.5-6 deg off. A learnt distance nearer than configured
    (``scale_online``) leaves the zone at the configured one's."""
    from twoview_servo_ros.core.controllers import ControllerConfig
    e0 = ControllerConfig().pose_e0
    half = _law_after_driving(-4.0)
    assert half.plane.d == pytest.approx(-8.0, rel=0.02)
    assert half.plane.fade_m == pytest.approx(e0 * 8.0, rel=0.02)  # 7 cm of true metres
    assert _law_after_driving(-4.0, seconds=0.5).plane.fade_m == pytest.approx(e0 * 4.0)
    assert _law_after_driving(-16.0).plane.fade_m == pytest.approx(e0 * 16.0)
    assert (_law_after_driving(-16.0, scale_online=True).plane.fade_m
            == pytest.approx(e0 * 16.0))
