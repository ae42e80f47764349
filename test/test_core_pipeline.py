"""The pipeline's own contract: its stages, its wire and its timing hooks."""
from __future__ import annotations

import numpy as np
import pytest

from twoview_servo_ros.core import timing
from twoview_servo_ros.core.camera import PinholeCamera
from twoview_servo_ros.core.frames import Pose2D
from twoview_servo_ros.core.params import node_configs
from twoview_servo_ros.core.pipeline import Float32Wire, Pipeline
from twoview_servo_ros.core.synthetic import make_scene

CAMERA = PinholeCamera.from_fov(60.0)


def projected(pose: Pose2D) -> tuple[np.ndarray, np.ndarray]:
    pts = make_scene('mixed', 0)
    cur, vc = CAMERA.project(pts, pose)
    tgt, vt = CAMERA.project(pts, Pose2D(0.0, 0.0, 0.0))
    both = vc & vt
    return cur[both], tgt[both]


def textured(seed: int = 0) -> np.ndarray:
    img = np.random.default_rng(seed).integers(0, 255, (120, 160, 3), np.uint8)
    return np.ascontiguousarray(img)


def test_hooks_hear_every_stage_and_the_inner_ones_fit_inside():
    configs, limits = node_configs(None)
    heard: dict[str, float] = {}

    def hook(stage: str, ms: float) -> None:
        heard[stage] = heard.get(stage, 0.0) + ms
    pipe = Pipeline(configs, PinholeCamera.from_fov(60.0, 160, 120), limits, [hook])
    target = textured()
    pipe.set_target(target)
    heard.clear()
    pipe.start()
    r = pipe.step(np.roll(target, 3, axis=1), 0.0)
    # a first frame is detected and matched; the next one is tracked from it
    assert set(heard) == set(timing.STAGES) - {'track'}, heard
    for inner, outer in timing.STAGES.items():
        if outer and inner in heard:
            assert heard[inner] <= heard[outer] + 1e-6, (inner, outer, heard)
    assert set(r.timing_ms) == {s for s, outer in timing.STAGES.items() if not outer}
    own = timing.own_times(heard)
    assert own['match'] == pytest.approx(heard['match'] - heard['image_conversion']
                                         - heard['detect_describe'])
    assert own['estimate'] == pytest.approx(heard['estimate'] - heard['F'] - heard['H'])
    assert own['control'] == heard['control'] and own['F'] == heard['F']
    heard.clear()
    r2 = pipe.step(np.roll(target, 4, axis=1), 0.1)
    assert r2.matches is not None and r2.matches.tracked
    assert set(heard) == set(timing.STAGES) - {'detect_describe'}, heard
    assert heard['track'] <= heard['match'] + 1e-6
    assert timing.own_times(heard)['match'] == pytest.approx(
        heard['match'] - heard['image_conversion'] - heard['track'])
    assert r.matches is not None and len(r.matches) > 0


def test_without_hooks_the_stages_still_run_untimed():
    calls = []
    out = timing.timed([], 'F', lambda x: calls.append(x) or 7, 3)
    assert out == 7 and calls == [3]
    heard = []
    timing.timed([lambda s, ms: heard.append((s, ms))], 'H', lambda: None)
    assert heard[0][0] == 'H' and heard[0][1] >= 0.0


def test_the_wire_sits_between_the_stages():
    class Recording(Float32Wire):
        def __init__(self):
            self.seen = []

        def matches(self, cur, tgt, score):
            self.seen.append('matches')
            return super().matches(cur, tgt, score)

        def geometry(self, g):
            self.seen.append('geometry')
            return g

        def twist(self, v, w):
            self.seen.append(('twist', v, w))
    configs, limits = node_configs(None)
    wire = Recording()
    pipe = Pipeline(configs, PinholeCamera.from_fov(60.0, 160, 120), limits, wire=wire)
    pipe.set_target(textured())
    pipe.start()
    r = pipe.step(textured(), 0.0)
    assert wire.seen == ['matches', 'geometry', ('twist', r.v, r.w)]


def test_points_go_to_the_estimator_as_given_and_a_matcherless_pipeline_takes_no_image():
    configs, limits = node_configs(None)
    del configs['matcher']
    pipe = Pipeline(configs, CAMERA, limits)
    with pytest.raises(ValueError, match='no matcher'):
        pipe.step(textured(), 0.0)
    cur, tgt = projected(Pose2D(-1.0, -6.0, 0.1))
    pipe.start()
    r = pipe.step_points(cur, tgt, 0.0)
    from twoview_servo_ros.core.estimation import TwoViewEstimator
    g = TwoViewEstimator(CAMERA, configs['estimator'])(cur, tgt, 0.0)
    assert r.geometry.f_valid == g.f_valid and np.array_equal(r.geometry.H, g.H)
    assert r.output is not None and r.state['delta'] == r.output.delta


def test_before_the_start_the_answer_is_zero():
    configs, limits = node_configs(None)
    pipe = Pipeline(configs, CAMERA, limits)
    cur, tgt = projected(Pose2D(-1.0, -6.0, 0.1))
    r = pipe.step_points(cur, tgt, 0.0)
    assert (r.v, r.w) == (0.0, 0.0) and r.output is None and not pipe.started
