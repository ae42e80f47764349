"""``twoview-servo bench``: speed and accuracy of the vision + control pipeline.

What is measured (all in one run, so the figures share the machine's load):

1. Frames. The PyBullet world (``--scene``, default mixed, seed 0) renders the target image at
   (0, 0, 0) and ``--frames`` current images along a recorded approach: a smooth lane change
   from (1, -3, 0 deg) to the target, ``x = x0 (1 - smoothstep(s))``, ``z = z0 (1 - s)``,
   the heading along the path (0 at both ends, about 27 deg in the middle), ``s`` up to 0.97.
2. Vision + control, one core. Three configurations process the same frames, from the
   sensor_msgs/Image to the cmd_vel, ``--repeats`` times, interleaved:

   - ``ours``: the params file's matcher and estimator (config/twoview_servo.yaml), the
     target's features computed once, one grey conversion, the numpy message codecs;
   - ``baseline``, as a tutorial writes it: SIFT, FLANN kd-tree knn with Lowe's ratio 0.7,
     ``findFundamentalMat(FM_RANSAC, 3 px, 0.99)``, ``findHomography(RANSAC, 5 px)``, the
     target's grey image and features recomputed for every frame;
   - ``strong`` (JSON ``strong_baseline``), the best standard OpenCV pipeline a user would
     write instead: our detector as OpenCV builds it (SIFT by default; its defaults but
     ``nfeatures`` = ours), the target's features computed once, brute-force knn (L2, or
     Hamming for ORB) with the ratio test (ours' ratio),
     ``findFundamentalMat(USAC_MAGSAC)`` and ``findHomography(USAC_MAGSAC)`` at ours'
     thresholds. ``speedup`` = its time / ours.

   Each is a ``core.pipeline.Pipeline`` (``fronts``): its own matcher and estimator, then
   the same servo loop (servo clock 10 Hz, the params file's velocity limits), with the
   message codecs as the wire between the stages. The stage times come from the pipeline's
   timing hooks (``core.timing``). ``per_frame_ms`` is the end-to-end time of a frame
   (median over the repeats, then median and p99 over the frames); ``stages_ms`` the medians
   of image_conversion, detect_describe, match, F, H (the robust fits alone;
   ``estimate_other`` is the rest of the estimator), controller and message_encoding
   (matches and geometry encoded and decoded, the twist encoded).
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
   runs it in the PyBullet world in this process, the run of ``sweep --world sim``
   (``experiments.sweep.run_rendered``: lockstep, 10 Hz camera, the ideal rig, the core
   objects the nodes use; it ends at the frame where the servo ends it or servo time reaches
   the duration, the pose of that frame), with the controller of ``--loop-params``, by
   default the params file's, both configurations under it; ``--loop synthetic`` in the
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
import dataclasses
import json
import math
import os
import sys
from pathlib import Path
from typing import Any, Optional, Sequence

import cv2

from ...cli import types as T
from ...processes import stopping
from ...core.frames import Pose2D
from ...core.params import default_params_path, node_configs
from .accuracy import accuracy_common
from .common import DEFAULT_DOMAIN_ID, START, Codec, Log, approach_poses, finite_or_none, pin
from .fronts import (
    BASELINE_ESTIMATOR, compute_pass, ours_front, profile_pipeline, run_pipelines, strong_front,
    tutorial_front,
)
from .load import run_load
from .loops import sim_figures, sim_loop, synth_loop
from .ros import latency_ratio, parse_cpus, ros_figures, ros_lock
from .table import TARGETS, print_table


#: bench --loop's choices
LOOPS = ('sim', 'synthetic', 'none')


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    return T.subcommand(subparsers, 'bench', 'speed and accuracy benchmark: ours against a '
                        'tutorial baseline, the ROS nodes, the simulator', __doc__,
                        add_arguments, run)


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
    # the worlds as sweep --world spells them; the run code still says synth
    p.add_argument('--loop', type=T.choice('--loop', LOOPS, old={'synth': 'synthetic'},
                                           value={'synthetic': 'synth'}),
                   metavar=T.choices_metavar(LOOPS), default=None,
                   help='closed loop for final_error_m: sim (the PyBullet world), synthetic '
                   '(the synthetic points; synth, the old spelling, still works) or none '
                   '(default sim, quick synthetic)')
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
    configs, limits = node_configs(params_file)
    allowed = os.sched_getaffinity(0)
    cpu = args.cpu if args.cpu is not None else max(allowed)
    if cpu not in allowed:
        raise ValueError(f'--cpu {cpu} not among the allowed cores {sorted(allowed)}')
    ros_cpus = parse_cpus(args.ros_cpus, cpu, allowed)
    pin({cpu})

    from ...sim.world import P3DXWorld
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
        ours, base, strong = (make(configs, camera, limits, codec, target)
                              for make in (ours_front, tutorial_front, strong_front))
        res = run_pipelines([ours, base, strong], msgs, poses, camera, d_over_nz, repeats,
                            log)
        results = vision_results(res, strong, d_over_nz)
        stopping.keep_partial(results=results)  # what an interrupted bench's JSON keeps
        if args.profile:
            log('profiling')
            results['profile'] = {p.name: profile_pipeline(p, msgs)
                                  for p in (ours, base, strong)}
        results.update(closed_loops(args, loop, params_file, configs, res, log))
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
                        lambda: compute_pass(ours, msgs))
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
        Path(args.json).write_text(json.dumps(finite_or_none(results), indent=1))
    return 0


def vision_results(res: dict[str, dict], strong: Any, d_over_nz: Optional[float]
                   ) -> dict[str, Any]:
    """The vision figures of the three pipelines (2. and 3. above) as the JSON holds them."""
    frames_err = {k: v['frames'] for k, v in res.items()}
    common_s = accuracy_common(frames_err, ('ours', 'strong'))
    common_t = accuracy_common(frames_err, ('ours', 'baseline'))
    return {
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


def closed_loops(args: argparse.Namespace, loop: str, params_file: str, configs: dict,
                 res: dict[str, dict], log: Log) -> dict[str, Any]:
    """``final_error_m`` and ``closed_loop``: ours and the tutorial baseline closing the loop
    (``--loop sim|synth|none``) under the controller of ``--loop-params``."""
    loop_file = str(args.loop_params or params_file)
    loop_cfg, loop_limits = node_configs(loop_file)
    dur = args.loop_duration or (10.0 if args.quick else 1.5 * loop_cfg['controller'].T2)
    if loop == 'sim':
        log(f'closed loop in the simulator, {dur:g} s each, {Path(loop_file).name}')
        loops = {name: sim_loop(front, args.scene, args.seed, params_file, loop_file, dur)
                 for name, front in (('ours', 'ours'), ('baseline', 'tutorial'))}
    elif loop == 'synth':
        noise = {k: res[k]['accuracy']['f_residual_px_median'] for k in res}
        noise = {k: v if math.isfinite(v) else 1.0 for k, v in noise.items()}
        base_est = dataclasses.replace(configs['estimator'], **BASELINE_ESTIMATOR)
        loops = {'ours': synth_loop(loop_cfg, loop_limits, configs['estimator'],
                                    noise['ours'], dur, args.scene),
                 'baseline': synth_loop(loop_cfg, loop_limits, base_est,
                                        noise['baseline'], dur, args.scene)}
    else:
        loops = {}
    return {'final_error_m': {k: loops[k]['final_error_m'] if loops else math.nan
                              for k in ('ours', 'baseline')},
            'closed_loop': {'kind': loop, 'duration_s': dur, 'start': list(START),
                            'params': loop_file, **loops}}


def main(argv: Optional[Sequence[str]] = None) -> int:
    from ...cli import main as cli_main
    return cli_main(['bench', *(sys.argv[1:] if argv is None else argv)])


if __name__ == '__main__':
    raise SystemExit(main())
