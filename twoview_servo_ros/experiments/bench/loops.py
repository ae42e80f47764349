"""Closed loops of the bench (``final_error_m``) and the simulator's own figures (render fps,
real-time factor). The rendered loop is the sweep's (``experiments.sweep.run_rendered``): one
loop, one stop rule, for both."""
from __future__ import annotations

import time
from typing import Any, Mapping, Sequence

import numpy as np

from ...core.estimation import EstimatorConfig
from ...core.frames import Pose2D
from ...core.p3dx import VelocityLimits
from .common import CAMERA_HZ, START


def sim_loop(front: str, scene: str, seed: int, params_file: str, loop_file: str,
             duration_s: float) -> dict[str, Any]:
    """The closed loop in the PyBullet world from ``START``: the rendered sweep's run
    (``experiments.sweep.run_rendered``, in lockstep on the ideal rig at 10 Hz, its stop
    rule: the frame whose state ends the run, or the first at servo time >= ``duration_s``,
    with the world left at that frame), the front end ``front`` (``fronts.FRONT_NAMES``) of
    ``params_file`` before the servo of ``loop_file``. One loop for the sweep and the bench,
    so that their figures are of the same loop. A run that raised is an error here too."""
    # at call time: the sweep imports bench.fronts, whose package imports this module
    from ..sweep import RenderedRun, run_rendered
    s = run_rendered(RenderedRun(START, scene, seed, params=loop_file, duration_s=duration_s,
                                 front=front, front_params=params_file))
    if s['end_reason'] == 'error':
        raise RuntimeError(f"the {front} closed loop failed: {s.get('error', '')}")
    e = s['final_error']
    return {'final_error_m': e['position_m'], 'x_m': e['x_m'], 'z_m': e['z_m'],
            'phi_deg': e['phi_deg'], 'converged': s['converged'],
            'end_reason': s['end_reason'], 'sim_s': s['duration_s'], 'wall_s': s['wall_s']}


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
