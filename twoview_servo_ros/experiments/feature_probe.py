"""How well do the simulator's scenes support the two-view models? A benchmark-like probe.

For each scene it renders the target image at (0, 0, 0) and current images at the paper's
start poses, matches ORB and SIFT features against the target (ratio test), fits F
(USAC_MAGSAC, 1 px) and H (USAC_MAGSAC, 2 px, target -> current) and prints a table of
matches, F inliers, H inliers and render time. The estimator settings here are the probe's
own; the servo loop takes its settings from config/.

    python -m twoview_servo_ros.experiments.feature_probe [--scenes mixed] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from ..core.frames import Pose2D
from ..sim.scenes import SCENES
from ..sim.world import P3DXWorld

# (label, paper pose): the paper's real-robot start, its three simulated starts, a near one
POSES: tuple[tuple[str, Pose2D], ...] = (
    ('(1,-3,0)', Pose2D(1.0, -3.0, 0.0)),
    ('(-2,-10,-20)', Pose2D(-2.0, -10.0, math.radians(-20.0))),
    ('(-8,-20,-10)', Pose2D(-8.0, -20.0, math.radians(-10.0))),
    ('(5,-15,5)', Pose2D(5.0, -15.0, math.radians(5.0))),
    ('(0,-1,0)', Pose2D(0.0, -1.0, 0.0)),
)
RATIO = 0.8
F_THRESHOLD_PX = 1.0
H_THRESHOLD_PX = 2.0


def _detector(name: str) -> tuple[cv2.Feature2D, int]:
    if name == 'orb':
        return cv2.ORB_create(nfeatures=2000), cv2.NORM_HAMMING
    if name == 'sift':
        return cv2.SIFT_create(nfeatures=2000), cv2.NORM_L2
    raise ValueError(f'unknown detector {name!r}')


def match(det: cv2.Feature2D, norm: int, target: np.ndarray, current: np.ndarray,
          target_feats: tuple | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Ratio-test matches between two (H, W, 3) RGB images: (pts_target, pts_current), (N, 2)."""
    kt, dt = target_feats if target_feats is not None else det.detectAndCompute(
        cv2.cvtColor(target, cv2.COLOR_RGB2GRAY), None)
    kc, dc = det.detectAndCompute(cv2.cvtColor(current, cv2.COLOR_RGB2GRAY), None)
    if dt is None or dc is None or len(kt) < 2 or len(kc) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    knn = cv2.BFMatcher(norm).knnMatch(dc, dt, k=2)
    good = [m[0] for m in knn if len(m) == 2 and m[0].distance < RATIO * m[1].distance]
    pc = np.array([kc[m.queryIdx].pt for m in good], float).reshape(-1, 2)
    pt = np.array([kt[m.trainIdx].pt for m in good], float).reshape(-1, 2)
    return pt, pc


def inliers(pt: np.ndarray, pc: np.ndarray) -> tuple[int, int]:
    """(F inliers, H inliers) with USAC_MAGSAC; H maps target pixels to current pixels."""
    nf = nh = 0
    if len(pt) >= 8:
        F, mask = cv2.findFundamentalMat(pc, pt, cv2.USAC_MAGSAC, F_THRESHOLD_PX, 0.999,
                                         10000)
        nf = int(mask.sum()) if F is not None and mask is not None else 0
    if len(pt) >= 4:
        H, mask = cv2.findHomography(pt, pc, cv2.USAC_MAGSAC, H_THRESHOLD_PX,
                                     maxIters=10000, confidence=0.999)
        nh = int(mask.sum()) if H is not None and mask is not None else 0
    return nf, nh


def probe(scenes: list[str], seed: int, detectors: list[str],
          save_dir: Path | None = None) -> list[dict]:
    rows = []
    cv2.setRNGSeed(0)  # USAC's sampling: the same numbers on every run
    for scene in scenes:
        t0 = time.perf_counter()
        world = P3DXWorld(scene, seed)
        build_s = time.perf_counter() - t0
        try:
            # render from the robot's own camera, as the servo loop will
            world.reset(Pose2D(0.0, 0.0, 0.0))
            target = world.render()
            feats = {}
            for d in detectors:
                det, norm = _detector(d)
                feats[d] = (det, norm, det.detectAndCompute(
                    cv2.cvtColor(target, cv2.COLOR_RGB2GRAY), None))
            if save_dir is not None:
                cv2.imwrite(str(save_dir / f'{scene}_target.png'), target[:, :, ::-1])
            for label, pose in POSES:
                world.reset(pose)
                t1, c1 = time.perf_counter(), time.thread_time()
                img = world.render()
                render_ms = 1e3 * (time.perf_counter() - t1)
                render_cpu_ms = 1e3 * (time.thread_time() - c1)
                if save_dir is not None:
                    cv2.imwrite(str(save_dir / f'{scene}_{label}.png'), img[:, :, ::-1])
                for d in detectors:
                    det, norm, tf = feats[d]
                    pt, pc = match(det, norm, target, img, tf)
                    nf, nh = inliers(pt, pc)
                    rows.append(dict(scene=scene, pose=label, detector=d, matches=len(pt),
                                     f_inliers=nf, h_inliers=nh, render_ms=render_ms,
                                     render_cpu_ms=render_cpu_ms, build_s=build_s))
        finally:
            world.close()
    return rows


def render_times(scenes: list[str], seed: int, n: int = 10) -> dict[str, dict[str, float]]:
    """Median render time over ``n`` renders from the probe poses and the target, per scene.

    Both wall-clock and this thread's CPU time (ms): TinyRenderer runs on the calling thread,
    so the CPU time is the render's own cost even on a machine shared with other jobs.
    """
    out = {}
    poses = [Pose2D(0.0, 0.0, 0.0)] + [p for _, p in POSES]
    for scene in scenes:
        with P3DXWorld(scene, seed) as world:
            wall, cpu = [], []
            for k in range(n):
                world.reset(poses[k % len(poses)])
                t, c = time.perf_counter(), time.thread_time()
                world.render()
                wall.append(1e3 * (time.perf_counter() - t))
                cpu.append(1e3 * (time.thread_time() - c))
            out[scene] = dict(wall_ms=float(np.median(wall)), cpu_ms=float(np.median(cpu)),
                              cpu_max_ms=float(np.max(cpu)))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--scenes', nargs='+', default=list(SCENES), choices=SCENES)
    ap.add_argument('--detectors', nargs='+', default=['orb', 'sift'], choices=['orb', 'sift'])
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--timing', type=int, default=10, help='renders per scene to time')
    ap.add_argument('--json', type=Path, help='write the rows here')
    ap.add_argument('--save-images', type=Path, help='write the renders (PNG) here')
    args = ap.parse_args(argv)
    if args.save_images is not None:
        args.save_images.mkdir(parents=True, exist_ok=True)
    rows = probe(args.scenes, args.seed, args.detectors, args.save_images)
    print(f'{"scene":8s} {"pose":13s} {"det":4s} {"matches":>7s} {"F inl":>6s} '
          f'{"H inl":>6s} {"render ms":>9s} {"(cpu)":>6s}')
    for r in rows:
        print(f'{r["scene"]:8s} {r["pose"]:13s} {r["detector"]:4s} {r["matches"]:7d} '
              f'{r["f_inliers"]:6d} {r["h_inliers"]:6d} {r["render_ms"]:9.1f} '
              f'{r["render_cpu_ms"]:6.1f}')
    timing = render_times(args.scenes, args.seed, args.timing) if args.timing > 0 else {}
    for scene, t in timing.items():
        print(f'render {scene}: median {t["wall_ms"]:.1f} ms wall, {t["cpu_ms"]:.1f} ms CPU '
              f'(max {t["cpu_max_ms"]:.1f}) per {args.timing} renders')
    if args.json is not None:
        args.json.write_text(json.dumps(dict(rows=rows, render_ms_median=timing), indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
