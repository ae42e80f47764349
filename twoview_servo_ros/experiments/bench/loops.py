"""Closed loops of the bench (``final_error_m``) and the simulator's own figures (render fps,
real-time factor)."""
from __future__ import annotations

import math
import time
from typing import Any, Mapping, Sequence

import numpy as np

from ...core.estimation import EstimatorConfig
from ...core.frames import Pose2D
from ...core.p3dx import VelocityLimits
from .common import CAMERA_HZ, START
from .fronts import Front


def sim_loop(world: Any, front: Front, configs: Mapping[str, Any], limits: VelocityLimits,
             duration_s: float) -> dict[str, Any]:
    """The closed loop in the PyBullet world: render -> the front end's pipeline (the servo of
    ``configs`` and ``limits``) -> wheels, from ``START``."""
    world.reset(START)
    pipe = front.build(servo_configs=configs, limits=limits)
    n = int(round(duration_s * CAMERA_HZ))
    t_wall = time.perf_counter()
    k = 0
    for k in range(n + 1):
        msg = front.codec.image_msg(world.render())
        r = pipe.step(front.codec.image_array(msg), k / CAMERA_HZ)
        if pipe.servo.end_reason:  # converged, or the target lost
            break
        world.set_command(r.v, r.w)
        world.step(1.0 / CAMERA_HZ)
    pose = world.pose()
    return {'final_error_m': math.hypot(pose.x, pose.z), 'x_m': abs(pose.x),
            'z_m': abs(pose.z), 'phi_deg': abs(math.degrees(pose.phi)),
            'converged': bool(pipe.servo.ctrl.converged),
            'end_reason': pipe.servo.end_reason or 'timed_out', 'sim_s': k / CAMERA_HZ,
            'wall_s': time.perf_counter() - t_wall}


def synth_loop(configs: Mapping[str, Any], limits: VelocityLimits, est_cfg: EstimatorConfig,
               noise_px: float, duration_s: float, scene: str) -> dict[str, Any]:
    """The synthetic point loop (``core.synthetic``) from ``START`` with ``est_cfg``."""
    from ...core.synthetic import SynthConfig, run_synthetic
    cfg = SynthConfig(start=START, scene=scene, noise_px=noise_px, seed=0,
                      duration=duration_s, controller=configs['controller'],
                      policy=configs['policy'], estimator=est_cfg, limits=limits)
    t0 = time.perf_counter()
    s = run_synthetic(cfg).summary
    e = s['final_error']
    return {'final_error_m': e['position_m'], 'x_m': e['x_m'], 'z_m': e['z_m'],
            'phi_deg': e['phi_deg'], 'converged': s['converged'],
            'end_reason': s['end_reason'], 'sim_s': s['duration_s'], 'noise_px': noise_px,
            'wall_s': time.perf_counter() - t0}


def sim_figures(scene: str, seed: int, poses: Sequence[Pose2D], n: int,
                world640: Any) -> dict[str, Any]:
    from ...sim.world import CameraSpec, P3DXWorld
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
