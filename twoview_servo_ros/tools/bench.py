"""``twoview-servo bench``: speed and accuracy of the vision + control pipeline.

What is measured (all in one run, so the figures share the machine's load):

1. Frames. The PyBullet world (``--scene``, default mixed, seed 0) renders the target image at
   (0, 0, 0) and ``--frames`` current images along a recorded approach: a smooth lane change
   from (1, -3, 0 deg) to the target, ``x = x0 (1 - smoothstep(s))``, ``z = z0 (1 - s)``,
   the heading along the path (0 at both ends, about 27 deg in the middle), ``s`` up to 0.97.
2. Vision + control, one core. Two configurations process the same frames, from the
   sensor_msgs/Image to the cmd_vel, ``--repeats`` times, interleaved:

   - ``ours``: the params file's matcher and estimator (config/twoview_servo.yaml), the
     target's features computed once, one grey conversion, the numpy message codecs;
   - ``baseline``, as a tutorial writes it: SIFT, FLANN kd-tree knn with Lowe's ratio 0.7,
     ``findFundamentalMat(FM_RANSAC, 3 px, 0.99)``, ``findHomography(RANSAC, 5 px)``, the
     target's grey image and features recomputed for every frame;
   - ``strong`` (JSON ``strong_baseline``), the best standard OpenCV pipeline a user would
     write instead: the target's ORB features computed once (OpenCV's ORB defaults but
     ``nfeatures`` = ours), brute-force Hamming knn with the ratio test (ours' ratio),
     ``findFundamentalMat(USAC_MAGSAC)`` and ``findHomography(USAC_MAGSAC)`` at ours'
     thresholds. ``speedup`` = its time / ours.

   Both feed the same ``SwitchingController`` (servo clock 10 Hz) and the same codecs.
   ``per_frame_ms`` is the end-to-end time of a frame (median over the repeats, then median
   and p99 over the frames); ``stages_ms`` the medians of image_conversion, detect_describe,
   match, F, H (the robust fits alone; ``estimate_other`` is the rest of the estimator),
   controller and message_encoding (matches and geometry encoded and decoded, the twist
   encoded).
3. Accuracy on the same frames: the estimated epipoles (e_cx, e_tx) and homography elements
   (h13, h33) against the analytic planar-motion model (``core.models``; the plane is the
   scene's dominant wall, ``d_pi / n_z = -wall_x``), median absolute errors over the frames
   where the model is valid, and the fraction of valid frames. ``accuracy_common`` (in
   ``strong_baseline`` and ``baseline_common``) takes the medians over the frames valid for
   both pipelines only (``common_frames``: F valid for both; ``common_frames_h``: H). The H
   errors are also given against the plane each estimate fits (``*_fitted``, the plane
   ``d_over_nz_fitted`` from eq. 9, see ``fit_plane``): ours fits the wall, so the wall is
   its right reference; a pipeline that locks on a nearer box is off the wall's model by
   the choice of plane. ``final_error_m`` is the
   final distance to the target of a closed loop run with each configuration: ``--loop sim``
   runs it in the PyBullet world in this process (10 Hz camera, the core objects the nodes
   use, the controller of ``--loop-params``, by default the params file's, both
   configurations under it), ``--loop synth`` in the
   synthetic point loop (``core.synthetic``) with each
   configuration's estimator settings and, as pixel noise, the median RMS Sampson residual
   its matches had on the bench frames.
4. ROS: ``feature_matcher``, ``model_estimator`` and ``switching_controller`` (autostart,
   TwistStamped) as separate processes; this process publishes the frames (rgb8) and
   camera_info at each ``--rates`` value and measures the latency from the image stamp to the
   arrival of the cmd_vel that carries it, the frames without a geometry (dropped), the
   backlog (frames published after the one a cmd_vel answers, when it arrives), the latency
   trend, and each node's peak RSS (VmHWM). Before the nodes start, a bare busy loop on each
   of their cores measures how often and how long this machine takes the CPU away (stalls
   over 10 ms; under a virtual machine, the hypervisor's): no pipeline's p99 beats that.
   ``latency_ratio``: per rate, the latency beside ours' in-process time of the same run
   (2.), the DDS overhead (latency - compute) and latency / compute, median and p99, with
   the machine's stalls beside them.
5. Simulator: render fps at 640x480 and 320x240 (TinyRenderer, one core) and the real-time
   factor of physics + rendering with a 10 Hz camera.

6. ``--load``: the reliability benchmark instead of 1-5. Large rendered frames (``--load-size``,
   default 1920x1080 rgb8, the approach above, back and forth) at ``--load-rate`` (60 Hz)
   for ``--load-duration`` seconds (60) into the three node processes, the target (rendered
   at the goal, same size) latched first. Measured: each node's VmRSS sampled over the run,
   its growth from just after the warm-up (``--load-warmup``, capped at a quarter of the run)
   to the end (medians of short windows, so one transient frame buffer does not count), and
   its max; the image-stamp-to-cmd_vel latency (median, p99, max); frames published,
   answered by a cmd_vel, dropped (no geometry); whether every node is alive at the end.
   Targets, printed as PASS / MISS (exit code 3 on a MISS): growth <= 10 %, p99 <= 1 s,
   no node lost.

``--profile`` adds cProfile's hottest functions of each configuration to the output.
Timings are pinned to one core (``--cpu``); the ROS nodes run on ``--ros-cpus``.
"""
from __future__ import annotations

import argparse
import contextlib
import cProfile
import dataclasses
import fcntl
import json
import logging
import math
import os
import pstats
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterator, Optional, Sequence

import cv2
import numpy as np

from .. import cli_types as T
from .. import graph, layouts, report, stopping
from ..core import estimation, models
from ..core.camera import PinholeCamera
from ..core.estimation import EstimatorConfig, TwoViewEstimator
from ..core.features import FeatureMatcher, to_grey
from ..core.frames import Pose2D
from ..core.geometry_types import TwoViewGeometry
from ..core.params import default_params_path, node_configs, overlay_files
from ..core.switching import SwitchingController

# The targets printed next to the figures (the acceptance figures).
TARGETS = {
    'per_frame_median_ms': 15.0,     # vision + control at 640x480, one core
    'speedup_vs_baseline': 3.0,      # at equal or better accuracy
    'speedup_vs_strong': 1.25,       # the strong baseline, epipole errors no worse
    'ros_latency_median_ms': 25.0,   # at 30 Hz, no backlog
    'ros_latency_p99_ms': 50.0,
    'sim_real_time_factor': 1.0,     # 10 Hz camera, 640x480
}
# The load benchmark's targets (``--load``)
LOAD_TARGETS = {
    'rss_growth_pct': 10.0,          # per node, from after the warm-up to the end
    'latency_p99_ms': 1000.0,        # image stamp -> cmd_vel, bounded
}
START = Pose2D(1.0, -3.0, 0.0)
CAMERA_HZ = 10.0
STAGES = ('image_conversion', 'detect_describe', 'match', 'F', 'H', 'estimate_other',
          'controller', 'message_encoding')
NODE_MODULES = {m: graph.NODE_OF_MODULE[m] for m in graph.SERVO_CHAIN}  # the nodes timed
DEFAULT_DOMAIN_ID = 183


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser('bench', help='speed and accuracy benchmark: ours against a '
                              'tutorial baseline, the ROS nodes, the simulator',
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(T.add_epilog(p))
    p.set_defaults(func=run)
    return p


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('--json', default=None, help='write the results here')
    p.add_argument('--frames', type=T.number(2, integer=True), default=None,
                   help='frames along the approach (default 60, quick 6)')
    p.add_argument('--repeats', type=T.positive_int, default=None,
                   help='passes over the frames per configuration (default 3, quick 1)')
    p.add_argument('--quick', action='store_true',
                   help='a few frames, short ROS runs and a short synthetic loop (for tests)')
    p.add_argument('--scene', default='mixed', choices=T.RENDERED_SCENES,
                   help='the simulated world')
    p.add_argument('--seed', type=T.seed, default=0, help='scene seed')
    p.add_argument('--params', default=None, type=T.existing_path,
                   help='ROS 2 params YAML (default: the package config/twoview_servo.yaml)')
    p.add_argument('--cpu', type=T.non_negative_int, default=None,
                   help='the core the timings run on (default: the last one allowed)')
    p.add_argument('--loop', choices=('sim', 'synth', 'none'), default=None,
                   help='closed loop for final_error_m (default sim, quick synth)')
    p.add_argument('--loop-duration', type=T.positive_float, default=None,
                   help='simulated seconds of the closed loop (default 1.5 controller.T2, as '
                   'sim and synth; quick 10)')
    p.add_argument('--loop-params', default=None, type=T.existing_path,
                   help='params YAML of the closed loop (default: the --params file)')
    p.add_argument('--no-ros', action='store_true', help='skip the ROS measurements')
    p.add_argument('--rates', type=T.positive_float, nargs='+', default=[30.0, 60.0],
                   help='image rates (Hz) for the ROS measurements')
    p.add_argument('--ros-duration', type=T.positive_float, default=None,
                   help='seconds of images per rate (default 15, quick 2)')
    p.add_argument('--ros-cpus', default='all', type=T.cpu_spec,
                   help="cores of the node processes: 'all' (those this process may use), "
                   "'same' (the timing core) or a list like 0,1")
    p.add_argument('--domain-id', type=T.domain_id, default=None,
                   help=f'ROS_DOMAIN_ID (default: the environment, else {DEFAULT_DOMAIN_ID})')
    p.add_argument('--ros-lock', metavar='FILE', default=None,
                   help='hold an exclusive flock on FILE during the ROS part only (to share '
                   'one machine with other DDS runs without holding it for the whole bench)')
    p.add_argument('--no-sim', action='store_true', help='skip the simulator fps / RTF')
    p.add_argument('--profile', action='store_true',
                   help='add the cProfile hot spots of each configuration')
    p.add_argument('--load', action='store_true',
                   help='the load benchmark only: large frames at a high rate into the node '
                   'processes; memory growth, latency, drops, survival (see 6. above)')
    p.add_argument('--load-duration', type=T.positive_float, default=60.0,
                   help='seconds of images in the load benchmark (default 60)')
    p.add_argument('--load-rate', type=T.positive_float, default=60.0,
                   help='image rate (Hz) of the load benchmark (default 60)')
    p.add_argument('--load-size', default='1920x1080', metavar='WxH', type=T.image_size,
                   help='image size of the load benchmark (default 1920x1080)')
    p.add_argument('--load-warmup', type=T.non_negative_float, default=10.0,
                   help='seconds before the memory baseline of the load benchmark (default '
                   '10, at most a quarter of the run)')


# ----------------------------------------------------------------------------------------------
# Small helpers


def stats(values: Sequence[float]) -> dict[str, float]:
    """Median and p99 of ``values`` (NaN for none)."""
    a = np.asarray([v for v in values if math.isfinite(v)], float)
    if a.size == 0:
        return {'median': float('nan'), 'p99': float('nan')}
    return {'median': float(np.median(a)), 'p99': float(np.percentile(a, 99))}


def _finite_or_none(x: Any) -> Any:
    """JSON without NaN: non-finite floats become null."""
    if isinstance(x, dict):
        return {k: _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite_or_none(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


class Log:
    """The bench's progress lines, through ``logging`` (``-q`` turns them off)."""

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet
        self.t0 = time.monotonic()
        self.logger = logging.getLogger('twoview_servo_ros.bench')

    def __call__(self, msg: str) -> None:
        if not self.quiet:
            self.logger.info(f'{time.monotonic() - self.t0:6.1f} s: {msg}')


def pin(cpus: set[int]) -> None:
    """Pin this process (and OpenCV's thread pool) to ``cpus``."""
    os.sched_setaffinity(0, cpus)
    cv2.setNumThreads(len(cpus))


def stall_probe(cpus: set[int], seconds: float = 3.0, floor_ms: float = 10.0,
                clock: Callable[[], float] = time.perf_counter) -> dict[str, Any]:
    """How often this machine stops a bare busy loop: the floor under any latency tail here.

    For ``seconds`` on each core in turn, a loop that only reads the clock records every gap
    over 1 ms: the scheduler (or the hypervisor under a virtual machine) took the core away.
    Per core: ``stalls_per_s`` (gaps over ``floor_ms``), ``longest_ms`` and ``lost_pct`` (the
    share of the time in gaps over 1 ms). A pipeline whose frame needs the CPU for ``T`` ms
    on a machine that stalls ``n`` times a second for up to ``L`` ms sees about ``n T``
    of its frames delayed by up to ``L``.
    """
    own = os.sched_getaffinity(0)
    out: dict[str, Any] = {'seconds_per_core': seconds, 'floor_ms': floor_ms, 'cores': {}}
    try:
        for c in sorted(cpus):
            os.sched_setaffinity(0, {c})
            gaps = []
            last = clock()
            end = last + seconds
            while last < end:
                now = clock()
                if now - last > 1e-3:
                    gaps.append(now - last)
                last = now
            g = np.array(gaps) * 1e3
            out['cores'][str(c)] = {
                'stalls_per_s': float(np.sum(g > floor_ms)) / seconds,
                'longest_ms': float(g.max()) if g.size else 0.0,
                'lost_pct': float(g.sum()) / (10.0 * seconds)}
    finally:
        os.sched_setaffinity(0, own)
    cores = out['cores'].values()
    out['stalls_per_s'] = max((c['stalls_per_s'] for c in cores), default=0.0)
    out['longest_ms'] = max((c['longest_ms'] for c in cores), default=0.0)
    return out


def approach_poses(n: int, start: Pose2D = START, s_end: float = 0.97) -> list[Pose2D]:
    """``n`` poses of a smooth lane change from ``start`` (heading 0) to the target.

    ``x = x0 (1 - (3 s^2 - 2 s^3))``, ``z = z0 (1 - s)``, phi along the tangent (eq. 2:
    ``dx = -sin(phi) v``, ``dz = cos(phi) v``), for ``s`` evenly in ``[0, s_end]``.
    """
    out = []
    for s in np.linspace(0.0, s_end, max(n, 1)):
        x = start.x * (1.0 - (3 * s * s - 2 * s ** 3))
        z = start.z * (1.0 - s)
        dx = -start.x * 6.0 * s * (1.0 - s)
        dz = -start.z
        out.append(Pose2D(float(x), float(z), math.atan2(-dx, dz)))
    return out


# ----------------------------------------------------------------------------------------------
# Message codecs (rclpy messages when available, else the same layouts over bytes)


class Codec:
    """The per-frame messages of the node chain, encoded and decoded as the nodes do."""

    def __init__(self) -> None:
        try:
            from std_msgs.msg import Header

            from ..nodes import conversions
        except ImportError:
            self.conv = None
            self.kind = 'layouts (rclpy absent)'
        else:
            self.conv = conversions
            self.header = Header(frame_id='camera_optical_frame')
            self.kind = 'rclpy messages'

    def image_msg(self, rgb: np.ndarray) -> Any:
        if self.conv is not None:
            return self.conv.array_to_image_msg(rgb, 'rgb8', self.header)
        return layouts.array_to_image_fields(rgb, 'rgb8')

    def image_array(self, msg: Any) -> np.ndarray:
        """Image message -> (H, W, 3) uint8 view, as the matcher node decodes it."""
        if self.conv is not None:
            return self.conv.image_msg_to_array(msg)
        f = msg
        return layouts.image_to_array(f['height'], f['width'], f['encoding'], f['step'],
                                      f['data'], bool(f['is_bigendian']))

    def matches(self, cur: np.ndarray, tgt: np.ndarray, score: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """Encode the matches as the matcher publishes them and decode them as the estimator."""
        if self.conv is not None:
            msg = self.conv.matches_to_msg(self.header, cur, tgt, score)
            c, t, _ = self.conv.matches_from_msg(msg)
            return c, t
        data, fields = layouts.matches_to_cloud_bytes(cur, tgt, score)
        n = len(data) // layouts.MATCHES_POINT_STEP
        c, t, _ = layouts.matches_from_cloud(fields, layouts.MATCHES_POINT_STEP, n, 1, data,
                                             False)
        return c, t

    def geometry(self, g: TwoViewGeometry) -> TwoViewGeometry:
        """Encode the geometry as the estimator publishes it and decode it as the controller."""
        if self.conv is not None:
            return self.conv.geometry_from_msg(self.conv.geometry_to_msg(g))
        a = layouts.geometry_to_array(g)
        return layouts.geometry_from_array(a, reason=g.reason)

    def twist(self, v: float, w: float) -> None:
        if self.conv is not None:
            self.conv.twist_to_msg(v, w, True, self.header)


# ----------------------------------------------------------------------------------------------
# The two pipelines


class Timer:
    """Accumulates named stage times (ms) of one frame."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = {}

    def add(self, name: str, dt_s: float) -> None:
        self.ms[name] = self.ms.get(name, 0.0) + dt_s * 1e3

    def wrap(self, name: str, fn: Callable) -> Callable:
        def timed(*a, **kw):
            t0 = time.perf_counter()
            try:
                return fn(*a, **kw)
            finally:
                self.add(name, time.perf_counter() - t0)
        return timed


class _TimedCv2:
    """``estimation``'s view of cv2 with findHomography timed as stage H (h_method other
    than planar; the planar fit is wrapped by :class:`StageProbes`)."""

    def __init__(self, timer: Timer) -> None:
        self._timer = timer
        self.findHomography = timer.wrap('H', cv2.findHomography)

    def __getattr__(self, name: str) -> Any:
        return getattr(cv2, name)


class StageProbes:
    """Scoped instrumentation of ``core.estimation``: the robust F and H fits are timed.

    The estimator's own code runs unchanged; only the module globals it calls through are
    wrapped while the context is active, and restored afterwards.
    """

    NAMES = ('cv2', 'fit_planar_fundamental', '_opencv_fundamental', 'fit_planar_homography')

    def __init__(self, timer: Timer) -> None:
        self.timer = timer
        self.saved: dict[str, Any] = {}

    def __enter__(self) -> 'StageProbes':
        self.saved = {n: getattr(estimation, n) for n in self.NAMES}
        estimation.cv2 = _TimedCv2(self.timer)
        estimation.fit_planar_fundamental = self.timer.wrap('F', self.saved[
            'fit_planar_fundamental'])
        estimation._opencv_fundamental = self.timer.wrap('F', self.saved['_opencv_fundamental'])
        estimation.fit_planar_homography = self.timer.wrap('H', self.saved[
            'fit_planar_homography'])
        return self

    def __exit__(self, *exc: object) -> None:
        for n, v in self.saved.items():
            setattr(estimation, n, v)


class OursPipeline:
    """The package's pipeline: target features once, grey once, numpy codecs."""

    name = 'ours'

    def __init__(self, configs: dict, camera: PinholeCamera, target_rgb: np.ndarray,
                 codec: Codec) -> None:
        self.configs = configs
        self.camera = camera
        self.codec = codec
        self.matcher = FeatureMatcher(configs['matcher'])
        self.n_target = self.matcher.set_target(target_rgb, True)
        # detect() is shadowed on the instance so that match() calls it through the timer
        self._timer = Timer()
        detect = self.matcher.detect

        def timed_detect(*a: Any, **kw: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return detect(*a, **kw)
            finally:
                self._timer.add('detect_describe', time.perf_counter() - t0)
        self.matcher.detect = timed_detect  # type: ignore[method-assign]
        self.describe = (f"{configs['matcher'].detector} n_features "
                         f"{configs['matcher'].n_features}, ratio {configs['matcher'].ratio}, "
                         f"cross_check {configs['matcher'].cross_check}; F "
                         f"{configs['estimator'].f_method} {configs['estimator'].f_threshold_px}"
                         f" px, H {configs['estimator'].h_method} "
                         f"{configs['estimator'].h_threshold_px} px")
        self.reset()

    def reset(self) -> None:
        self.estimator = TwoViewEstimator(self.camera, self.configs['estimator'])

    def geometry(self, msg: Any, timer: Timer, stamp: float) -> TwoViewGeometry:
        t0 = time.perf_counter()
        rgb = self.codec.image_array(msg)
        grey = to_grey(rgb, True, self.matcher.config.mono)
        t1 = time.perf_counter()
        timer.add('image_conversion', t1 - t0)
        self._timer = timer
        m = self.matcher.match(grey)
        t2 = time.perf_counter()
        timer.add('match', (t2 - t1) - timer.ms.get('detect_describe', 0.0) * 1e-3)
        cur, tgt = self.codec.matches(m.current_px, m.target_px, m.score)
        t3 = time.perf_counter()
        timer.add('message_encoding', t3 - t2)
        before = timer.ms.get('F', 0.0) + timer.ms.get('H', 0.0)
        with StageProbes(timer):
            g = self.estimator(cur, tgt, stamp)
        t4 = time.perf_counter()
        fh = timer.ms.get('F', 0.0) + timer.ms.get('H', 0.0) - before
        timer.add('estimate_other', (t4 - t3) - fh * 1e-3)
        return g


class BaselinePipeline:
    """A tutorial's pipeline: SIFT + FLANN + ratio test, RANSAC F and H, all per frame."""

    name = 'baseline'
    RATIO = 0.7
    F_METHOD, F_THRESHOLD_PX, F_CONFIDENCE = cv2.FM_RANSAC, 3.0, 0.99
    H_METHOD, H_THRESHOLD_PX = cv2.RANSAC, 5.0

    def __init__(self, configs: dict, camera: PinholeCamera, target_rgb: np.ndarray,
                 codec: Codec) -> None:
        self.configs = configs
        self.camera = camera
        self.codec = codec
        self.target_msg = codec.image_msg(target_rgb)
        self.sift = cv2.SIFT_create()
        self.flann = cv2.FlannBasedMatcher(dict(algorithm=1, trees=5), dict(checks=50))
        self.min_inliers = configs['estimator'].min_inliers
        self.min_matches = configs['estimator'].min_matches
        self.describe = (f'sift (all keypoints), FLANN kd-tree knn ratio {self.RATIO}, '
                         f'F FM_RANSAC {self.F_THRESHOLD_PX} px conf {self.F_CONFIDENCE}, '
                         f'H RANSAC {self.H_THRESHOLD_PX} px; target recomputed per frame')
        self.n_target = len(self.sift.detect(to_grey(target_rgb), None))

    def reset(self) -> None:
        pass

    def geometry(self, msg: Any, timer: Timer, stamp: float) -> TwoViewGeometry:
        t0 = time.perf_counter()
        img = self.codec.image_array(msg)
        tgt_img = self.codec.image_array(self.target_msg)
        grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
        tgt_grey = cv2.cvtColor(tgt_img, cv2.COLOR_RGB2GRAY)
        t1 = time.perf_counter()
        timer.add('image_conversion', t1 - t0)
        kp1, des1 = self.sift.detectAndCompute(grey, None)
        kp2, des2 = self.sift.detectAndCompute(tgt_grey, None)
        t2 = time.perf_counter()
        timer.add('detect_describe', t2 - t1)
        good = []
        if des1 is not None and des2 is not None and len(kp1) >= 2 and len(kp2) >= 2:
            good = self._ratio_test(self.flann.knnMatch(des1, des2, k=2))
        cur = np.float32([kp1[m.queryIdx].pt for m in good]).reshape(-1, 2)
        tgt = np.float32([kp2[m.trainIdx].pt for m in good]).reshape(-1, 2)
        return self._encode_and_estimate(cur, tgt, t2, stamp, timer)

    def _ratio_test(self, pairs: Any) -> list:
        """Lowe's ratio test on k = 2 nearest neighbours."""
        return [p[0] for p in pairs if len(p) == 2 and p[0].distance < self.RATIO * p[1].distance]

    def _encode_and_estimate(self, cur: np.ndarray, tgt: np.ndarray, t2: float, stamp: float,
                             timer: Timer) -> TwoViewGeometry:
        """The matches through the wire's codec, then F and H; the stages timed from ``t2``
        (the end of detection)."""
        t3 = time.perf_counter()
        timer.add('match', t3 - t2)
        cur, tgt = self.codec.matches(cur, tgt, np.zeros(len(cur), np.float32))
        t4 = time.perf_counter()
        timer.add('message_encoding', t4 - t3)
        g = self._estimate(cur, tgt, stamp, timer)
        timer.add('estimate_other', (time.perf_counter() - t4)
                  - (timer.ms.get('F', 0.0) + timer.ms.get('H', 0.0)) * 1e-3)
        return g

    def _estimate(self, cur: np.ndarray, tgt: np.ndarray, stamp: float, timer: Timer
                  ) -> TwoViewGeometry:
        n = len(cur)
        if n < self.min_matches:
            timer.add('F', 0.0)
            timer.add('H', 0.0)
            return TwoViewGeometry(stamp=stamp, n_matches=n, reason='too few matches')
        c = self.camera.centred(cur)
        t = self.camera.centred(tgt)
        cv2.setRNGSeed(0)  # not in a tutorial; keeps the benchmark reproducible
        t0 = time.perf_counter()
        F, fmask = cv2.findFundamentalMat(t, c, self.F_METHOD, self.F_THRESHOLD_PX,
                                          self.F_CONFIDENCE)
        t1 = time.perf_counter()
        H, hmask = cv2.findHomography(t, c, self.H_METHOD, self.H_THRESHOLD_PX)
        t2 = time.perf_counter()
        timer.add('F', t1 - t0)
        timer.add('H', t2 - t1)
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
            # the geometry layout carries the inlier residuals (the tutorial stops before)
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


class StrongBaselinePipeline(BaselinePipeline):
    """The best standard OpenCV pipeline a user would write: the target's features computed
    once, brute-force knn with Lowe's ratio test, F by ``USAC_MAGSAC``, H by
    ``findHomography(USAC_MAGSAC)``.

    The detector is ours (``matcher.detector``: SIFT by default, ORB when the params file says
    so). The far views of the rendered world need SIFT's scale range (README, "Far starts"),
    so a user would pick it for either pipeline, and the comparison is of the matching and
    estimation around it. Else OpenCV's defaults, except ``nfeatures``, set to ours
    (``matcher.n_features``) so both spend the same keypoint budget; the norm is Hamming for
    ORB, L2 for SIFT; the ratio and the F / H thresholds are ours too (the params file's
    ``matcher.ratio``, ``estimator.f_threshold_px``, ``h_threshold_px``).
    """

    name = 'strong'
    F_METHOD = H_METHOD = cv2.USAC_MAGSAC

    def __init__(self, configs: dict, camera: PinholeCamera, target_rgb: np.ndarray,
                 codec: Codec) -> None:
        self.configs = configs
        self.camera = camera
        self.codec = codec
        m, e = configs['matcher'], configs['estimator']
        self.RATIO = float(m.ratio)
        self.F_THRESHOLD_PX = float(e.f_threshold_px)
        self.H_THRESHOLD_PX = float(e.h_threshold_px)
        self.F_CONFIDENCE = 0.99
        factory = {'orb': cv2.ORB_create, 'sift': cv2.SIFT_create}.get(m.detector)
        if factory is None:
            raise ValueError('the strong baseline offers orb and sift, the params file says '
                             f'matcher.detector {m.detector!r}')
        self.detector = factory(nfeatures=int(m.n_features))
        # the norm of our matcher's descriptors (MatcherConfig.binary: Hamming for ORB)
        norm = 'Hamming' if m.binary else 'L2'
        self.bf = cv2.BFMatcher(cv2.NORM_HAMMING if m.binary else cv2.NORM_L2)
        self.min_inliers = e.min_inliers
        self.min_matches = e.min_matches
        self.kp_t, self.des_t = self.detector.detectAndCompute(
            cv2.cvtColor(target_rgb, cv2.COLOR_RGB2GRAY), None)
        self.n_target = len(self.kp_t)
        self.pt_t = np.float32([k.pt for k in self.kp_t]).reshape(-1, 2)
        self.describe = (f'{m.detector} nfeatures {m.n_features} (else OpenCV defaults), BF '
                         f'{norm} knn ratio {self.RATIO}, F USAC_MAGSAC '
                         f'{self.F_THRESHOLD_PX} px conf {self.F_CONFIDENCE}, H USAC_MAGSAC '
                         f'{self.H_THRESHOLD_PX} px; target features computed once')

    def geometry(self, msg: Any, timer: Timer, stamp: float) -> TwoViewGeometry:
        t0 = time.perf_counter()
        grey = cv2.cvtColor(self.codec.image_array(msg), cv2.COLOR_RGB2GRAY)
        t1 = time.perf_counter()
        timer.add('image_conversion', t1 - t0)
        kp, des = self.detector.detectAndCompute(grey, None)
        t2 = time.perf_counter()
        timer.add('detect_describe', t2 - t1)
        good = []
        if des is not None and self.des_t is not None and len(kp) >= 2:
            good = self._ratio_test(self.bf.knnMatch(des, self.des_t, k=2))
        cur = np.float32([kp[m.queryIdx].pt for m in good]).reshape(-1, 2)
        tgt = self.pt_t[[m.trainIdx for m in good]].reshape(-1, 2)
        return self._encode_and_estimate(cur, tgt, t2, stamp, timer)


def process_frame(pipe: Any, ctrl: SwitchingController, msg: Any, t: float,
                  timer: Timer) -> tuple[TwoViewGeometry, float]:
    """One frame, image message to cmd_vel; returns the geometry and the wall time (ms)."""
    codec = pipe.codec
    t0 = time.perf_counter()
    g = pipe.geometry(msg, timer, t)
    t1 = time.perf_counter()
    g2 = codec.geometry(g)
    t2 = time.perf_counter()
    out = ctrl.step(t, g2)
    t3 = time.perf_counter()
    codec.twist(out.v, out.w)
    t4 = time.perf_counter()
    timer.add('message_encoding', (t2 - t1) + (t4 - t3))
    timer.add('controller', t3 - t2)
    return g, (t4 - t0) * 1e3


def make_controller(configs: dict, camera: PinholeCamera) -> SwitchingController:
    return SwitchingController(configs['controller'], camera.alpha_x, configs['policy'])


def frame_errors(g: TwoViewGeometry, pose: Pose2D, camera: PinholeCamera,
                 d_over_nz: Optional[float]) -> dict[str, float]:
    """Absolute errors of the estimated outputs against the analytic model (NaN if invalid)."""
    e_cx, e_tx = models.epipoles(pose, camera.alpha_x)
    out = {'e_cx_px': math.nan, 'e_tx_px': math.nan, 'h13_px': math.nan, 'h33': math.nan}
    if g.f_valid:
        out['e_cx_px'] = abs(g.e_cx - e_cx)
        out['e_tx_px'] = abs(g.e_tx - e_tx)
    if g.h_valid and d_over_nz is not None:
        h13, h33 = models.homography_elements(pose, d_over_nz, camera.alpha_x)
        out['h13_px'] = abs(g.h13 - h13)
        out['h33'] = abs(g.h33 - h33)
    return out


def accuracy_summary(rows: list[dict], geoms: list[TwoViewGeometry]) -> dict[str, Any]:
    acc: dict[str, Any] = {}
    for key in ('e_cx_px', 'e_tx_px', 'h13_px', 'h33'):
        vals = [r[key] for r in rows if math.isfinite(r[key])]
        acc[f'{key}_median_abs_error'] = float(np.median(vals)) if vals else math.nan
    n = max(len(geoms), 1)
    acc['f_valid_fraction'] = sum(g.f_valid for g in geoms) / n
    acc['h_valid_fraction'] = sum(g.h_valid for g in geoms) / n
    acc['matches_median'] = float(np.median([g.n_matches for g in geoms])) if geoms else 0.0
    acc['f_inliers_median'] = float(np.median([g.f_inliers for g in geoms])) if geoms else 0.0
    acc['h_inliers_median'] = float(np.median([g.h_inliers for g in geoms])) if geoms else 0.0
    res = [g.f_residual_px for g in geoms if g.f_valid and math.isfinite(g.f_residual_px)]
    acc['f_residual_px_median'] = float(np.median(res)) if res else math.nan
    return acc


def fit_plane(geoms: Sequence[TwoViewGeometry], poses: Sequence[Pose2D], alpha_x: float
              ) -> float:
    """``d_pi / n_z`` of the plane a pipeline's H estimates fit over the run (NaN when no H
    is valid). Per frame with a valid H, eq. 9 gives ``k = n_z / d_pi`` by least squares
    from ``h13 / alpha - sin(phi) = (x cos(phi) + z sin(phi)) k`` and ``h33 - cos(phi) =
    (z cos(phi) - x sin(phi)) k``; the plane is the median of those (an odd frame does not
    move it). The estimator may lock on another plane than the scene's dominant wall (a box
    nearer the camera): the error against the plane it fits is its own accuracy, the error
    against the wall also counts which plane it chose."""
    ks = []
    for g, p in zip(geoms, poses):
        if not g.h_valid:
            continue
        a1 = p.x * math.cos(p.phi) + p.z * math.sin(p.phi)
        a2 = p.z * math.cos(p.phi) - p.x * math.sin(p.phi)
        b1 = g.h13 / alpha_x - math.sin(p.phi)
        b2 = g.h33 - math.cos(p.phi)
        den = a1 * a1 + a2 * a2
        if math.isfinite(b1) and math.isfinite(b2) and den > 1e-6:
            ks.append((a1 * b1 + a2 * b2) / den)
    k = float(np.median(ks)) if ks else math.nan
    return 1.0 / k if math.isfinite(k) and k != 0.0 else math.nan


ERROR_KEYS = ('e_cx_px', 'e_tx_px', 'h13_px', 'h33')


def accuracy_common(frames: dict[str, list[dict]], names: Sequence[str]) -> dict[str, Any]:
    """Median absolute errors of the pipelines ``names`` over the frames valid for all of
    them (per output: F-valid for the epipoles, H-valid for h13, h33), the keys of
    ``accuracy.ours``; the H errors also against each one's fitted plane (``*_fitted``)."""
    rows = [frames[n] for n in names]
    out: dict[str, Any] = {n: {} for n in names}
    for key in ERROR_KEYS + ('h13_px_fit', 'h33_fit'):
        both = [k for k in range(len(rows[0]))
                if all(math.isfinite(r[k][key]) for r in rows)]
        label = (key.replace('_fit', '') + '_fitted') if key.endswith('_fit') else key
        for n, r in zip(names, rows):
            vals = [r[k][key] for k in both]
            out[n][f'{label}_median_abs_error'] = float(np.median(vals)) if vals else math.nan
    out['common_frames'] = sum(all(r[k]['f_valid'] for r in rows) for k in range(len(rows[0])))
    out['common_frames_h'] = sum(all(r[k]['h_valid'] for r in rows)
                                 for k in range(len(rows[0])))
    return out


def run_pipelines(pipes: Sequence[Any], msgs: Sequence[Any], poses: Sequence[Pose2D],
                  configs: dict, camera: PinholeCamera, d_over_nz: Optional[float],
                  repeats: int, log: Log) -> dict[str, dict]:
    """Each pipeline over all frames ``repeats`` times, interleaved; timings and accuracy."""
    per_frame = {p.name: np.full((repeats, len(msgs)), np.nan) for p in pipes}
    stages = {p.name: {s: np.full((repeats, len(msgs)), np.nan) for s in STAGES} for p in pipes}
    geoms: dict[str, list] = {p.name: [] for p in pipes}
    with report.bar(repeats * len(pipes) * len(msgs), 'bench', unit='frame',
                    quiet=log.quiet) as pb:
        for r in range(repeats):
            for p in pipes:
                p.reset()
                ctrl = make_controller(configs, camera)
                pb.set_postfix_str(f'{p.name} pass {r + 1}/{repeats}')
                for k, msg in enumerate(msgs):
                    timer = Timer()
                    g, ms = process_frame(p, ctrl, msg, k / CAMERA_HZ, timer)
                    per_frame[p.name][r, k] = ms
                    for s in STAGES:
                        stages[p.name][s][r, k] = timer.ms.get(s, 0.0)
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
            'target_features': int(p.n_target),
            'per_frame_ms': stats(frame_ms),
            'stages_ms': {s: float(np.median(np.median(stages[p.name][s], axis=0)))
                          for s in STAGES},
            'accuracy': acc,
            'frames': [{'pose': list(pose), 'ms': float(ms), 'n_matches': g.n_matches,
                        'f_valid': g.f_valid, 'h_valid': g.h_valid, **e}
                       for pose, ms, g, e in zip(poses, frame_ms, geoms[p.name], errs)],
        }
    return out


def profile_pipeline(pipe: Any, msgs: Sequence[Any], configs: dict, camera: PinholeCamera,
                     top: int = 12) -> list[dict]:
    """cProfile over one pass: the ``top`` functions by own time, ms per frame."""
    pipe.reset()
    ctrl = make_controller(configs, camera)
    prof = cProfile.Profile()
    prof.enable()
    for k, msg in enumerate(msgs):
        process_frame(pipe, ctrl, msg, k / CAMERA_HZ, Timer())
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


# ----------------------------------------------------------------------------------------------
# Closed loops for final_error_m


def sim_loop(world: Any, pipe: Any, configs: dict, duration_s: float) -> dict[str, Any]:
    """The closed loop in the PyBullet world: render -> pipeline -> controller -> wheels."""
    camera = world.camera_model()
    world.reset(START)
    pipe.reset()
    ctrl = make_controller(configs, camera)
    n = int(round(duration_s * CAMERA_HZ))
    t_wall = time.perf_counter()
    k = 0
    for k in range(n + 1):
        t = k / CAMERA_HZ
        msg = pipe.codec.image_msg(world.render())
        _, out = _frame_cmd(pipe, ctrl, msg, t)
        if out.converged:
            break
        world.set_command(out.v, out.w)
        world.step(1.0 / CAMERA_HZ)
    pose = world.pose()
    return {'final_error_m': math.hypot(pose.x, pose.z), 'x_m': abs(pose.x),
            'z_m': abs(pose.z), 'phi_deg': abs(math.degrees(pose.phi)),
            'converged': bool(ctrl.converged), 'sim_s': k / CAMERA_HZ,
            'wall_s': time.perf_counter() - t_wall}


def _frame_cmd(pipe: Any, ctrl: SwitchingController, msg: Any, t: float) -> tuple[Any, Any]:
    g = pipe.geometry(msg, Timer(), t)
    out = ctrl.step(t, pipe.codec.geometry(g))
    return g, out


def synth_loop(configs: dict, est_cfg: EstimatorConfig, noise_px: float,
               duration_s: float, scene: str) -> dict[str, Any]:
    from ..core.synthetic import SynthConfig, run_synthetic
    cfg = SynthConfig(start=START, scene=scene, noise_px=noise_px, seed=0,
                      duration=duration_s, controller=configs['controller'],
                      policy=configs['policy'], estimator=est_cfg)
    t0 = time.perf_counter()
    s = run_synthetic(cfg).summary
    e = s['final_error']
    return {'final_error_m': e['position_m'], 'x_m': e['x_m'], 'z_m': e['z_m'],
            'phi_deg': e['phi_deg'], 'converged': s['converged'], 'sim_s': s['duration_s'],
            'noise_px': noise_px, 'wall_s': time.perf_counter() - t0}


BASELINE_ESTIMATOR = dict(f_method='ransac', f_threshold_px=BaselinePipeline.F_THRESHOLD_PX,
                          h_method='ransac', h_threshold_px=BaselinePipeline.H_THRESHOLD_PX,
                          confidence=BaselinePipeline.F_CONFIDENCE)


# ----------------------------------------------------------------------------------------------
# Simulator fps and real-time factor


def sim_figures(scene: str, seed: int, poses: Sequence[Pose2D], n: int,
                world640: Any) -> dict[str, Any]:
    from ..sim.world import CameraSpec, P3DXWorld
    out: dict[str, Any] = {}

    def fps(world: Any) -> float:
        ts = []
        for pose in poses[:n]:
            t0 = time.perf_counter()
            world.render(pose)
            ts.append(time.perf_counter() - t0)
        return 1.0 / float(np.median(ts))

    out['fps_640x480'] = fps(world640)
    with P3DXWorld(scene, seed, camera=CameraSpec(width=320, height=240)) as w:
        out['fps_320x240'] = fps(w)
    w = world640
    w.reset(START)
    w.set_command(0.3, 0.05)
    phys, rend = [], []
    t_sim0 = w.sim_time
    t0 = time.perf_counter()
    for _ in range(max(n, 3)):
        a = time.perf_counter()
        w.step(1.0 / CAMERA_HZ)
        b = time.perf_counter()
        w.render()
        phys.append(b - a)
        rend.append(time.perf_counter() - b)
    wall = time.perf_counter() - t0
    out['real_time_factor'] = (w.sim_time - t_sim0) / wall
    out['camera_hz'] = CAMERA_HZ
    out['physics_ms_per_frame'] = float(np.median(phys) * 1e3)
    out['render_ms_per_frame'] = float(np.median(rend) * 1e3)
    out['renderer'] = 'egl' if w.using_egl else 'tiny_renderer'
    return out


# ----------------------------------------------------------------------------------------------
# ROS nodes


def proc_status_mb(pid: int, field: str) -> float:
    """A size field of /proc/PID/status (``VmRSS``, ``VmHWM``...) in MB; NaN if unreadable."""
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith(field + ':'):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return float('nan')


def peak_rss_mb(pid: int) -> float:
    """VmHWM of a process in MB (NaN when /proc is unreadable)."""
    return proc_status_mb(pid, 'VmHWM')


def rss_mb(pid: int) -> float:
    """VmRSS (the resident set now) of a process in MB (NaN when /proc is unreadable)."""
    return proc_status_mb(pid, 'VmRSS')


def _parse_cpus(spec: str, timing_cpu: int, allowed: set[int]) -> set[int]:
    if spec == 'all':
        return set(allowed)
    if spec == 'same':
        return {timing_cpu}
    cpus = {int(c) for c in spec.split(',') if c.strip()}
    if not cpus or not cpus <= allowed:
        raise ValueError(f'--ros-cpus {spec!r}: must be a subset of {sorted(allowed)}')
    return cpus


def ros_env(args: argparse.Namespace) -> tuple[int, dict[str, str]]:
    """The domain id (``--domain-id``, else the environment, else the default) and the
    environment of the node processes (localhost discovery, this checkout first on the path,
    the one-host DDS profile, which this process takes too: it publishes the images)."""
    domain = args.domain_id if args.domain_id is not None else int(
        os.environ.get('ROS_DOMAIN_ID', DEFAULT_DOMAIN_ID))
    return domain, graph.child_env(domain)


def start_nodes(params_file: str, camera: PinholeCamera, cpus: set[int],
                env: dict[str, str]) -> dict[str, subprocess.Popen]:
    """``feature_matcher``, ``model_estimator`` and ``switching_controller`` (autostart,
    TwistStamped) as processes on ``cpus``, logging warnings only, output discarded."""
    sets = {'matcher_node': {}, 'estimator_node': {},
            'controller_node': {'autostart': 'true', 'use_stamped': 'true',
                                'camera.alpha_x': repr(float(camera.alpha_x))}}
    procs: dict[str, subprocess.Popen] = {}
    own = os.sched_getaffinity(0)
    os.sched_setaffinity(0, cpus)  # the children inherit it
    try:
        for mod, values in sets.items():  # the defaults, then the overlay
            cmd = graph.command(mod, overlay_files(params_file), values, log_level='warn')
            procs[mod] = graph.spawn(cmd, env, stderr=subprocess.DEVNULL)
    finally:
        os.sched_setaffinity(0, own)
    return procs


class RosRig:
    """This process's side of the ROS measurements: publishes the frames (rgb8) and
    camera_info on a private context, records when matches, geometry and cmd_vel come back.

    ``rec``: ``published`` {stamp key (us): (publish ns, index)}, ``cmd`` [(key, arrival ns,
    frames published by then)], ``geom`` [(key, n_matches)], ``geom_at`` / ``matches_at``
    {key: arrival ns}.
    """

    def __init__(self, domain: int, camera: PinholeCamera,
                 frames_rgb: Sequence[np.ndarray]) -> None:
        import rclpy
        from geometry_msgs.msg import TwistStamped
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import CameraInfo, Image, PointCloud2
        from std_msgs.msg import Float64MultiArray, Header

        from ..nodes import conversions as conv
        self.rclpy, self.conv, self.Header = rclpy, conv, Header
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = node = rclpy.create_node('bench_publisher', context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(node)
        latest = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.VOLATILE)
        latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.img_pub = node.create_publisher(Image, 'camera/image_raw', latest)
        self.info_pub = node.create_publisher(CameraInfo, 'camera/camera_info', latest)
        self.tgt_pub = node.create_publisher(Image, 'target/image', latched)
        self.rec: dict[str, Any] = {'published': {}, 'cmd': [], 'geom': [], 'n_pub': 0,
                                    'geom_at': {}, 'matches_at': {}}
        rec = self.rec

        def on_cmd(msg: TwistStamped) -> None:
            now = time.time_ns()
            st = msg.header.stamp
            rec['cmd'].append((round((st.sec * 1_000_000_000 + st.nanosec) / 1e3), now,
                               rec['n_pub']))

        def on_geom(msg: Float64MultiArray) -> None:
            now = time.time_ns()
            a = np.asarray(msg.data)
            if a.size > 2:
                key = round(float(a[1]) * 1e6)
                rec['geom'].append((key, int(a[2])))
                rec['geom_at'][key] = now

        def on_matches(msg: PointCloud2) -> None:
            st = msg.header.stamp
            rec['matches_at'][round((st.sec * 1_000_000_000 + st.nanosec) / 1e3)] = \
                time.time_ns()

        node.create_subscription(TwistStamped, 'cmd_vel', on_cmd, 1000)
        node.create_subscription(Float64MultiArray, 'two_view/geometry', on_geom, 1000)
        node.create_subscription(PointCloud2, 'two_view/matches', on_matches, 1000)
        self.msgs = [conv.array_to_image_msg(f, 'rgb8', Header(frame_id='camera_optical_frame'))
                     for f in frames_rgb]
        self.info = conv.camera_to_camera_info(camera, Header(frame_id='camera_optical_frame'))

    def publish(self, k: int) -> int:
        """Publish frame ``k`` (cyclically) stamped now; returns the stamp in ns."""
        ns = (time.time_ns() // 1000) * 1000
        stamp = self.conv.sec_to_stamp(0.0)
        stamp.sec, stamp.nanosec = divmod(ns, 1_000_000_000)
        msg = self.msgs[k % len(self.msgs)]
        msg.header.stamp = stamp
        self.info.header.stamp = stamp
        self.info_pub.publish(self.info)
        self.img_pub.publish(msg)
        self.rec['n_pub'] += 1
        self.rec['published'][ns // 1000] = (ns, self.rec['n_pub'] - 1)
        return ns

    def wait_ready(self, procs: dict[str, subprocess.Popen], target_rgb: np.ndarray,
                   timeout_s: float) -> None:
        """Nodes up, target latched, then frames at 5 Hz until a geometry with matches."""
        end = time.monotonic() + timeout_s
        names = set(NODE_MODULES.values())
        while time.monotonic() < end and not names <= set(self.node.get_node_names()):
            self.ex.spin_once(timeout_sec=0.1)
            if any(p.poll() is not None for p in procs.values()):
                raise RuntimeError('a node process exited during start-up')
        tmsg = self.conv.array_to_image_msg(target_rgb, 'rgb8', self.Header(frame_id='camera'))
        self.tgt_pub.publish(tmsg)
        k = 0
        while time.monotonic() < end and not any(n > 0 for _, n in self.rec['geom']):
            self.publish(k)
            k += 1
            t_next = time.monotonic() + 0.2
            while time.monotonic() < t_next:
                self.ex.spin_once(timeout_sec=0.02)
        if not any(n > 0 for _, n in self.rec['geom']):
            raise RuntimeError('no geometry with matches came back from the nodes')

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)


@contextlib.contextmanager
def ros_lock(path: Optional[str], log: Log) -> Iterator[None]:
    """An exclusive flock on ``path`` (none when ``path`` is None) while the block runs."""
    if path is None:
        yield
        return
    with open(path, 'a') as f:
        log(f'waiting for the lock {path}')
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def compute_pass(pipe: Any, msgs: Sequence[Any], configs: dict, camera: PinholeCamera
                 ) -> dict[str, float]:
    """One pass of ``pipe`` over ``msgs`` in this process: median and p99 ms a frame."""
    pipe.reset()
    ctrl = make_controller(configs, camera)
    return stats([process_frame(pipe, ctrl, m, k / CAMERA_HZ, Timer())[1]
                  for k, m in enumerate(msgs)])


def ros_figures(args: argparse.Namespace, params_file: str, camera: PinholeCamera,
                target_rgb: np.ndarray, frames_rgb: Sequence[np.ndarray], cpus: set[int],
                durations: tuple[float, float], log: Log,
                compute: Optional[Callable[[], dict[str, float]]] = None) -> dict[str, Any]:
    """Images at each rate through the three node processes; latency, drops, backlog, RSS.

    ``compute``, when given, is timed right after each rate, the nodes alive and idle: the
    in-process time of the same pipeline under the machine's load of that moment
    (``compute_ms`` of each rate)."""

    domain, env = ros_env(args)
    stalls = stall_probe(cpus, 1.0 if args.quick else 3.0)
    log(f"machine stalls: {stalls['stalls_per_s']:.1f}/s over {stalls['floor_ms']:g} ms, "
        f"longest {stalls['longest_ms']:.0f} ms")
    procs = start_nodes(params_file, camera, cpus, env)
    out: dict[str, Any] = {'domain_id': domain, 'cpus': sorted(cpus), 'rates': [],
                           'machine_stalls': stalls}
    rig: Optional[RosRig] = None
    try:
        rig = RosRig(domain, camera, frames_rgb)
        rig.wait_ready(procs, target_rgb, 60.0 if not args.quick else 45.0)
        for rate, dur in zip(args.rates, durations * len(args.rates)):
            rr = _ros_rate(rig.ex, rig.rec, rig.publish, float(rate), dur)
            if compute is not None:
                rr['compute_ms'] = compute()
            out['rates'].append(rr)
            log(f'ROS {rate:g} Hz: latency median {rr["latency_ms"]["median"]:.1f} ms, '
                f'dropped {rr["dropped_frames"]}/{rr["published"]}')
        out['peak_rss_mb'] = {NODE_MODULES[m]: peak_rss_mb(p.pid) for m, p in procs.items()}
    finally:
        codes = graph.stop(procs)
        if rig is not None:
            rig.close()
    out['exit_codes'] = {NODE_MODULES[m]: c for m, c in codes.items()}
    primary = out['rates'][0]
    for key in ('latency_ms', 'input_hz', 'dropped_frames', 'max_backlog', 'backlog_growing'):
        out[key] = primary[key]
    return out


def _ros_rate(ex: Any, rec: dict, publish: Callable[[int], int], rate: float,
              duration: float, tick: Optional[Callable[[float], None]] = None
              ) -> dict[str, Any]:
    """Publish at ``rate`` for ``duration`` s, then drain; the figures of this rate.

    ``tick(seconds since the first frame)``, when given, is called between frames (the load
    benchmark samples the nodes' memory there).
    """
    period = 1.0 / rate
    keys = []
    t0 = time.monotonic()
    k = 0
    while True:
        now = time.monotonic()
        due = t0 + k * period
        if due > t0 + duration:
            break
        if tick is not None:
            tick(now - t0)
        if now >= due:
            keys.append(publish(k) // 1000)
            k += 1
            continue
        ex.spin_once(timeout_sec=min(due - now, 0.005))
    t_pub = time.monotonic() - t0
    drain = time.monotonic() + 1.0
    while time.monotonic() < drain:
        ex.spin_once(timeout_sec=0.02)
    mine = set(keys)
    pub = rec['published']
    lat, arrival, backlog = [], [], []
    hops: dict[str, list[float]] = {'image_to_matches': [], 'matches_to_geometry': [],
                                    'geometry_to_cmd_vel': []}
    for key, now_ns, n_pub in rec['cmd']:
        if key in mine:
            ns, idx = pub[key]
            lat.append((now_ns - ns) * 1e-6)
            arrival.append((now_ns - pub[keys[0]][0]) * 1e-9)
            backlog.append(n_pub - 1 - idx)
            m_ns, g_ns = rec['matches_at'].get(key), rec['geom_at'].get(key)
            if m_ns is not None and g_ns is not None:
                hops['image_to_matches'].append((m_ns - ns) * 1e-6)
                hops['matches_to_geometry'].append((g_ns - m_ns) * 1e-6)
                hops['geometry_to_cmd_vel'].append((now_ns - g_ns) * 1e-6)
    geoms = {key for key, _ in rec['geom'] if key in mine}
    third = max(len(lat) // 3, 1)
    first = float(np.median(lat[:third])) if lat else math.nan
    last = float(np.median(lat[-third:])) if lat else math.nan
    slope = float(np.polyfit(arrival, lat, 1)[0]) if len(lat) >= 3 else math.nan
    return {'rate_hz': rate, 'input_hz': (len(keys) - 1) / t_pub if len(keys) > 1 else 0.0,
            'duration_s': t_pub, 'published': len(keys), 'geometry': len(geoms),
            'commands': len(lat), 'dropped_frames': len(keys) - len(geoms),
            'latency_ms': stats(lat), 'latency_max_ms': float(max(lat)) if lat else math.nan,
            'max_backlog': int(max(backlog)) if backlog else 0,
            'hop_latency_ms': {k: stats(v)['median'] for k, v in hops.items()},
            'hop_latency_p99_ms': {k: stats(v)['p99'] for k, v in hops.items()},
            'latency_first_third_ms': first, 'latency_last_third_ms': last,
            'latency_trend_ms_per_s': slope,
            'backlog_growing': bool(last > first + max(5.0, 0.5 * first)) if lat else False}


# ----------------------------------------------------------------------------------------------
# Load benchmark (--load)


def memory_figures(samples: Sequence[tuple[float, float]], warmup_s: float,
                   window_s: float) -> dict[str, Any]:
    """RSS figures of one process from ``(seconds, MB)`` samples.

    ``after_warmup_mb``: median of the samples in ``[warmup_s, warmup_s + window_s)`` (the
    first sample from ``warmup_s`` on if none); ``end_mb``: median of the last ``window_s``;
    ``growth_pct`` between the two; ``max_mb``; ``slope_mb_per_min``: least-squares slope of
    the samples after the warm-up (a leak shows there even when the windows are noisy).
    """
    pts = [(float(t), float(m)) for t, m in samples if math.isfinite(m)]
    nan = float('nan')
    out: dict[str, Any] = {'after_warmup_mb': nan, 'end_mb': nan, 'max_mb': nan,
                           'growth_pct': nan, 'slope_mb_per_min': nan, 'n_samples': len(pts)}
    if not pts:
        return out
    t = np.array([p[0] for p in pts])
    mb = np.array([p[1] for p in pts])
    out['max_mb'] = float(mb.max())
    after = t >= warmup_s
    if not after.any():
        return out
    base = mb[after & (t < warmup_s + window_s)]
    base = base if base.size else mb[after][:1]
    end = mb[t >= t[-1] - window_s]
    out['after_warmup_mb'] = float(np.median(base))
    out['end_mb'] = float(np.median(end))
    out['growth_pct'] = 100.0 * (out['end_mb'] - out['after_warmup_mb']) / out['after_warmup_mb']
    if after.sum() >= 3 and np.ptp(t[after]) > 0:
        out['slope_mb_per_min'] = float(np.polyfit(t[after], mb[after], 1)[0] * 60.0)
    return out


def load_frames(scene: str, seed: int, width: int, height: int, n: int
                ) -> tuple[PinholeCamera, np.ndarray, list[np.ndarray]]:
    """Camera, target (rendered at the goal) and ``n`` frames along the approach, then back
    (so consecutive frames stay close), all at ``width`` x ``height``."""
    from ..sim.world import CameraSpec, P3DXWorld
    with P3DXWorld(scene, seed, camera=CameraSpec(width=width, height=height)) as world:
        camera = world.camera_model()
        target = world.render(Pose2D(0.0, 0.0, 0.0))
        frames = [world.render(p) for p in approach_poses(n)]
    return camera, target, frames + frames[-2:0:-1]


def run_load(args: argparse.Namespace) -> int:
    """The load benchmark: 0 when every target is met, 3 on a MISS."""
    import rclpy  # noqa: F401 - the ROS part is the whole point here

    log = Log(args.quiet)
    try:
        width, height = (int(v) for v in args.load_size.lower().split('x'))
    except ValueError:
        raise ValueError(f'--load-size must look like 1920x1080, got {args.load_size!r}')
    duration, rate = float(args.load_duration), float(args.load_rate)
    if not (duration > 0 and rate > 0 and width >= 16 and height >= 16):
        raise ValueError('--load-duration, --load-rate and --load-size must be positive')
    warmup = min(float(args.load_warmup), 0.25 * duration)
    window = max(1.0, 0.05 * duration)
    sample_period = min(0.5, duration / 20.0)
    params_file = str(args.params or default_params_path())
    allowed = os.sched_getaffinity(0)
    cpus = _parse_cpus(args.ros_cpus, max(allowed), allowed)
    n_frames = args.frames or 12
    log(f'rendering the target and {n_frames} frames at {width}x{height} '
        f'({args.scene}, seed {args.seed})')
    camera, target, frames = load_frames(args.scene, args.seed, width, height, n_frames)
    domain, env = ros_env(args)
    procs = start_nodes(params_file, camera, cpus, env)
    names = {m: NODE_MODULES[m] for m in procs}
    samples: dict[str, list[tuple[float, float]]] = {n: [] for n in names.values()}
    died_at: dict[str, float] = {}
    next_sample = [0.0]

    def tick(t: float) -> None:
        if t < next_sample[0]:
            return
        next_sample[0] = t + sample_period
        for m, p in procs.items():
            if p.poll() is not None:
                died_at.setdefault(names[m], t)
            else:
                samples[names[m]].append((t, rss_mb(p.pid)))

    rig: Optional[RosRig] = None
    try:
        rig = RosRig(domain, camera, frames)
        log(f'nodes on cores {sorted(cpus)}, domain {domain}: waiting for the first geometry')
        rig.wait_ready(procs, target, 90.0)
        log(f'{rate:g} Hz for {duration:g} s')
        rr = _ros_rate(rig.ex, rig.rec, rig.publish, rate, duration, tick)
        alive = {names[m]: p.poll() is None for m, p in procs.items()}
        for n, ok in alive.items():
            if not ok:
                died_at.setdefault(n, rr['duration_s'])  # during the drain at the latest
    finally:
        codes = graph.stop(procs)
        if rig is not None:
            rig.close()
    memory = {n: memory_figures(samples[n], warmup, window) for n in samples}
    for n, fig in memory.items():
        fig['samples'] = [[round(t, 3), round(m, 2)] for t, m in samples[n]]
    lat = dict(rr['latency_ms'], max=rr['latency_max_ms'])
    exit_codes = {names[m]: c for m, c in codes.items()}
    checks = {
        'memory': all(math.isfinite(f['growth_pct'])
                      and f['growth_pct'] <= LOAD_TARGETS['rss_growth_pct']
                      for f in memory.values()),
        'latency': rr['commands'] > 0 and math.isfinite(lat['p99'])
        and lat['p99'] <= LOAD_TARGETS['latency_p99_ms'],
        'no_crash': all(alive.values()) and all(c == 0 for c in exit_codes.values()),
    }
    result = {
        'mode': 'load', 'image': f'{width}x{height}', 'encoding': 'rgb8',
        'rate_hz': rate, 'input_hz': rr['input_hz'], 'duration_s': rr['duration_s'],
        'warmup_s': warmup, 'window_s': window, 'published': rr['published'],
        'answered': rr['commands'], 'geometry': rr['geometry'],
        'dropped': rr['dropped_frames'], 'latency_ms': lat,
        'latency_trend_ms_per_s': rr['latency_trend_ms_per_s'],
        'max_backlog': rr['max_backlog'], 'rss_mb': memory, 'alive_at_end': alive,
        'died_at_s': died_at, 'exit_codes': exit_codes, 'checks': checks,
        'pass': all(checks.values()), 'targets': LOAD_TARGETS,
        'meta': {'domain_id': domain, 'cpus': sorted(cpus), 'scene': args.scene,
                 'seed': args.seed, 'frames': len(frames), 'params': params_file,
                 'load_avg_1min': os.getloadavg()[0], 'cpus_online': os.cpu_count()},
    }
    print_load(result)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(_finite_or_none(result), indent=1))
    return 0 if result['pass'] else 3


def _pass(ok: bool) -> str:
    return 'PASS' if ok else 'MISS'


def print_load(r: dict) -> None:
    T, c, lat = r['targets'], r['checks'], r['latency_ms']
    print(f"load: {r['image']} {r['encoding']} at {r['rate_hz']:g} Hz (got "
          f"{r['input_hz']:.1f}) for {r['duration_s']:.1f} s into matcher -> estimator -> "
          f"controller (cores {r['meta']['cpus']}, load average {r['meta']['load_avg_1min']:.2f})")
    print(f"frames published {r['published']}, answered {r['answered']}, dropped "
          f"{r['dropped']} (no geometry), max backlog {r['max_backlog']}")
    print(f"latency image -> cmd_vel ms: median {lat['median']:.1f}, p99 {lat['p99']:.1f}, "
          f"max {lat['max']:.1f}; trend {r['latency_trend_ms_per_s']:+.2f} ms/s "
          f"(target p99 <= {T['latency_p99_ms']:g}: {_pass(c['latency'])})")
    print(f"{'RSS MB':<24}{'after warm-up':>14}{'end':>10}{'max':>10}{'growth %':>10}"
          f"{'MB/min':>10}")
    for name, f in r['rss_mb'].items():
        print(f"  {name:<22}{f['after_warmup_mb']:14.1f}{f['end_mb']:10.1f}{f['max_mb']:10.1f}"
              f"{f['growth_pct']:10.2f}{f['slope_mb_per_min']:10.2f}")
    print(f"memory growth after {r['warmup_s']:g} s warm-up (target <= {T['rss_growth_pct']:g} "
          f"%): {_pass(c['memory'])}")
    print(f"alive at the end {r['alive_at_end']}, exit codes {r['exit_codes']}: "
          f"{_pass(c['no_crash'])}")
    print(f"load benchmark: {_pass(r['pass'])}")


# ----------------------------------------------------------------------------------------------
# The command


def run(args: argparse.Namespace) -> int:
    """The whole benchmark; this process is pinned to ``--cpu`` while it runs."""
    affinity, threads = os.sched_getaffinity(0), cv2.getNumThreads()
    try:
        return _run(args)
    finally:
        os.sched_setaffinity(0, affinity)
        cv2.setNumThreads(threads)


def _run(args: argparse.Namespace) -> int:
    if args.load:
        return run_load(args)
    log = Log(args.quiet)
    quick = args.quick
    n_frames = args.frames or (6 if quick else 60)
    repeats = args.repeats or (1 if quick else 3)
    loop = args.loop or ('synth' if quick else 'sim')
    ros_dur = args.ros_duration or (2.0 if quick else 15.0)
    if n_frames < 2 or repeats < 1:
        raise ValueError(f'need --frames >= 2 and --repeats >= 1, got {n_frames}, {repeats}')
    params_file = str(args.params or default_params_path())
    configs = node_configs(params_file)[0]
    allowed = os.sched_getaffinity(0)
    cpu = args.cpu if args.cpu is not None else max(allowed)
    if cpu not in allowed:
        raise ValueError(f'--cpu {cpu} not among the allowed cores {sorted(allowed)}')
    ros_cpus = _parse_cpus(args.ros_cpus, cpu, allowed)
    pin({cpu})

    from ..sim.world import P3DXWorld
    log(f'world {args.scene} seed {args.seed}, {n_frames} frames, timing core {cpu}')
    world = P3DXWorld(args.scene, args.seed)
    results: dict[str, Any] = {}
    try:
        camera = world.camera_model()
        wall_x = world.scene.wall_x
        d_over_nz = -float(wall_x) if wall_x is not None else None
        poses = approach_poses(n_frames)
        target = world.render(Pose2D(0.0, 0.0, 0.0))
        frames = [world.render(p) for p in poses]
        codec = Codec()
        msgs = [codec.image_msg(f) for f in frames]
        ours = OursPipeline(configs, camera, target, codec)
        base = BaselinePipeline(configs, camera, target, codec)
        strong = StrongBaselinePipeline(configs, camera, target, codec)
        res = run_pipelines([ours, base, strong], msgs, poses, configs, camera, d_over_nz,
                            repeats, log)
        frames_err = {k: v['frames'] for k, v in res.items()}
        common_s = accuracy_common(frames_err, ('ours', 'strong'))
        common_t = accuracy_common(frames_err, ('ours', 'baseline'))
        results = {
            'per_frame_ms': res['ours']['per_frame_ms'],
            'baseline_per_frame_ms': res['baseline']['per_frame_ms'],
            'speedup_vs_baseline': (res['baseline']['per_frame_ms']['median']
                                    / res['ours']['per_frame_ms']['median']),
            'stages_ms': res['ours']['stages_ms'],
            'baseline_stages_ms': res['baseline']['stages_ms'],
            'accuracy': {'ours': res['ours']['accuracy'],
                         'baseline': res['baseline']['accuracy'],
                         'strong': res['strong']['accuracy'],
                         'model': 'core.models epipoles / homography_elements, '
                                  f'd_pi/n_z = {d_over_nz} (the wall); *_fitted: against the '
                                  'plane each estimate fits best (d_over_nz_fitted)'},
            'strong_baseline': {
                'describe': strong.describe,
                'per_frame_ms': res['strong']['per_frame_ms'],
                'stages_ms': res['strong']['stages_ms'],
                'speedup': (res['strong']['per_frame_ms']['median']
                            / res['ours']['per_frame_ms']['median']),
                'accuracy_common': {'ours': common_s['ours'], 'strong': common_s['strong']},
                'common_frames': common_s['common_frames'],
                'common_frames_h': common_s['common_frames_h'],
            },
            'baseline_common': {
                'accuracy_common': {'ours': common_t['ours'],
                                    'tutorial': common_t['baseline']},
                'common_frames': common_t['common_frames'],
                'common_frames_h': common_t['common_frames_h'],
            },
        }
        stopping.keep_partial(results=results)  # what an interrupted bench's JSON keeps
        if args.profile:
            log('profiling')
            results['profile'] = {p.name: profile_pipeline(p, msgs, configs, camera)
                                  for p in (ours, base, strong)}
        loop_file = str(args.loop_params or params_file)
        loop_cfg = node_configs(loop_file)[0]
        dur = args.loop_duration or (10.0 if quick else 1.5 * loop_cfg['controller'].T2)
        if loop == 'sim':
            log(f'closed loop in the simulator, {dur:g} s each, {Path(loop_file).name}')
            loops = {'ours': sim_loop(world, ours, loop_cfg, dur),
                     'baseline': sim_loop(world, base, loop_cfg, dur)}
        elif loop == 'synth':
            noise = {k: res[k]['accuracy']['f_residual_px_median'] for k in res}
            noise = {k: v if math.isfinite(v) else 1.0 for k, v in noise.items()}
            base_est = dataclasses.replace(configs['estimator'], **BASELINE_ESTIMATOR)
            loops = {'ours': synth_loop(loop_cfg, configs['estimator'], noise['ours'], dur,
                                        args.scene),
                     'baseline': synth_loop(loop_cfg, base_est, noise['baseline'], dur,
                                            args.scene)}
        else:
            loops = {}
        results['final_error_m'] = {k: loops[k]['final_error_m'] if loops else math.nan
                                    for k in ('ours', 'baseline')}
        results['closed_loop'] = {'kind': loop, 'duration_s': dur, 'start': list(START),
                                  'params': loop_file, **loops}
        if not args.no_sim:
            log('simulator fps / real-time factor')
            results['sim'] = sim_figures(args.scene, args.seed, poses,
                                         min(n_frames, 3 if quick else 20), world)
    finally:
        world.close()
    if not args.no_ros:
        try:
            import rclpy  # noqa: F401
        except ImportError:
            results['ros'] = {'skipped': 'rclpy is not installed'}
        else:
            log(f'ROS nodes on cores {sorted(ros_cpus)}, {ros_dur:g} s per rate')
            try:
                with ros_lock(args.ros_lock, log):
                    results['ros'] = ros_figures(
                        args, params_file, camera, target, frames, ros_cpus, (ros_dur,), log,
                        lambda: compute_pass(ours, msgs, configs, camera))
            except (RuntimeError, OSError) as exc:  # keep the figures measured so far
                if stopping.requested():  # a Ctrl-C that came out of rclpy as an error
                    raise KeyboardInterrupt from exc
                log(f'ROS measurements failed: {exc}')
                results['ros'] = {'skipped': f'failed: {exc}'}
    if 'rates' in results.get('ros', {}):
        results['latency_ratio'] = latency_ratio(results['ros'], results['per_frame_ms'])
    results['meta'] = {
        'quick': quick, 'frames': n_frames, 'repeats': repeats, 'scene': args.scene,
        'seed': args.seed, 'image': f'{camera.width}x{camera.height}', 'timing_cpu': cpu,
        'opencv': cv2.__version__, 'opencv_threads': cv2.getNumThreads(),
        'codec': codec.kind, 'params': params_file, 'ours': ours.describe,
        'baseline': base.describe, 'strong': strong.describe, 'targets': TARGETS,
        'load_avg_1min': os.getloadavg()[0], 'cpus_online': os.cpu_count(),
        'approach': 'lane change from (1, -3, 0 deg) to the target (see --help)',
    }
    results['frames'] = {k: res[k]['frames'] for k in ('ours', 'baseline', 'strong')}
    print_table(results)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(_finite_or_none(results), indent=1))
    return 0


def latency_ratio(ros: dict, compute: dict[str, float]) -> dict[str, Any]:
    """The ROS latency beside the in-process compute of the same run, per rate.

    ``compute_ms``: ours end to end in this process, one core (image message to twist, the
    codecs included), timed right after that rate (the rate's own ``compute_ms``, so both
    see the machine's load of the same minute; else ``compute``, the vision figures of 2.);
    ``dds_overhead_ms`` = latency - compute (median from medians, p99 from
    p99s: an estimate, the two tails need not fall on the same frames); the machine's stalls
    (a bare loop, before the nodes started) beside them: a p99 near ``longest_ms`` is the
    machine's, not the pipeline's."""
    st = ros.get('machine_stalls', {})
    out: dict[str, Any] = {'compute_ms': dict(compute), 'rates': [],
                           'machine_stalls': {k: st.get(k) for k in ('stalls_per_s',
                                                                     'longest_ms')}}
    for rr in ros['rates']:
        lat = rr['latency_ms']
        comp = rr.get('compute_ms', compute)
        out['rates'].append({
            'rate_hz': rr['rate_hz'], 'latency_ms': dict(lat), 'compute_ms': dict(comp),
            'dds_overhead_ms': {q: lat[q] - comp[q] for q in ('median', 'p99')},
            'latency_over_compute': {q: lat[q] / comp[q] if comp[q] > 0 else math.nan
                                     for q in ('median', 'p99')},
            'hop_latency_ms': rr.get('hop_latency_ms'),
        })
    return out


def _check(ok: Optional[bool]) -> str:
    return '' if ok is None else ('ok' if ok else 'MISS')


def print_table(r: dict) -> None:
    """The figures with the targets beside them."""
    T = TARGETS
    ours, base = r['per_frame_ms'], r['baseline_per_frame_ms']
    acc_o, acc_b = r['accuracy']['ours'], r['accuracy']['baseline']
    rows = [('vision+control ms/frame (median)', f"{ours['median']:.1f}",
             f"{base['median']:.1f}", f"<= {T['per_frame_median_ms']:g}",
             _check(ours['median'] <= T['per_frame_median_ms'])),
            ('vision+control ms/frame (p99)', f"{ours['p99']:.1f}", f"{base['p99']:.1f}", '',
             ''),
            ('speedup vs baseline', f"{r['speedup_vs_baseline']:.2f}x", '',
             f">= {T['speedup_vs_baseline']:g}x",
             _check(r['speedup_vs_baseline'] >= T['speedup_vs_baseline']))]
    for key in ('e_cx_px', 'e_tx_px', 'h13_px', 'h33'):
        k = f'{key}_median_abs_error'
        rows.append((f'|{key}| error (median)', f'{acc_o[k]:.3g}', f'{acc_b[k]:.3g}',
                     '<= baseline', _check(acc_o[k] <= acc_b[k])
                     if math.isfinite(acc_o[k]) and math.isfinite(acc_b[k]) else ''))
    for k in ('f_valid_fraction', 'h_valid_fraction'):
        rows.append((k, f'{acc_o[k]:.2f}', f'{acc_b[k]:.2f}', '', ''))
    sb = r.get('strong_baseline')
    if sb:
        rows.append(('strong baseline ms/frame (median, p99)',
                     f"{ours['median']:.1f}", f"{sb['per_frame_ms']['median']:.1f} "
                     f"/ {sb['per_frame_ms']['p99']:.0f}", '', ''))
        rows.append(('speedup vs strong baseline', f"{sb['speedup']:.2f}x", '',
                     f">= {T['speedup_vs_strong']:g}x",
                     _check(sb['speedup'] >= T['speedup_vs_strong'])))
        ac = sb['accuracy_common']
        for key in ('e_cx_px', 'e_tx_px', 'h13_px', 'h33', 'h13_px_fitted', 'h33_fitted'):
            k = f'{key}_median_abs_error'
            a_o, a_s = ac['ours'][k], ac['strong'][k]
            ok = a_o <= a_s if math.isfinite(a_o) and math.isfinite(a_s) else None
            rows.append((f'|{key}| common, vs strong', f'{a_o:.3g}', f'{a_s:.3g}',
                         '<= strong' if key.startswith('e_') else '', _check(ok)
                         if key.startswith('e_') else ''))
        rows.append(('common frames (F / H), vs strong', f"{sb['common_frames']}",
                     f"{sb['common_frames_h']}", '', ''))
    bc = r.get('baseline_common')
    if bc:
        for key in ('e_cx_px', 'e_tx_px', 'h13_px', 'h33'):
            k = f'{key}_median_abs_error'
            rows.append((f'|{key}| common, vs tutorial', f"{bc['accuracy_common']['ours'][k]:.3g}",
                         f"{bc['accuracy_common']['tutorial'][k]:.3g}", '', ''))
    fe = r['final_error_m']
    if math.isfinite(fe['ours']):
        rows.append((f"final error m ({r['closed_loop']['kind']} loop)", f"{fe['ours']:.3f}",
                     f"{fe['baseline']:.3f}", '<= baseline', _check(fe['ours'] <= fe['baseline'])))
    print(f"{'figure':<38}{'ours':>12}{'baseline':>12}{'target':>14}{'':>6}")
    for name, a, b, t, c in rows:
        print(f'{name:<38}{a:>12}{b:>12}{t:>14}{c:>6}')
    strong = (r.get('strong_baseline') or {}).get('stages_ms')
    print(f"{'stage (median ms)':<38}{'ours':>12}{'baseline':>12}"
          + (f"{'strong':>12}" if strong else ''))
    for s in STAGES:
        print(f"  {s:<36}{r['stages_ms'][s]:12.2f}{r['baseline_stages_ms'][s]:12.2f}"
              + (f'{strong[s]:12.2f}' if strong else ''))
    sim = r.get('sim')
    if sim:
        print(f"sim fps 640x480 {sim['fps_640x480']:.1f}, 320x240 {sim['fps_320x240']:.1f}; "
              f"real-time factor at {sim['camera_hz']:g} Hz {sim['real_time_factor']:.2f} "
              f"(target >= {T['sim_real_time_factor']:g}: "
              f"{_check(sim['real_time_factor'] >= T['sim_real_time_factor'])})")
    ros = r.get('ros')
    if ros and 'rates' in ros:
        for i, rr in enumerate(ros['rates']):
            lat = rr['latency_ms']
            tgt = ''
            if i == 0:
                ok = (lat['median'] <= T['ros_latency_median_ms']
                      and lat['p99'] <= T['ros_latency_p99_ms'] and not rr['backlog_growing'])
                tgt = (f" (target median <= {T['ros_latency_median_ms']:g}, p99 <= "
                       f"{T['ros_latency_p99_ms']:g}, no backlog: {_check(ok)})")
            print(f"ROS {rr['rate_hz']:g} Hz (got {rr['input_hz']:.1f}): latency median "
                  f"{lat['median']:.1f} ms, p99 {lat['p99']:.1f} ms; dropped "
                  f"{rr['dropped_frames']}/{rr['published']}; max backlog {rr['max_backlog']}; "
                  f"trend {rr['latency_trend_ms_per_s']:+.2f} ms/s{tgt}")
            print('  hops (median / p99 ms, as this process sees them): ' + ', '.join(
                f'{k} {v:.1f} / {rr["hop_latency_p99_ms"][k]:.1f}'
                for k, v in rr['hop_latency_ms'].items()))
        lr = r.get('latency_ratio')
        if lr:
            for x in lr['rates']:
                print(f"  {x['rate_hz']:g} Hz: latency / in-process compute = "
                      f"{x['latency_over_compute']['median']:.2f} (median), "
                      f"{x['latency_over_compute']['p99']:.2f} (p99); DDS overhead "
                      f"{x['dds_overhead_ms']['median']:.1f} / {x['dds_overhead_ms']['p99']:.1f}"
                      f" ms (median / p99) over a compute of {x['compute_ms']['median']:.1f} / "
                      f"{x['compute_ms']['p99']:.1f} ms")
        print('peak RSS MB: ' + ', '.join(f'{k} {v:.0f}' for k, v in ros['peak_rss_mb'].items()))
        st = ros.get('machine_stalls')
        if st:
            line = (f"machine stalls (a bare busy loop, before the nodes started): "
                    f"{st['stalls_per_s']:.1f}/s over {st['floor_ms']:g} ms, longest "
                    f"{st['longest_ms']:.0f} ms")
            if st['longest_ms'] > T['ros_latency_p99_ms']:
                line += ': longer than the p99 target on their own'
            print(line)
    elif ros:
        print(f"ROS: skipped ({ros.get('skipped')})")
    prof = r.get('profile')
    if prof:
        for name, rows_p in prof.items():
            print(f'hot spots, {name} (own ms/frame):')
            for row in rows_p[:8]:
                print(f"  {row['own_ms_per_frame']:8.2f}  {row['function']}")


def main(argv: Optional[Sequence[str]] = None) -> int:
    from ..cli import main as cli_main
    return cli_main(['bench', *(sys.argv[1:] if argv is None else argv)])


if __name__ == '__main__':
    raise SystemExit(main())
