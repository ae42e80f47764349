"""The servo pipeline in one object: image -> matches -> F and H -> command, pure Python.

The nodes run the same three stages in three processes (``feature_matcher``,
``model_estimator``, ``switching_controller``); this object chains them in one process for
every caller that owns its data: the rendered sweep (images), the bag replay (images), the
synthetic loop (matches of projected points) and the bench. Between the matcher and the
estimator the matches take the form they have on the wire (float32, as in
``two_view/matches``), so an in-process run computes what the node graph computes from the
same frames.

Saturation to the robot's limits happens once, inside ``SwitchingController`` (through
``ServoLoop``), on the image-stamp clock.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Optional

import numpy as np

from .camera import PinholeCamera
from .estimation import TwoViewEstimator
from .features import FeatureMatcher, Matches
from .geometry_types import TwoViewGeometry
from .p3dx import VelocityLimits
from .servo import ServoLoop
from .switching import ServoOutput


@dataclass
class StepResult:
    """One frame through the pipeline.

    ``matches``: current/target pixels (N, 2) each; ``geometry``: F, H and their health;
    ``v``, ``w``: the command sent (m/s, rad/s, saturated); ``state``: the servo/state record;
    ``output``: the controller's own answer (None before the start and after the end);
    ``timing_ms``: wall time of each stage.
    """

    matches: Matches
    geometry: TwoViewGeometry
    v: float
    w: float
    state: dict
    output: Optional[ServoOutput] = None
    timing_ms: dict = field(default_factory=dict)


class Pipeline:
    """Matcher, estimator and servo loop, built from the section configs of one params file.

    ``configs``: ``core.params.configs_from_flat`` output (matcher, estimator, controller,
    policy; without ``matcher`` only :meth:`step_matches` runs); ``camera``: the intrinsics
    the servo assumes; ``limits``: the robot's velocity limits.
    ``hooks``: optional callables ``hook(stage, ms)`` called after each stage (timing).
    """

    STAGES = ('match', 'estimate', 'control')

    def __init__(self, configs: Mapping[str, Any], camera: PinholeCamera,
                 limits: VelocityLimits = VelocityLimits(),
                 hooks: Optional[list[Callable[[str, float], None]]] = None) -> None:
        self.configs = dict(configs)
        self.camera = camera
        self.limits = limits
        self.matcher = FeatureMatcher(configs['matcher']) if 'matcher' in configs else None
        self.estimator = TwoViewEstimator(camera, configs['estimator'])
        self.servo = ServoLoop(configs['controller'], configs['policy'], camera.alpha_x, limits)
        self.hooks = list(hooks or [])

    def set_target(self, image: np.ndarray, rgb: bool = True) -> int:
        """Teach by showing: the target image; returns its feature count."""
        if self.matcher is None:
            raise ValueError('this pipeline has no matcher section: it takes matches only')
        return self.matcher.set_target(image, rgb)

    @property
    def started(self) -> bool:
        return self.servo.started

    def start(self) -> None:
        self.servo.start()

    def stop(self) -> None:
        self.servo.stop()

    def _timed(self, stage: str, fn: Callable[[], Any], timing: dict) -> Any:
        t0 = time.perf_counter()
        out = fn()
        ms = (time.perf_counter() - t0) * 1e3
        timing[stage] = ms
        for h in self.hooks:
            h(stage, ms)
        return out

    def step(self, image: np.ndarray, stamp: float, rgb: bool = True) -> StepResult:
        """One frame taken at ``stamp`` (s): the command that answers it."""
        if self.matcher is None:
            raise ValueError('this pipeline has no matcher section: it takes matches only')
        timing: dict[str, float] = {}
        m = self._timed('match', lambda: self.matcher.match(image, rgb), timing)
        return self.step_points(m.current_px, m.target_px, stamp, m, timing)

    def step_matches(self, m: Matches, stamp: float) -> StepResult:
        """The same from matches already made (a replay of ``two_view/matches``)."""
        return self.step_points(m.current_px, m.target_px, stamp, m)

    def step_points(self, current_px: np.ndarray, target_px: np.ndarray, stamp: float,
                    m: Optional[Matches] = None, timing: Optional[dict] = None) -> StepResult:
        """The estimator and the servo from corresponding pixels (N, 2) each, as given:
        float32 from a matcher or the wire, float64 from projected points (synth)."""
        timing = {} if timing is None else timing
        cur = np.asarray(current_px, np.float64)
        tgt = np.asarray(target_px, np.float64)
        g = self._timed('estimate', lambda: self.estimator(cur, tgt, stamp), timing)
        v, w, state, out = self._timed('control', lambda: self.servo.step(g), timing)
        return StepResult(m, g, v, w, state, out, timing)
