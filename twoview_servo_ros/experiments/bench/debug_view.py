"""What the debug image costs: ``core.debug_view.draw_debug_image`` on rendered frame pairs.

The estimator draws ``two_view/debug_image`` only while someone subscribes, at most
``debug_image_max_hz`` frames a second; this is the price of one frame then. The PyBullet
world renders the target image at the target pose and a current image at each of
:data:`POSES`; the pipeline of the params file (the package defaults unless ``--params``)
matches and estimates them once, then the drawing alone is timed ``--repeats`` times a pose
on one OpenCV thread (wall and CPU time, milliseconds). Rendering, matching and the
message's copy into a sensor_msgs/Image are not in the figure.

    python -m twoview_servo_ros.experiments.bench.debug_view [--scene mixed] [--repeats 200]
        [--image-profile clean] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Optional, Sequence

import cv2
import numpy as np

from ...cli import types as T
from ...core.debug_view import draw_debug_image
from ...core.frames import Pose2D
from ...core.params import node_configs

# current poses (paper frame): near the goal (most matches), the real robot's start, farther
POSES = ((0.3, -1.5, 5.0), (1.0, -3.0, 0.0), (-1.0, -6.0, -8.0))


def debug_view_cost(scene: str = 'mixed', seed: int = 0, repeats: int = 200,
                    image_profile: str = 'clean', params: Optional[str] = None,
                    poses: Sequence[tuple[float, float, float]] = POSES) -> dict[str, Any]:
    """Median and p99 (ms, over every pose's draws) of drawing one debug image."""
    from ...core.pipeline import Pipeline
    from ...sim.image_profiles import apply_profile, frame_rng
    from ...sim.world import P3DXWorld
    cv2.setNumThreads(1)
    configs, limits = node_configs(params)
    wall: list[float] = []
    cpu: list[float] = []
    per_pose = []
    with P3DXWorld(scene, seed) as world:
        camera = world.camera_model()
        target = apply_profile(world.render(Pose2D(0.0, 0.0, 0.0)), image_profile,
                               frame_rng(seed, 0), 'target')
        for k, (x, z, phi) in enumerate(poses):
            current = apply_profile(world.render(Pose2D(x, z, math.radians(phi))),
                                    image_profile, frame_rng(seed, k + 1), 'homing')
            pipe = Pipeline(configs, camera, limits)
            pipe.set_target(target)
            res = pipe.step(current, 0.0)
            m, g = res.matches, res.geometry
            out = None
            w_ms = []
            for _ in range(repeats):
                t0, c0 = time.perf_counter(), time.thread_time()
                out = draw_debug_image(current, target, m.current_px, m.target_px, g,
                                       camera, int(res.state['delta']),
                                       str(res.state['phase']))
                w_ms.append(1e3 * (time.perf_counter() - t0))
                cpu.append(1e3 * (time.thread_time() - c0))
            wall += w_ms
            per_pose.append({'pose': [x, z, phi], 'matches': int(len(m.current_px)),
                             'f_inliers': int(g.f_inliers), 'h_inliers': int(g.h_inliers),
                             'median_ms': float(np.median(w_ms)),
                             'image_shape': list(out.shape) if out is not None else None})
    return {'scene': scene, 'seed': seed, 'image_profile': image_profile,
            'camera': [camera.width, camera.height], 'repeats': repeats,
            'wall_ms': {'median': float(np.median(wall)), 'p99': float(np.percentile(wall, 99))},
            'cpu_ms': {'median': float(np.median(cpu)), 'p99': float(np.percentile(cpu, 99))},
            'poses': per_pose}


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--scene', default='mixed', choices=T.RENDERED_SCENES)
    ap.add_argument('--seed', type=T.seed, default=0, help='scene seed')
    ap.add_argument('--repeats', type=T.positive_int, default=200, help='draws a pose')
    ap.add_argument('--image-profile', choices=T.IMAGE_PROFILES, default='clean')
    ap.add_argument('--params', type=T.existing_path, default=None)
    ap.add_argument('--json', default=None, help='write the figures here')
    args = ap.parse_args(argv)
    rep = debug_view_cost(args.scene, args.seed, args.repeats, args.image_profile,
                          args.params)
    for p in rep['poses']:
        print(f"pose {tuple(p['pose'])}: {p['matches']} matches ({p['f_inliers']} F, "
              f"{p['h_inliers']} H inliers), median {p['median_ms']:.2f} ms")
    print(f"debug image {rep['camera'][0]}x{rep['camera'][1]} x2, {rep['scene']}: "
          f"median {rep['wall_ms']['median']:.2f} ms, p99 {rep['wall_ms']['p99']:.2f} ms "
          f"wall (CPU median {rep['cpu_ms']['median']:.2f}, p99 {rep['cpu_ms']['p99']:.2f}) "
          f"over {len(rep['poses'])} x {rep['repeats']} draws")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(rep, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
