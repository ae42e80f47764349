"""Synthetic closed loop of the paper's section 7.1: 3D points, a 640x480 virtual camera,
unicycle kinematics (eq. 2), F and H ESTIMATED from noisy correspondences, the controller.

The controller sees only the projected points, the assumed intrinsics and its gains; the true
pose is used for projection and for evaluation.

``camera_offset = (l, s)``: the optical centre ``l`` m ahead of the axle and ``s`` m to its
left (``base_link``), the camera level and looking along the heading. The simulated state is
the BASE (eq. 2), the images are the camera's at ``base + l h(phi) + s left(phi)``, and the
target image is the camera's at the goal base pose ``(0, 0, 0)``, so the run's pose and final
error are the base's and its goal is the origin whatever the mount.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .camera import PinholeCamera
from .controllers import ControllerConfig
from .estimation import EstimatorConfig
from .frames import Pose2D, unicycle_step
from .metrics import RunResult, summarise
from .p3dx import VelocityLimits, saturate
from .pipeline import Pipeline
from .switching import PolicyConfig

SCENES = ('general', 'planar', 'mixed')
PLANE_Z = 8.0  # the dominant plane of the synthetic scenes: z = 8 m, facing the target


def make_scene(kind: str, seed: int = 0, n_points: int = 150, n_plane: int = 150
               ) -> np.ndarray:
    """Points (N, 3) of the paper frame (y down): 'general', 'planar' or 'mixed'.

    The cloud fills a volume in front of the target that all the paper's starts see; the
    plane is ``z = PLANE_Z`` (``n = (0, 0, -1)``, ``d_pi = PLANE_Z``, so ``d_pi / n_z < 0``).
    """
    if kind not in SCENES:
        raise ValueError(f'scene {kind!r} not in {SCENES}')
    rng = np.random.default_rng(seed)
    parts = []
    if kind in ('general', 'mixed'):
        n = n_points if kind == 'mixed' else n_points + n_plane
        parts.append(np.column_stack([rng.uniform(-7, 7, n), rng.uniform(-2.5, 1.5, n),
                                      rng.uniform(1.0, 14.0, n)]))
    if kind in ('planar', 'mixed'):
        n = n_plane if kind == 'mixed' else n_points + n_plane
        parts.append(np.column_stack([rng.uniform(-9, 9, n), rng.uniform(-3, 1.5, n),
                                      np.full(n, PLANE_Z)]))
    return np.concatenate(parts)


@dataclass
class SynthConfig:
    start: Pose2D = Pose2D(-2.0, -10.0, math.radians(-20.0))
    scene: str = 'mixed'
    noise_px: float = 0.0
    seed: int = 0
    duration: float = 120.0
    dt: float = 0.1
    focal_scale: float = 1.0          # TRUE camera focal length / assumed
    principal_offset_px: float = 0.0  # TRUE principal point x shift, px
    camera: PinholeCamera = field(default_factory=lambda: PinholeCamera.from_fov(60.0))
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    limits: VelocityLimits = field(default_factory=VelocityLimits)
    stop_on_converged: bool = True
    camera_offset: tuple[float, float] = (0.0, 0.0)  # TRUE (forward_m, left_m) on the base
    servo_offset: Optional[tuple[float, float]] = None  # what the servo is told; None: TRUE
    # a robot's clock: each frame's command acts latency_s after the frame (a whole number of
    # dt); told_latency: the servo is told when (step's now), as the nodes tell it
    latency_s: float = 0.0
    told_latency: bool = True


def camera_pose(base: Pose2D, offset: tuple[float, float]) -> Pose2D:
    """The camera's pose in the world frame for the base at ``base``: ``base + l h(phi) +
    s left(phi)`` with ``h = (-sin phi, cos phi)``, ``left = (-cos phi, -sin phi)``, the same
    heading. The zero offset returns ``base`` itself."""
    l, s = float(offset[0]), float(offset[1])
    if l == 0.0 and s == 0.0:
        return base
    x, z, phi = base
    c, n = math.cos(phi), math.sin(phi)
    return Pose2D(x - l * n - s * c, z + l * c - s * n, phi)


def run_synthetic(cfg: SynthConfig, points: Optional[np.ndarray] = None) -> RunResult:
    """Run the closed loop; returns the time series and the ground-truth evaluation."""
    rng = np.random.default_rng(cfg.seed + 1000)
    pts = make_scene(cfg.scene, cfg.seed) if points is None else points
    assumed = cfg.camera
    true_cam = assumed.perturbed(cfg.focal_scale, cfg.principal_offset_px)
    off = (float(cfg.camera_offset[0]), float(cfg.camera_offset[1]))
    # target image: taken once by the camera with the base at the goal, with its own noise
    tgt_px, tgt_vis = true_cam.project(pts, camera_pose(Pose2D(0.0, 0.0, 0.0), off),
                                       noise_px=cfg.noise_px, rng=rng)
    # the pipeline the nodes run, from the estimator on (the points are the matches); its
    # servo saturates the command once, on the frame clock, and ends the run by name
    pipe = Pipeline({'estimator': cfg.estimator, 'controller': cfg.controller,
                     'policy': cfg.policy}, assumed, cfg.limits)
    pipe.servo.set_offset(off if cfg.servo_offset is None else cfg.servo_offset)
    pipe.start()
    pose = cfg.start
    v = w = 0.0
    rows = []
    n_steps = int(round(cfg.duration / cfg.dt))
    lag = int(round(cfg.latency_s / cfg.dt))
    if cfg.latency_s < 0 or abs(lag * cfg.dt - cfg.latency_s) > 1e-9:
        raise ValueError(f'latency_s ({cfg.latency_s}) must be a non-negative whole number of '
                         f'dt ({cfg.dt})')
    sent: list[tuple[float, float]] = []  # the commands, frame by frame
    for k in range(n_steps + 1):
        t = k * cfg.dt
        cur_px, cur_vis = true_cam.project(pts, camera_pose(pose, off), noise_px=cfg.noise_px,
                                           rng=rng)
        both = tgt_vis & cur_vis
        now = t + cfg.latency_s if lag and cfg.told_latency else None
        r = pipe.step_points(cur_px[both], tgt_px[both], t, now=now)
        g, out = r.geometry, r.output
        sent.append((r.v, r.w))
        # the command in force over the next dt: this frame's, or with a latency the one of
        # the frame ``lag`` periods ago (zero before the first)
        v_cmd, w_cmd = sent[k - lag] if k >= lag else (0.0, 0.0)
        # the robot follows the command within its own acceleration limits, as the simulated
        # P3-DX does (sim/world.py): a command the controller drops to zero (no model,
        # converged) is a ramp for the wheels, not a step
        v, w = saturate(v_cmd, w_cmd, v, w, cfg.dt, cfg.limits)
        rows.append({'t': t, 'x': pose.x, 'z': pose.z, 'phi': pose.phi, 'v': v, 'w': w,
                     'v_cmd': r.v, 'w_cmd': r.w, 'delta': r.state['delta'],
                     'phase': out.phase if out is not None else r.state['phase'],
                     'n_matches': g.n_matches, 'f_inliers': g.f_inliers,
                     'h_inliers': g.h_inliers,
                     **(out.measured if out is not None else {}),
                     **(out.desired if out is not None else {})})
        reason = pipe.servo.end_reason
        if reason and (reason != 'converged' or cfg.stop_on_converged):
            break
        pose = unicycle_step(pose, v, w, cfg.dt)
    if lag and rows:
        # the commands still in flight act, then the robot stands: the run is judged there
        k = len(sent) - 1
        for j in range(k - lag, k + 1):
            v, w = saturate(*(sent[j] if j >= 0 else (0.0, 0.0)), v, w, cfg.dt, cfg.limits)
            pose = unicycle_step(pose, v, w, cfg.dt)
        rows.append({**rows[-1], 't': rows[-1]['t'] + (lag + 1) * cfg.dt, 'x': pose.x,
                     'z': pose.z, 'phi': pose.phi, 'v': v, 'w': w})
    ctrl = pipe.servo.ctrl
    reason = pipe.servo.end_reason or 'timed_out'
    return summarise(rows, cfg.start, ctrl.converged, ctrl.switch_times,
                     {'end_reason': reason})
