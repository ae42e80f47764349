"""The latency model (core/latency.py): which frames are processed, which dropped, when each
command acts; the act time's way into the pipeline; the rendered loop's world stepping."""
from __future__ import annotations

import pickle

import numpy as np
import pytest

from twoview_servo_ros.core.camera import PinholeCamera
from twoview_servo_ros.core.frames import Pose2D
from twoview_servo_ros.core.latency import FrameClock, LatencyModel, schedule
from twoview_servo_ros.core.params import node_configs
from twoview_servo_ros.core.pipeline import Pipeline
from twoview_servo_ros.core.synthetic import make_scene


def table(frames):
    """(index, dropped before it, act time) of each processed frame."""
    return [(f.index, f.dropped, f.t_act) for f in frames]


def test_zero_latency_is_lockstep():
    """Every frame processed, at its exposure, its command acting at once."""
    frames = schedule(LatencyModel(), 10.0, [False, True, True, False, True, True], 100)
    assert [f.index for f in frames] == [0, 1, 2, 3, 4, 5]
    assert all(f.dropped == 0 for f in frames)
    period = 1.0 / 10.0
    for f in frames:  # bit for bit the lockstep loop's k * dt
        assert f.t_exposure == f.t_arrival == f.t_start == f.t_act == f.index * period
    assert LatencyModel().is_zero and not LatencyModel(track_s=0.01).is_zero


def test_camera_latency_alone_drops_nothing():
    """A late camera delays every command by its latency; with no compute the pipeline is
    free before the next frame arrives, so several commands are in flight at once."""
    frames = schedule(LatencyModel(camera_s=0.25), 10.0, [False] * 8, 100)
    assert [f.index for f in frames] == list(range(8))
    assert all(f.dropped == 0 for f in frames)
    for f in frames:
        assert f.t_act == pytest.approx(0.1 * f.index + 0.25, abs=1e-12)
        assert f.t_start == f.t_arrival
    assert frames[1].t_exposure < frames[0].t_act  # exposed before the last command acted


def test_slow_detections_drop_the_frames_that_arrive_meanwhile():
    """10 Hz, camera 0.1 s, detection 0.25 s, tracking 0.03 s: a detection keeps the pipeline
    busy across frames; the newest that arrived meanwhile is processed as soon as it is free
    (keep-last-1), the older ones are dropped."""
    m = LatencyModel(camera_s=0.1, detect_s=0.25, track_s=0.03)
    kinds = [False, True, True, False, True, False]  # detect, track, track, detect, ...
    frames = schedule(m, 10.0, kinds, 100)
    got = table(frames)
    want = [(0, 0, 0.35),   # arrives 0.1, detects until 0.35; frames 1 (0.2), 2 (0.3) arrive
            (2, 1, 0.38),   # the newest, 2, starts at 0.35 (1 dropped), tracks until 0.38
            (3, 0, 0.43),   # 3 arrives 0.4, after the pipeline is free: no drop
            (4, 0, 0.75),   # 4 arrives 0.5, detects until 0.75; 5 (0.6), 6 (0.7) arrive
            (6, 1, 0.78),   # 6 at 0.75, tracked
            (7, 0, 1.05)]   # 7 arrives 0.8, detects
    assert [g[:2] for g in got] == [w[:2] for w in want]
    assert [g[2] for g in got] == pytest.approx([w[2] for w in want], abs=1e-12)
    assert frames[1].t_start == frames[0].t_act  # started the instant the pipeline was free
    assert frames[2].t_start == frames[2].t_arrival
    # the act times never go back, and no command acts before its frame arrived
    acts = [f.t_act for f in frames]
    assert acts == sorted(acts)
    assert all(f.t_act >= f.t_arrival >= f.t_exposure for f in frames)


def test_a_frame_arriving_as_the_pipeline_frees_is_processed_at_once():
    """Compute of exactly one period: each next frame arrives at the very instant the last
    command acts, and is processed (not dropped), starting then."""
    frames = schedule(LatencyModel(detect_s=0.1), 10.0, [False] * 5, 100)
    assert [f.index for f in frames] == [0, 1, 2, 3, 4]
    assert all(f.dropped == 0 and f.t_start == f.t_arrival for f in frames)


def test_many_frames_dropped_behind_a_long_detection():
    """30 Hz, detection 0.2 s: five frames arrive during it; the newest is kept."""
    frames = schedule(LatencyModel(detect_s=0.2, track_s=0.01), 30.0, [False, True, True],
                      100)
    assert table(frames)[:2] == [(0, 0, 0.2), (6, 5, pytest.approx(0.21, abs=1e-12))]
    assert frames[2].index == 7 and frames[2].dropped == 0


def test_a_slow_camera_drops_nothing_and_acts_within_the_period():
    """2 Hz: a detection (0.2 s) and the camera (0.1 s) end well inside the 0.5 s period."""
    m = LatencyModel(camera_s=0.1, detect_s=0.2, track_s=0.03)
    kinds = [False, True, True, True, False, True]
    frames = schedule(m, 2.0, kinds, 100)
    assert [f.index for f in frames] == list(range(6))
    assert all(f.dropped == 0 for f in frames)
    want = [0.5 * k + 0.1 + (0.2 if not tr else 0.03) for k, tr in enumerate(kinds)]
    assert [f.t_act for f in frames] == pytest.approx(want, abs=1e-12)
    assert [f.tracked for f in frames] == kinds


def test_the_schedule_is_a_function_of_its_inputs():
    """Same model, rate and frame kinds: the same schedule, bit for bit; the model pickles."""
    m = LatencyModel(camera_s=0.07, detect_s=0.19, track_s=0.021)
    rng = np.random.default_rng(3)
    kinds = [bool(x) for x in rng.random(200) < 0.8]
    a = schedule(m, 15.0, kinds, 10_000)
    b = schedule(pickle.loads(pickle.dumps(m)), 15.0, list(kinds), 10_000)
    assert a == b and len(a) == 200
    assert sum(f.dropped for f in a) > 0
    assert schedule(m, 15.0, kinds, 50)[-1].index < 50  # stops at the last exposure


def test_the_clock_checks_its_inputs():
    for bad in (-0.1, float('nan'), float('inf')):
        with pytest.raises(ValueError, match='latency'):
            LatencyModel(camera_s=bad)
    with pytest.raises(ValueError, match='camera_hz'):
        FrameClock(LatencyModel(), 0.0)
    clock = FrameClock(LatencyModel(detect_s=0.25), 10.0)
    assert clock.next_index() == 0
    assert clock.act_time(0, False) == 0.25 and clock.next_index() == 0  # act_time: a query
    clock.processed(0, False)
    with pytest.raises(ValueError, match='schedule says frame 2'):
        clock.processed(1, True)  # frame 1 was dropped


class _Servo:
    """A servo loop's step that records the act time it is told."""

    def __init__(self, real):
        self.real, self.told = real, []

    def step(self, g, now=None):
        self.told.append(now)
        return self.real.step(g, now)


def _points():
    camera = PinholeCamera.from_fov(60.0)
    pts = make_scene('mixed', 0)
    cur, vc = camera.project(pts, Pose2D(-1.0, -6.0, 0.1))
    tgt, vt = camera.project(pts, Pose2D(0.0, 0.0, 0.0))
    return camera, cur[vc & vt], tgt[vc & vt]


def test_the_act_time_reaches_the_servo():
    """``now``: a float, or a function of the frame's matches; None keeps lockstep."""
    camera, cur, tgt = _points()
    configs, limits = node_configs(None)
    pipe = Pipeline(configs, camera, limits)
    pipe.start()
    pipe.servo = _Servo(pipe.servo)
    r0 = pipe.step_points(cur, tgt, 0.0)
    r1 = pipe.step_points(cur, tgt, 0.1, now=0.35)
    seen = []
    r2 = pipe.step_points(cur, tgt, 0.2, now=lambda m: seen.append(m) or 0.42)
    assert (r0.now, r1.now, r2.now) == (None, 0.35, 0.42) and seen == [None]
    assert pipe.servo.told == [None, 0.35, 0.42]
    assert (r1.v, r1.w) != (0.0, 0.0)


class _World:
    """The calls a rendered loop makes on its world (physics at 240 Hz)."""

    physics_hz = 240.0

    def __init__(self):
        self.calls = []

    def step(self, dt):
        self.calls.append(('step', dt))

    def set_command(self, v, w):
        self.calls.append(('cmd', v, w))


def test_the_world_steps_whole_substeps_split_at_the_act_times():
    """Lockstep: one ``step(period)`` with the command set first, as the old loop did; with
    latency the drive is split where a command acts (at the first physics substep at or after
    it), and one acting at the frame's own time waits for that frame."""
    from collections import deque

    from twoview_servo_ros.experiments.sweep import _drive, _Substeps
    steps = _Substeps(_World())
    steps.to(0.3)
    assert steps.world.calls == [('step', 72 / 240)] and steps.done == 72
    steps.world.calls.clear()
    pending = deque([(0.3, 1.0, 0.5)])
    _drive(steps, pending, 0.4)
    assert steps.world.calls == [('cmd', 1.0, 0.5), ('step', 0.1)] and not pending
    steps.world.calls.clear()
    pending = deque([(0.45, 1.0, 0.0), (0.48, 2.0, 0.0), (0.5, 3.0, 0.0)])
    _drive(steps, pending, 0.5)
    assert steps.world.calls == [('step', 12 / 240), ('cmd', 1.0, 0.0), ('step', 8 / 240),
                                 ('cmd', 2.0, 0.0), ('step', 4 / 240)]  # 0.48 s: 115.2
    assert list(pending) == [(0.5, 3.0, 0.0)] and steps.done == 120
    steps.to(0.5)
    steps.to(0.49)  # never back
    assert steps.done == 120 and len(steps.world.calls) == 5
