"""Time as a robot has it: commands kept from when they act, gains per second, the observer
integrating each command from its own act time, and commands between slow frames."""
from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from twoview_servo_ros.core.controllers import ControllerConfig, Measurement
from twoview_servo_ros.core.endphase import PoseEndPhase
from twoview_servo_ros.core.frames import Pose2D, unicycle_step
from twoview_servo_ros.core.models import homography
from twoview_servo_ros.core.synthetic import SynthConfig, run_synthetic
from twoview_servo_ros.core.timeline import (REFERENCE_PERIOD_S, CommandTimeline, gain_for,
                                             noise_gain_for)

ALPHA = 554.256


def test_the_timeline_gives_each_command_from_its_act_time():
    tl = CommandTimeline()
    tl.add(0.25, 0.1, 0.0)
    tl.add(0.35, 0.2, 0.05)
    assert tl.at(0.2) == (0.0, 0.0) and tl.at(0.25) == (0.1, 0.0) and tl.at(0.4) == (0.2, 0.05)
    pieces = tl.pieces(0.2, 0.4)
    assert [p[0] for p in pieces] == pytest.approx([0.25, 0.35, 0.4])
    assert [p[1] for p in pieces] == pytest.approx([0.05, 0.1, 0.05])
    assert [p[2:] for p in pieces] == [(0.0, 0.0), (0.1, 0.0), (0.2, 0.05)]
    tl.add(0.3, 0.0, 0.0)  # a halt from 0.3 on replaces what was to come after it
    assert tl.at(0.4) == (0.0, 0.0) and len(tl) == 2
    tl.forget_before(0.32)
    assert tl.at(0.31) == (0.0, 0.0) and tl.pieces(0.32, 0.5)[0][2:] == (0.0, 0.0)


@settings(max_examples=60, deadline=None)
@given(g=st.floats(0.01, 0.99), dt=st.floats(0.01, 2.0))
def test_a_gain_per_frame_keeps_its_decay_per_second(g, dt):
    """Two frames half a period apart correct as much as one frame a period apart."""
    assert gain_for(g, REFERENCE_PERIOD_S) == g
    assert gain_for(g, REFERENCE_PERIOD_S + 1e-15) == g  # 10 Hz stamps, bit for bit
    half = gain_for(g, dt / 2.0)
    assert 1.0 - (1.0 - half) ** 2 == pytest.approx(gain_for(g, dt), rel=1e-9, abs=1e-12)
    assert 0.0 < gain_for(g, dt) <= 1.0


def _measure(pose: Pose2D) -> Measurement:
    """An exact H of the plane 8 m ahead (eq. 9), seen from ``pose``, as a measurement."""
    H = homography(pose, np.array([0.0, 0.0, -1.0]), 8.0, ALPHA)
    m = Measurement(0.0, h13=H[0, 2], h33=H[2, 2], H=H, h_valid=True)
    return m


def test_the_observer_integrates_each_command_from_when_it_acted():
    """Frames 0.1 s apart whose commands act 0.25 s after them: with the timeline the
    observer predicts the true pose; taking the last command over the whole interval (as
    lockstep does) it drifts. No correction (tiny gains) so the prediction is what shows."""
    cfg = ControllerConfig(pose_filter_xz=0.01, pose_filter_phi=0.01, focal_online=False,
                           pose_phi_epipoles_m=0.0, pose_phi_h13=False)
    truth = Pose2D(0.3, -3.0, 0.05)
    with_tl = PoseEndPhase(cfg, ALPHA)
    without = PoseEndPhase(cfg, ALPHA)
    tl = CommandTimeline()
    cmds = [(0.3 * (k % 3), 0.2 * ((k % 2) * 2 - 1)) for k in range(20)]
    dt, lat = 0.1, 0.25
    t_true = 0.0
    last = (0.0, 0.0)
    for k, (v, w) in enumerate(cmds):
        t = k * dt
        # the truth to t: piecewise, each command from its act time (unicycle, fine steps)
        while t_true < t - 1e-12:
            h = min(0.005, t - t_true)
            truth = unicycle_step(truth, *tl.at(t_true + 1e-9), h)
            t_true += h
        m = _measure(truth)
        with_tl.observe(t, m, *last, timeline=tl)
        without.observe(t, m, *last)
        tl.add(t + lat, v, w)
        last = (v, w)
    err_tl = math.hypot(with_tl.pose_estimate[0] - truth.x, with_tl.pose_estimate[1] - truth.z)
    err = math.hypot(without.pose_estimate[0] - truth.x, without.pose_estimate[1] - truth.z)
    assert err_tl < 0.02 and err > 3 * err_tl


@pytest.mark.slow
@pytest.mark.parametrize('lat', [0.2])
def test_a_run_200_ms_late_homes_and_its_verdict_is_true(lat):
    """The synthetic loop with every command acting 200 ms after its frame (the servo told
    when): within 5 cm / 1 deg of the goal where it ends, and converged."""
    for start in ((-1.2, -5.0, 4.0), (1.0, -3.0, 0.0)):
        s = run_synthetic(SynthConfig(start=Pose2D(start[0], start[1], math.radians(start[2])),
                                      noise_px=1.0, latency_s=lat)).summary
        assert s['end_reason'] == 'converged'
        assert s['final_error']['position_m'] < 0.05 and s['final_error']['phi_deg'] < 1.0


def test_synthetic_latency_must_be_whole_frames():
    with pytest.raises(ValueError, match='whole number of dt'):
        run_synthetic(SynthConfig(latency_s=0.15, duration=1.0))


def test_between_slow_frames_the_command_follows_the_prediction():
    """A 0.75 Hz camera: tick() answers between frames from the observer's predicted pose
    (only once act times are given); in lockstep it says nothing."""
    from twoview_servo_ros.core.camera import PinholeCamera
    from twoview_servo_ros.core.params import node_configs
    from twoview_servo_ros.core.pipeline import Pipeline
    from twoview_servo_ros.core.synthetic import make_scene
    cam = PinholeCamera.from_fov(60.0)
    pts = make_scene('mixed', 0)
    configs, limits = node_configs(None)

    def frame(pose):
        cur, vc = cam.project(pts, pose)
        tgt, vt = cam.project(pts, Pose2D(0.0, 0.0, 0.0))
        return cur[vc & vt], tgt[vc & vt]

    for told in (False, True):
        pipe = Pipeline(configs, cam, limits)
        pipe.start()
        pose = Pose2D(0.4, -3.0, 0.1)
        for k in range(40):
            t = k / 0.75
            pipe.step_points(*frame(pose), t, now=t + 0.1 if told else None)
            v, w = pipe.servo.ctrl.last_cmd
            pose = unicycle_step(pose, v, w, 1 / 0.75)
        t = 40 / 0.75
        ticks = [pipe.servo.tick(t + 0.1 * j) for j in range(2, 12)]
        if not told:
            assert ticks == [None] * 10
        else:
            assert all(c is not None for c in ticks)
            # the law answers the predicted pose: the commands change between the frames
            assert len({round(c[1], 6) for c in ticks}) > 1


@settings(max_examples=60, deadline=None)
@given(g=st.floats(0.01, 0.99), dt=st.floats(0.01, 5.0))
def test_a_noise_gain_keeps_the_balance_of_noise_per_frame_and_drift_per_second(g, dt):
    """The steady-state Kalman gain of a random walk: ``K^2 / (1 - K)`` in proportion to the
    frame period, the reference period's gain as it is (10 Hz bit for bit), and never more
    than the decay-per-second gain of a period longer than the reference."""
    assert noise_gain_for(g, REFERENCE_PERIOD_S) == g
    assert noise_gain_for(g, REFERENCE_PERIOD_S + 1e-15) == g
    k = noise_gain_for(g, dt)
    assert 0.0 < k < 1.0
    assert k * k / (1.0 - k) == pytest.approx(g * g / (1.0 - g) * dt / REFERENCE_PERIOD_S,
                                              rel=1e-6)
    if dt > REFERENCE_PERIOD_S:
        assert g <= k <= gain_for(g, dt) + 1e-12


def test_at_075_hz_one_bad_h_pose_moves_the_observer_by_a_third_of_its_error():
    """The paper's camera: frames 4/3 s apart. Decay per second (``gain_for``) took 75 % of
    a frame's H position and 99 % of its heading, so one bad H of a rendered frame (its
    heading 3.5 deg off: the lateral position 40 cm off) swung the observer and the law."""
    cfg = ControllerConfig(focal_online=False, pose_phi_epipoles_m=0.0, pose_phi_h13=False)
    obs = PoseEndPhase(cfg, ALPHA)
    truth = Pose2D(0.1, -1.0, 0.0)
    dt = 1.0 / 0.75
    for k in range(6):
        obs.observe(k * dt, _measure(truth), 0.0, 0.0, timeline=CommandTimeline())
    x0, _, p0 = obs.pose_estimate
    bad = Pose2D(truth.x + 0.4, truth.z, math.radians(3.5))
    obs.observe(6 * dt, _measure(bad), 0.0, 0.0, timeline=CommandTimeline())
    x1, _, p1 = obs.pose_estimate
    assert abs(x1 - x0) < 0.35 * 0.4 and abs(p1 - p0) < 0.75 * math.radians(3.5)


def _slow_pipeline(policy: str = ''):
    """A started pipeline of the defaults (the selection ``policy`` where given) and the
    exact views of the synthetic mixed scene: (pipe, frame(pose) -> (current, target))."""
    from twoview_servo_ros.core.camera import PinholeCamera
    from twoview_servo_ros.core.params import node_configs
    from twoview_servo_ros.core.pipeline import Pipeline
    from twoview_servo_ros.core.synthetic import make_scene
    cam = PinholeCamera.from_fov(60.0)
    pts = make_scene('mixed', 0)
    configs, limits = node_configs(None)
    if policy:
        configs['policy'] = dataclasses.replace(configs['policy'], name=policy)

    def frame(pose):
        cur, vc = cam.project(pts, pose)
        tgt, vt = cam.project(pts, Pose2D(0.0, 0.0, 0.0))
        return cur[vc & vt], tgt[vc & vt]

    pipe = Pipeline(configs, cam, limits)
    pipe.start()
    return pipe, frame


def test_between_slow_frames_the_outputs_are_the_measured_ones_moved_on():
    """tick() answers with the last frame's measured outputs plus what the predicted motion
    changes in them, not the outputs at the observer's pose: a 2 deg error of the observer's
    heading (14 px of epipole, ~1 m/s of Table 1's v near the goal) must not show."""
    from twoview_servo_ros.core import switching
    pipe, frame = _slow_pipeline()
    pose = Pose2D(0.4, -3.0, 0.1)
    for k in range(12):
        t = k / 0.75
        pipe.step_points(*frame(pose), t, now=t + 0.1)
    ctrl = pipe.servo.ctrl
    assert ctrl.delta == switching.EPIPOLAR
    t = 11 / 0.75

    def outputs(ctrl, heading_error):
        x, z, phi = ctrl.pose_estimate
        ctrl.end_phase.observer.pose = (x, z, phi + heading_error)
        seen = []
        compute = ctrl.epi.compute
        ctrl.epi.compute = lambda tau, m: (seen.append((m.e_cx, m.e_tx)), compute(tau, m))[1]
        assert ctrl.tick(t + 0.5) is not None
        return seen[0]

    right = outputs(copy.deepcopy(ctrl), 0.0)
    wrong = outputs(copy.deepcopy(ctrl), math.radians(2.0))  # the observer's heading off
    # at the observer's pose they would be ~20 px apart (alpha tan 2 deg); the increment
    # over the half second depends on the pose only a little
    assert wrong == pytest.approx(right, abs=3.0)


@pytest.mark.parametrize('hz', [10.0, 0.75])
def test_the_verdict_counts_frames_as_well_as_seconds(hz):
    """Parked at the goal (exact views): at 10 Hz the first tier's 2 s are 21 frames and
    decide; at 0.75 Hz 2 s are two frames, and the verdict waits for VERDICT_MIN_FRAMES."""
    from twoview_servo_ros.core import switching
    pipe, frame = _slow_pipeline('homography')
    # a small offset so that F and H are estimable: the observer sees it as within 1 cm
    pose = Pose2D(0.002, -0.004, 0.0)
    n = 0
    for k in range(400):
        t = k / hz
        r = pipe.step_points(*frame(pose), t, now=t + 0.1)
        n += 1
        if r.state['converged']:
            break
    assert r.state['converged']
    assert switching.VERDICT_MIN_FRAMES == 10
    assert n >= {10.0: 21, 0.75: 10}[hz]
