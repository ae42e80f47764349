"""The servo pipeline in one object: image -> matches -> F and H -> command, pure Python.

The nodes run the same three stages in three processes (``feature_matcher``,
``model_estimator``, ``switching_controller``); this object chains them in one process for
every caller that owns its data: the rendered sweep and the bag replay (images), the
synthetic loop (matches of projected points) and the bench (images, through the real
message codecs). Between the stages the data passes through a *wire*: by default the
matches become float32, as in ``two_view/matches``, so an in-process run computes what the
node graph computes from the same frames; the bench's wire encodes and decodes the
messages themselves.

Saturation to the robot's limits happens once, inside ``SwitchingController`` (through
``ServoLoop``), on the image-stamp clock. Timing: ``hooks`` (``core.timing``) are told each
stage's wall time, the matcher's and the estimator's inner stages included.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Optional, Protocol, Union

import numpy as np

from .camera import PinholeCamera
from .estimation import TwoViewEstimator
from .features import FeatureMatcher, Matches
from .geometry_types import TwoViewGeometry
from .lens import Lens, optics_for
from .p3dx import VelocityLimits
from .servo import ServoLoop
from .switching import ServoOutput
from .timing import Hook, timed


class Wire(Protocol):
    """What happens to the data between the stages, as between the node processes."""

    def matches(self, cur: np.ndarray, tgt: np.ndarray, score: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]: ...

    def geometry(self, g: TwoViewGeometry) -> TwoViewGeometry: ...

    def twist(self, v: float, w: float) -> None: ...


class Float32Wire:
    """The values the wire carries, without the messages: float32 matches (the layout of
    ``two_view/matches``); the geometry's float64 layout carries it unchanged."""

    def matches(self, cur: np.ndarray, tgt: np.ndarray, score: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(cur, np.float32), np.asarray(tgt, np.float32)

    def geometry(self, g: TwoViewGeometry) -> TwoViewGeometry:
        return g

    def twist(self, v: float, w: float) -> None:
        return None


@dataclass
class StepResult:
    """One frame through the pipeline.

    ``matches``: current/target pixels (N, 2) each (None from :meth:`Pipeline.step_points`);
    ``geometry``: F, H and their health, as the estimator made them; ``v``, ``w``: the
    command sent (m/s, rad/s, saturated); ``state``: the servo/state record; ``output``: the
    controller's own answer (None before the start and after the end); ``timing_ms``: wall
    time of each outer stage (match, wire, estimate, control).
    ``now``: the time the command acts, as the pipeline was given it (None: the stamp).
    """

    matches: Optional[Matches]
    geometry: TwoViewGeometry
    v: float
    w: float
    state: dict
    output: Optional[ServoOutput] = None
    timing_ms: dict = field(default_factory=dict)
    now: Optional[float] = None


# when a command acts: a time (s, the stamp clock), or a function of the frame's matches
# (None from step_points without them) that gives it: the pipeline's compute, and so the
# act time, depends on whether the matcher detected or tracked in that frame
Now = Union[float, Callable[[Optional[Matches]], float], None]


class Pipeline:
    """Matcher, estimator and servo loop, built from the section configs of one params file.

    ``configs``: ``core.params.configs_from_flat`` output (matcher, estimator, controller,
    policy; without ``matcher`` only :meth:`step_points` runs); ``camera``: the intrinsics
    the servo assumes; ``limits``: the robot's velocity limits; ``hooks``: timing hooks
    (``core.timing``); ``wire``: between the stages (default :class:`Float32Wire`);
    ``matcher``, ``estimator``: other front ends with the same calls (the bench's
    baselines), else built from ``configs``; ``lens``: the camera's distortion (from its
    ``camera_info``). With ``configs['mount']`` (``core.mount.MountConfig``) the estimator
    rectifies the matched points into the virtual level camera (``core.lens.Optics``).
    """

    def __init__(self, configs: Mapping[str, Any], camera: PinholeCamera,
                 limits: VelocityLimits = VelocityLimits(),
                 hooks: Optional[list[Hook]] = None, wire: Optional[Wire] = None,
                 matcher: Any = None, estimator: Any = None, lens: Lens = Lens()) -> None:
        self.configs = dict(configs)
        self.camera = camera
        self.limits = limits
        self.hooks: list[Hook] = list(hooks or [])
        self.wire = wire if wire is not None else Float32Wire()
        if matcher is None and 'matcher' in configs:
            matcher = FeatureMatcher(configs['matcher'])
        self.matcher = matcher
        self.mount = configs.get('mount')
        self.optics = optics_for(camera.K, lens, self.mount)
        self.estimator = (estimator if estimator is not None
                          else TwoViewEstimator(camera, configs['estimator'], self.optics))
        # one list: a hook added to the pipeline times the inner stages too
        for stage in (self.matcher, self.estimator):
            if stage is not None:
                stage.hooks = self.hooks
        # the camera's offset from the axle: the controller's kinematics (core.controllers)
        offset = self.mount.offset if self.mount is not None else (0.0, 0.0)
        self.servo = ServoLoop(configs['controller'], configs['policy'], camera.alpha_x, limits,
                               offset=offset)

    def _need_matcher(self) -> Any:
        if self.matcher is None:
            raise ValueError('this pipeline has no matcher section: it takes matches only')
        return self.matcher

    def set_target(self, image: np.ndarray, rgb: bool = True) -> int:
        """Teach by showing: the target image; returns its feature count."""
        return self._need_matcher().set_target(image, rgb)

    @property
    def started(self) -> bool:
        return self.servo.started

    def start(self) -> None:
        self.servo.start()

    def stop(self) -> None:
        self.servo.stop()

    def _timed(self, stage: str, timing: dict, fn: Any, *args: Any) -> Any:
        """``fn(*args)``, timed into ``timing`` (summed per stage) and told to the hooks."""
        def note(s: str, ms: float) -> None:
            timing[s] = timing.get(s, 0.0) + ms
        return timed(self.hooks + [note], stage, fn, *args)

    def step(self, image: np.ndarray, stamp: float, rgb: bool = True,
             now: Now = None) -> StepResult:
        """One frame taken at ``stamp`` (s): the command that answers it. ``now``: when
        that command will act (``step_points``); None: at the stamp (lockstep)."""
        matcher = self._need_matcher()
        timing: dict[str, float] = {}
        m = self._timed('match', timing, matcher.match, image, rgb)
        cur, tgt = self._timed('wire', timing, self.wire.matches, m.current_px, m.target_px,
                               m.score)
        return self.step_points(cur, tgt, stamp, m, timing, now=now)

    def step_points(self, current_px: np.ndarray, target_px: np.ndarray, stamp: float,
                    m: Optional[Matches] = None, timing: Optional[dict] = None,
                    now: Now = None) -> StepResult:
        """The estimator and the servo from corresponding pixels (N, 2) each, as given:
        float32 from a matcher or the wire, float64 from projected points (synth).

        ``now``: when the command will act on the stamp clock (the camera's and the
        pipeline's delay, ``core.latency``), a float or a function of ``m`` giving it; the
        servo is told it (``ServoLoop.step(g, now=...)``). None: the command acts at the
        stamp (lockstep). ``StepResult.now`` keeps the act time."""
        timing = {} if timing is None else timing
        cur = np.asarray(current_px, np.float64)
        tgt = np.asarray(target_px, np.float64)
        g = self._timed('estimate', timing, self.estimator, cur, tgt, stamp)
        g_wire = self._timed('wire', timing, self.wire.geometry, g)
        t_act = now(m) if callable(now) else now
        t_act = None if t_act is None else float(t_act)
        v, w, state, out = self._timed('control', timing, self.servo.step, g_wire, t_act)
        self._timed('wire', timing, self.wire.twist, v, w)
        return StepResult(m, g, v, w, state, out, timing, t_act)
