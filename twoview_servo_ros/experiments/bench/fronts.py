"""The pipelines that ``twoview-servo bench`` compares, each a ``core.pipeline.Pipeline``.

A front end is what differs between them, the matcher and the estimator; the servo loop
after them, the message codecs between the stages (``common.Codec`` as the pipeline's wire)
and the velocity limits are the same for all, so the figures differ by the vision alone.
Stage times come from the pipeline's timing hooks (``core.timing``), nothing is patched.

- ``ours``: the params file's matcher and estimator, the target's features computed once;
- ``baseline``, as a tutorial writes it: SIFT, FLANN kd-tree knn with Lowe's ratio 0.7,
  ``findFundamentalMat(FM_RANSAC, 3 px, 0.99)``, ``findHomography(RANSAC, 5 px)``, the
  target's grey image and features recomputed for every frame;
- ``strong``, the best standard OpenCV pipeline a user would write instead (see
  :func:`strong_front`).
"""
from __future__ import annotations

import cProfile
import math
import pstats
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Optional, Sequence

import cv2
import numpy as np

from ...cli import report
from ...core import estimation
from ...core.camera import PinholeCamera
from ...core.features import Matches, to_grey
from ...core.frames import Pose2D
from ...core.geometry_types import TwoViewGeometry
from ...core.p3dx import VelocityLimits
from ...core.pipeline import Pipeline
from ...core.timing import Hook, own_times, timed
from .accuracy import accuracy_summary, fit_plane, frame_errors
from .common import CAMERA_HZ, Codec, Log, stats

# the stages of stages_ms, each without the stages inside it (Timer.exclusive)
STAGES = ('image_conversion', 'detect_describe', 'track', 'match', 'F', 'H', 'estimate_other',
          'controller', 'message_encoding')


class Timer:
    """A timing hook that sums the stage times (ms) of one frame; :meth:`exclusive` gives
    the bench's stages from the pipeline's nested ones (``core.timing.STAGES``)."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = {}

    def __call__(self, stage: str, ms: float) -> None:
        self.ms[stage] = self.ms.get(stage, 0.0) + ms

    def reset(self) -> None:
        self.ms = {}

    def exclusive(self) -> dict[str, float]:
        """``image_conversion``: the image message decoded (``decode``) and made grey;
        ``match``: the matcher without its inner stages; ``estimate_other``: the estimator
        without the robust fits; ``message_encoding``: the pipeline's wire."""
        own = own_times(self.ms)
        return {'image_conversion': self.ms.get('decode', 0.0) + own['image_conversion'],
                'detect_describe': own['detect_describe'], 'track': own['track'],
                'match': own['match'],
                'F': own['F'], 'H': own['H'], 'estimate_other': own['estimate'],
                'controller': own['control'], 'message_encoding': own['wire']}


class Front:
    """One compared configuration: how to build its pipeline, and what it is.

    ``make_matcher`` / ``make_estimator``: factories of the front end's stages (None: the
    package's own, from ``configs``). :meth:`build` gives a fresh pipeline with the target
    set and the servo started; ``servo_configs`` and ``limits`` replace the controller and
    policy sections and the limits (the closed loop's ``--loop-params``).
    """

    def __init__(self, name: str, describe: str, configs: Mapping[str, Any],
                 camera: PinholeCamera, limits: VelocityLimits, codec: Codec,
                 target_rgb: np.ndarray, make_matcher: Optional[Callable[[], Any]] = None,
                 make_estimator: Optional[Callable[[], Any]] = None) -> None:
        self.name, self.describe = name, describe
        self.configs, self.camera, self.limits = dict(configs), camera, limits
        self.codec, self.target_rgb = codec, target_rgb
        self.make_matcher, self.make_estimator = make_matcher, make_estimator

    def build(self, hooks: Optional[list[Hook]] = None,
              servo_configs: Optional[Mapping[str, Any]] = None,
              limits: Optional[VelocityLimits] = None) -> Pipeline:
        cfg = dict(self.configs)
        if servo_configs is not None:
            cfg.update(controller=servo_configs['controller'], policy=servo_configs['policy'])
        pipe = Pipeline(cfg, self.camera, limits or self.limits, hooks, self.codec,
                        matcher=self.make_matcher() if self.make_matcher else None,
                        estimator=self.make_estimator() if self.make_estimator else None)
        pipe.set_target(self.target_rgb, True)
        pipe.start()
        return pipe


# ----------------------------------------------------------------------------------------------
# The baselines' stages: OpenCV as its tutorials use it


def ratio_test(pairs: Any, ratio: float) -> list:
    """Lowe's ratio test on k = 2 nearest neighbours (DMatch pairs)."""
    return [p[0] for p in pairs if len(p) == 2 and p[0].distance < ratio * p[1].distance]


class TutorialMatcher:
    """SIFT, FLANN kd-tree knn and Lowe's ratio 0.7; the target image is kept as its
    message, and decoded, made grey and described again for every frame."""

    RATIO = 0.7

    def __init__(self, codec: Codec) -> None:
        self.hooks: list[Hook] = []
        self.codec = codec
        self.sift = cv2.SIFT_create()
        self.flann = cv2.FlannBasedMatcher(dict(algorithm=1, trees=5), dict(checks=50))
        self.target_msg: Any = None
        self.n_target_features = 0

    def set_target(self, image: np.ndarray, rgb: bool = True) -> int:
        self.target_msg = self.codec.image_msg(image)
        self.n_target_features = len(self.sift.detect(to_grey(image), None))
        return self.n_target_features

    def match(self, image: np.ndarray, rgb: bool = True) -> Matches:
        def greys() -> tuple[np.ndarray, np.ndarray]:
            tgt = self.codec.image_array(self.target_msg)
            return (cv2.cvtColor(image, cv2.COLOR_RGB2GRAY),
                    cv2.cvtColor(tgt, cv2.COLOR_RGB2GRAY))
        grey, tgt_grey = timed(self.hooks, 'image_conversion', greys)
        (kp1, des1), (kp2, des2) = timed(
            self.hooks, 'detect_describe',
            lambda: (self.sift.detectAndCompute(grey, None),
                     self.sift.detectAndCompute(tgt_grey, None)))
        good = []
        if des1 is not None and des2 is not None and len(kp1) >= 2 and len(kp2) >= 2:
            good = ratio_test(self.flann.knnMatch(des1, des2, k=2), self.RATIO)
        cur = np.float32([kp1[m.queryIdx].pt for m in good]).reshape(-1, 2)
        tgt = np.float32([kp2[m.trainIdx].pt for m in good]).reshape(-1, 2)
        return Matches(cur, tgt, np.zeros(len(good), np.float32), len(kp1), len(kp2))


class StrongMatcher:
    """Our detector as OpenCV builds it (``nfeatures`` = ours, else its defaults), the
    target's features computed once, brute-force knn (Hamming for binary descriptors, else
    L2) with our ratio."""

    def __init__(self, matcher_cfg: Any) -> None:
        m = matcher_cfg
        factory = {'orb': cv2.ORB_create, 'sift': cv2.SIFT_create}.get(m.detector)
        if factory is None:
            raise ValueError('the strong baseline offers orb and sift, the params file says '
                             f'matcher.detector {m.detector!r}')
        self.hooks: list[Hook] = []
        self.ratio = float(m.ratio)
        self.detector = factory(nfeatures=int(m.n_features))
        self.bf = cv2.BFMatcher(cv2.NORM_HAMMING if m.binary else cv2.NORM_L2)
        self.des_t: Any = None
        self.pt_t = np.zeros((0, 2), np.float32)
        self.n_target_features = 0

    def set_target(self, image: np.ndarray, rgb: bool = True) -> int:
        kp, self.des_t = self.detector.detectAndCompute(
            cv2.cvtColor(image, cv2.COLOR_RGB2GRAY), None)
        self.pt_t = np.float32([k.pt for k in kp]).reshape(-1, 2)
        self.n_target_features = len(kp)
        return self.n_target_features

    def match(self, image: np.ndarray, rgb: bool = True) -> Matches:
        grey = timed(self.hooks, 'image_conversion', cv2.cvtColor, image, cv2.COLOR_RGB2GRAY)
        kp, des = timed(self.hooks, 'detect_describe', self.detector.detectAndCompute, grey,
                        None)
        good = []
        if des is not None and self.des_t is not None and len(kp) >= 2:
            good = ratio_test(self.bf.knnMatch(des, self.des_t, k=2), self.ratio)
        cur = np.float32([kp[m.queryIdx].pt for m in good]).reshape(-1, 2)
        tgt = self.pt_t[[m.trainIdx for m in good]].reshape(-1, 2)
        return Matches(cur, tgt, np.zeros(len(good), np.float32), len(kp),
                       self.n_target_features)


class OpenCVEstimator:
    """``findFundamentalMat`` and ``findHomography`` with one method each, the epipoles by
    SVD, and the inlier residuals the geometry layout carries (a tutorial stops before)."""

    def __init__(self, camera: PinholeCamera, f_method: int, f_threshold_px: float,
                 f_confidence: float, h_method: int, h_threshold_px: float,
                 min_matches: int, min_inliers: int) -> None:
        self.hooks: list[Hook] = []
        self.camera = camera
        self.f = (f_method, f_threshold_px, f_confidence)
        self.h = (h_method, h_threshold_px)
        self.min_matches, self.min_inliers = min_matches, min_inliers

    def __call__(self, cur: np.ndarray, tgt: np.ndarray, stamp: float = 0.0
                 ) -> TwoViewGeometry:
        n = len(cur)
        if n < self.min_matches:
            return TwoViewGeometry(stamp=stamp, n_matches=n, reason='too few matches')
        c = self.camera.centred(cur)
        t = self.camera.centred(tgt)
        cv2.setRNGSeed(0)  # not in a tutorial; keeps the benchmark reproducible
        F, fmask = timed(self.hooks, 'F', cv2.findFundamentalMat, t, c, *self.f)
        H, hmask = timed(self.hooks, 'H', cv2.findHomography, t, c, *self.h)
        kw: dict[str, Any] = {}
        f_valid = h_valid = False
        if F is not None and F.shape == (3, 3) and fmask is not None:
            F = F / np.linalg.norm(F)
            f_in = int(fmask.sum())
            _, _, vt = np.linalg.svd(F)
            e_t = vt[-1]
            _, _, vt = np.linalg.svd(F.T)
            e_c = vt[-1]
            with np.errstate(divide='ignore', invalid='ignore'):
                e_cx, e_tx = float(e_c[0] / e_c[2]), float(e_t[0] / e_t[2])
            f_valid = f_in >= self.min_inliers and math.isfinite(e_cx) and math.isfinite(e_tx)
            m = fmask.ravel().astype(bool)
            res = float(np.sqrt(np.mean(estimation.sampson_distance(F, c[m], t[m]) ** 2)))
            f_valid = f_valid and math.isfinite(res)
            kw.update(F=F, f_inliers=f_in, e_cx=e_cx if f_valid else math.nan,
                      e_tx=e_tx if f_valid else math.nan,
                      f_residual_px=res if f_valid else math.nan)
            if not f_valid:
                kw['F'] = np.full((3, 3), np.nan)
        if H is not None and H.shape == (3, 3) and abs(H[1, 1]) > 1e-12 and hmask is not None:
            H = H / H[1, 1]
            h_in = int(hmask.sum())
            m = hmask.ravel().astype(bool)
            res = float(np.sqrt(np.mean(estimation.transfer_error(H, c[m], t[m]) ** 2)))
            h_valid = h_in >= self.min_inliers and H[2, 2] > 0 and math.isfinite(res)
            kw.update(H=H if h_valid else np.full((3, 3), np.nan), h_inliers=h_in,
                      h_residual_px=res if h_valid else math.nan)
        return TwoViewGeometry(stamp=stamp, n_matches=n, f_valid=f_valid, h_valid=h_valid,
                               **kw)


# the tutorial's estimator settings, also given to ours' estimator for the synthetic loop
TUTORIAL_F = (cv2.FM_RANSAC, 3.0, 0.99)
TUTORIAL_H = (cv2.RANSAC, 5.0)
BASELINE_ESTIMATOR = dict(f_method='ransac', f_threshold_px=TUTORIAL_F[1], h_method='ransac',
                          h_threshold_px=TUTORIAL_H[1], confidence=TUTORIAL_F[2])


# the front ends a closed loop can run (``sweep --world sim --front``): ours, or a baseline's
# matcher and estimator before the same servo
FRONT_NAMES = ('ours', 'tutorial', 'strong')  # also cli.types.FRONTS, for parsing


def front_stages(name: str, configs: Mapping[str, Any], camera: PinholeCamera,
                 codec: Optional[Codec] = None
                 ) -> tuple[Optional[Callable[[], Any]], Optional[Callable[[], Any]], str]:
    """``(make_matcher, make_estimator, describe)`` of the front end ``name`` (FRONT_NAMES);
    ``None`` factories for ours (the pipeline builds the package's own from ``configs``)."""
    m, e = configs['matcher'], configs['estimator']
    if name == 'ours':
        return None, None, (f'{m.detector} n_features {m.n_features}, ratio {m.ratio}, '
                            f'cross_check {m.cross_check}; F {e.f_method} {e.f_threshold_px}'
                            f' px, H {e.h_method} {e.h_threshold_px} px')
    if name == 'tutorial':
        wire = codec if codec is not None else Codec()
        return (lambda: TutorialMatcher(wire),
                lambda: OpenCVEstimator(camera, *TUTORIAL_F, *TUTORIAL_H, e.min_matches,
                                        e.min_inliers),
                f'sift (all keypoints), FLANN kd-tree knn ratio {TutorialMatcher.RATIO}, F '
                f'FM_RANSAC {TUTORIAL_F[1]} px conf {TUTORIAL_F[2]}, H RANSAC {TUTORIAL_H[1]}'
                ' px; target recomputed per frame')
    if name == 'strong':
        StrongMatcher(m)  # an unsupported detector is refused here, before any frame
        f = (cv2.USAC_MAGSAC, float(e.f_threshold_px), 0.99)
        h = (cv2.USAC_MAGSAC, float(e.h_threshold_px))
        norm = 'Hamming' if m.binary else 'L2'
        return (lambda: StrongMatcher(m),
                lambda: OpenCVEstimator(camera, *f, *h, e.min_matches, e.min_inliers),
                f'{m.detector} nfeatures {m.n_features} (else OpenCV defaults), BF {norm} '
                f'knn ratio {float(m.ratio)}, F USAC_MAGSAC {f[1]} px conf {f[2]}, H '
                f'USAC_MAGSAC {h[1]} px; target features computed once')
    raise ValueError(f'front end {name!r} not in {FRONT_NAMES}')


def ours_front(configs: Mapping[str, Any], camera: PinholeCamera, limits: VelocityLimits,
               codec: Codec, target_rgb: np.ndarray) -> Front:
    *_, describe = front_stages('ours', configs, camera, codec)
    return Front('ours', describe, configs, camera, limits, codec, target_rgb)


def tutorial_front(configs: Mapping[str, Any], camera: PinholeCamera,
                   limits: VelocityLimits, codec: Codec, target_rgb: np.ndarray) -> Front:
    mm, me, describe = front_stages('tutorial', configs, camera, codec)
    return Front('baseline', describe, configs, camera, limits, codec, target_rgb, mm, me)


def strong_front(configs: Mapping[str, Any], camera: PinholeCamera, limits: VelocityLimits,
                 codec: Codec, target_rgb: np.ndarray) -> Front:
    """The best standard OpenCV pipeline a user would write: the target's features computed
    once, brute-force knn with Lowe's ratio test, F by ``USAC_MAGSAC``, H by
    ``findHomography(USAC_MAGSAC)``.

    The detector is ours (``matcher.detector``: SIFT by default, ORB when the params file says
    so). The far views of the rendered world need SIFT's scale range (docs/scenes.md),
    so a user would pick it for either pipeline, and the comparison is of the matching and
    estimation around it. Else OpenCV's defaults, except ``nfeatures``, set to ours
    (``matcher.n_features``) so both spend the same keypoint budget; the norm is Hamming for
    ORB, L2 for SIFT; the ratio and the F / H thresholds are ours too (the params file's
    ``matcher.ratio``, ``estimator.f_threshold_px``, ``h_threshold_px``).
    """
    mm, me, describe = front_stages('strong', configs, camera, codec)
    return Front('strong', describe, configs, camera, limits, codec, target_rgb, mm, me)


# ----------------------------------------------------------------------------------------------
# Passes over the frames


def process_frame(pipe: Pipeline, codec: Codec, msg: Any, t: float, timer: Timer
                  ) -> tuple[TwoViewGeometry, float]:
    """One frame, image message to cmd_vel (the twist encoded by the wire); the geometry and
    the wall time (ms). ``timer`` is reset, then told the stages (``decode``: the image
    message to an array, as the matcher node decodes it)."""
    timer.reset()
    t0 = time.perf_counter()
    rgb = timed([timer], 'decode', codec.image_array, msg)
    r = pipe.step(rgb, t)
    return r.geometry, (time.perf_counter() - t0) * 1e3


def run_pipelines(pipes: Sequence['Front'], msgs: Sequence[Any], poses: Sequence[Pose2D],
                  camera: PinholeCamera, d_over_nz: Optional[float], repeats: int, log: Log
                  ) -> dict[str, dict]:
    """Each front end's pipeline over all frames ``repeats`` times, interleaved (a fresh,
    started pipeline per pass); timings and accuracy."""
    per_frame = {p.name: np.full((repeats, len(msgs)), np.nan) for p in pipes}
    stages = {p.name: {s: np.full((repeats, len(msgs)), np.nan) for s in STAGES} for p in pipes}
    geoms: dict[str, list] = {p.name: [] for p in pipes}
    n_target: dict[str, int] = {}
    with report.bar(repeats * len(pipes) * len(msgs), 'bench', unit='frame',
                    quiet=log.quiet) as pb:
        for r in range(repeats):
            for p in pipes:
                timer = Timer()
                pipe = p.build([timer])
                n_target[p.name] = pipe.matcher.n_target_features
                pb.set_postfix_str(f'{p.name} pass {r + 1}/{repeats}')
                for k, msg in enumerate(msgs):
                    g, ms = process_frame(pipe, p.codec, msg, k / CAMERA_HZ, timer)
                    per_frame[p.name][r, k] = ms
                    for s, v in timer.exclusive().items():
                        stages[p.name][s][r, k] = v
                    if r == 0:
                        geoms[p.name].append(g)
                    pb.update()
                log(f'{p.name} pass {r + 1}/{repeats}: median '
                    f'{np.median(per_frame[p.name][r]):.1f} ms/frame')
    out = {}
    for p in pipes:
        frame_ms = np.median(per_frame[p.name], axis=0)
        errs = [frame_errors(g, pose, camera, d_over_nz)
                for g, pose in zip(geoms[p.name], poses)]
        d_fit = fit_plane(geoms[p.name], poses, camera.alpha_x)
        for e, g, pose in zip(errs, geoms[p.name], poses):
            f = frame_errors(g, pose, camera, d_fit if math.isfinite(d_fit) else None)
            e['h13_px_fit'], e['h33_fit'] = f['h13_px'], f['h33']
        acc = accuracy_summary(errs, geoms[p.name])
        acc['d_over_nz_fitted'] = d_fit
        for key in ('h13_px_fit', 'h33_fit'):
            vals = [e[key] for e in errs if math.isfinite(e[key])]
            acc[key.replace('_fit', '_fitted') + '_median_abs_error'] = (
                float(np.median(vals)) if vals else math.nan)
        out[p.name] = {
            'describe': p.describe,
            'target_features': int(n_target[p.name]),
            'per_frame_ms': stats(frame_ms),
            'stages_ms': {s: float(np.median(np.median(stages[p.name][s], axis=0)))
                          for s in STAGES},
            'accuracy': acc,
            'frames': [{'pose': list(pose), 'ms': float(ms), 'n_matches': g.n_matches,
                        'f_valid': g.f_valid, 'h_valid': g.h_valid, **e}
                       for pose, ms, g, e in zip(poses, frame_ms, geoms[p.name], errs)],
        }
    return out


def profile_pipeline(front: Front, msgs: Sequence[Any], top: int = 12) -> list[dict]:
    """cProfile over one pass: the ``top`` functions by own time, ms per frame."""
    pipe = front.build()
    timer = Timer()
    prof = cProfile.Profile()
    prof.enable()
    for k, msg in enumerate(msgs):
        process_frame(pipe, front.codec, msg, k / CAMERA_HZ, timer)
    prof.disable()
    st = pstats.Stats(prof)
    total = sum(v[2] for v in st.stats.values())  # type: ignore[attr-defined]
    rows = []
    for (fname, line, func), (cc, nc, tt, ct, _) in st.stats.items():  # type: ignore
        where = func if fname == '~' else f'{Path(fname).name}:{line}({func})'
        rows.append({'function': where, 'calls_per_frame': nc / len(msgs),
                     'own_ms_per_frame': tt * 1e3 / len(msgs),
                     'cum_ms_per_frame': ct * 1e3 / len(msgs),
                     'own_share': tt / total if total > 0 else 0.0})
    rows.sort(key=lambda r: -r['own_ms_per_frame'])
    return rows[:top]


def compute_pass(front: Front, msgs: Sequence[Any]) -> dict[str, float]:
    """One pass of ``front``'s pipeline over ``msgs`` in this process: median and p99 ms a
    frame."""
    pipe = front.build()
    timer = Timer()
    return stats([process_frame(pipe, front.codec, m, k / CAMERA_HZ, timer)[1]
                  for k, m in enumerate(msgs)])
