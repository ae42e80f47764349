"""``twoview-servo bench --load``: large frames at a high rate into the node processes for a
minute; memory growth, latency, drops and survival, with PASS / MISS against targets."""
from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from ...processes import graph
from ...core.camera import PinholeCamera
from ...core.frames import Pose2D
from ...core.params import default_params_path
from .common import Log, NODE_MODULES, finite_or_none, approach_poses
from .ros import RosRig, parse_cpus, ros_rate, ros_env, rss_mb, start_nodes

# The load benchmark's targets (``--load``)
LOAD_TARGETS = {
    'rss_growth_pct': 10.0,          # per node, from after the warm-up to the end
    'latency_p99_ms': 1000.0,        # image stamp -> cmd_vel, bounded
}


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
    from ...sim.world import CameraSpec, P3DXWorld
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
    cpus = parse_cpus(args.ros_cpus, max(allowed), allowed)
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
        rr = ros_rate(rig.ex, rig.rec, rig.publish, rate, duration, tick)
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
        Path(args.json).write_text(json.dumps(finite_or_none(result), indent=1))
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
