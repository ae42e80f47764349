"""``twoview-servo sweep --world sim``: the rendered closed loop from many random starts.

Each run is the lockstep loop of ``twoview-servo sim`` without the DDS hops: the PyBullet
world renders a frame at servo time t, :class:`~twoview_servo_ros.core.pipeline.Pipeline` (the
matcher, estimator and servo loop the nodes run, matches passed as the wire's float32) answers
it, the world drives 1 / camera rate seconds with that command, and so on. The target image is
rendered at the target pose first (teach by showing). The controller sees only the images,
the intrinsics and the params file; the world's ground truth is read after each frame for
evaluation only.

Starts (``sample_starts``), paper frame, uniform and seeded: ``z`` in [-10, -1.5] m, lateral
``x`` within +-0.3 |z| (the target camera's view cone is +-0.58 |z| at 60 deg), heading aimed
at the scene's centre (a point ``AIM_Z_M`` ahead of the target on its axis) plus a uniform
error in +-``HEADING_SPREAD_DEG``: the target scene is in the 60 deg view at the start.

Camera realism (``image_profile``, ``sim.image_profiles``): every rendered frame, the target's
(phase ``target``, frame 0) and the homing frames (phase ``homing``, frames 1, 2, ...), goes
through the profile, its noise drawn by ``frame_rng(scene_seed, frame, run=index)``: a run is
reproducible, and the runs of a sweep see different noise.

A run ends (``core.outcome``): converged (the controller's own verdict), timed_out (duration,
default 1.5 T2), no_model / target_lost (the servo's own: no valid model for
``controller.give_up_s`` seconds, never had / had one), error (an exception, named in the
run's ``error``).
"""
from __future__ import annotations

import math
import time
import traceback
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

from .. import engines
from ..core.frames import Pose2D
from ..core.metrics import success
from ..core.outcome import check_reason
from ..core.pipeline import Pipeline
from .bench.fronts import FRONT_NAMES, front_stages
from ..sim.image_profiles import apply_profile, frame_rng, get_profile

Z_RANGE_M = (-10.0, -1.5)
LATERAL_FRACTION = 0.3
AIM_Z_M = 8.0
HEADING_SPREAD_DEG = 10.0
CAMERA_HZ = 10.0


def sample_starts(n: int, seed: int) -> list[Pose2D]:
    """``n`` starts with the target scene in view (module docstring), from ``seed``."""
    rng = np.random.default_rng([int(seed), 12])
    out = []
    for _ in range(n):
        z = rng.uniform(*Z_RANGE_M)
        x = rng.uniform(-LATERAL_FRACTION, LATERAL_FRACTION) * abs(z)
        aim = math.atan2(x, AIM_Z_M - z)  # heading that looks at (0, AIM_Z_M): phi left > 0
        phi = aim + math.radians(rng.uniform(-HEADING_SPREAD_DEG, HEADING_SPREAD_DEG))
        out.append(Pose2D(float(x), float(z), float(phi)))
    return out


@dataclass
class RenderedRun:
    """One rendered run's inputs (picklable, for worker processes)."""

    start: Pose2D
    scene: str = 'mixed'
    scene_seed: int = 0
    params: Optional[str] = None              # the params file: an overlay on the defaults
    duration_s: Optional[float] = None        # default 1.5 controller.T2
    give_up_s: Optional[float] = None         # default controller.give_up_s
    keep_rows: bool = False
    index: int = 0
    image_profile: str = 'clean'              # sim.image_profiles: clean, realistic, harsh
    front: str = 'ours'                       # matcher + estimator: bench.fronts.FRONT_NAMES

    def __post_init__(self) -> None:
        get_profile(self.image_profile)  # an unknown profile: ValueError before any run
        if self.front not in FRONT_NAMES:
            raise ValueError(f'front end {self.front!r} not in {FRONT_NAMES}')

    def frame(self, world: Any, frame: int, phase: str) -> np.ndarray:
        """The world's camera image now, through the image profile (module docstring)."""
        return apply_profile(world.render(), self.image_profile,
                             frame_rng(self.scene_seed, frame, run=self.index), phase)


_WORLDS: dict[tuple[str, int], Any] = {}


def _world(scene: str, seed: int) -> Any:
    """One world per scene and seed in this process (building one takes seconds)."""
    from ..sim.world import P3DXWorld
    key = (scene, int(seed))
    if key not in _WORLDS:
        _WORLDS[key] = P3DXWorld(scene=scene, seed=seed)
    return _WORLDS[key]


def run_rendered(job: RenderedRun) -> dict[str, Any]:
    """The closed loop from ``job.start``; the summary (``core.metrics.summarise`` schema)."""
    import dataclasses

    from ..core.metrics import summarise
    from ..core.params import node_configs
    from .sim_run import switch_times
    t_wall = time.perf_counter()
    rows: list[dict] = []
    reason = 'timed_out'
    err = ''
    try:
        configs, limits = node_configs(job.params)  # as the nodes would build them
        if job.give_up_s is not None:
            configs['controller'] = dataclasses.replace(configs['controller'],
                                                        give_up_s=float(job.give_up_s))
        duration = (job.duration_s if job.duration_s is not None
                    else 1.5 * configs['controller'].T2)
        world = _world(job.scene, job.scene_seed)
        world.reset(Pose2D(0.0, 0.0, 0.0))
        camera = world.camera_model()
        make_matcher, make_estimator, _ = front_stages(job.front, configs, camera)
        pipe = Pipeline(configs, camera, limits,
                        matcher=make_matcher() if make_matcher else None,
                        estimator=make_estimator() if make_estimator else None)
        pipe.set_target(job.frame(world, 0, 'target'))
        world.reset(job.start)
        pipe.start()
        dt = 1.0 / CAMERA_HZ
        k = 0
        while True:
            # stamps from this run's start: the world's clock runs on across the runs of a
            # process, and an offset would round them differently (a run must be a function
            # of its job alone, whichever worker ran what before)
            t = k * dt
            res = pipe.step(job.frame(world, k + 1, 'homing'), t)
            pose = world.pose()  # ground truth of this frame: evaluation only
            s, g = res.state, res.geometry
            rows.append({'t': s['t_servo'], 'x': pose.x, 'z': pose.z, 'phi': pose.phi,
                         'v': res.v, 'w': res.w, 'delta': s['delta'],
                         'phase': s['phase'], 'converged': s['converged'],
                         'n_matches': g.n_matches, 'f_inliers': g.f_inliers,
                         'h_inliers': g.h_inliers, 'parallax_px': g.parallax_px,
                         'h_residual_px': g.h_residual_px,
                         **{key: s.get(key, math.nan) for key in
                            ('e_cx', 'e_tx', 'e_cx_d', 'e_tx_d', 'h13', 'h33', 'h13_d',
                             'h33_d', 'focal_scale')}})
            if s['end_reason']:  # converged, or no valid model for give_up_s (the servo's)
                reason = s['end_reason']
                break
            if s['t_servo'] >= duration:
                break
            world.set_command(res.v, res.w)
            world.step(dt)
            k += 1
    except Exception as exc:  # one broken run must not end the sweep: it is reported
        reason, err = 'error', f'{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=4)}'
    check_reason(reason)
    if not rows:
        rows = [{'t': 0.0, 'x': job.start.x, 'z': job.start.z, 'phi': job.start.phi,
                 'v': 0.0, 'w': 0.0, 'delta': -1}]
    summary = summarise(rows, job.start, reason == 'converged', switch_times(rows),
                        {'scene': job.scene, 'scene_seed': job.scene_seed,
                         'image_profile': job.image_profile, 'front': job.front,
                         'end_reason': reason, 'index': job.index,
                         'frames': len(rows), 'wall_s': time.perf_counter() - t_wall,
                         'min_matches': int(min(r.get('n_matches', 0) for r in rows)),
                         'world': 'sim'}).summary
    if err:
        summary['error'] = err
    if job.keep_rows:
        summary['rows'] = rows
    return summary


def report(runs: list[dict], **info: Any) -> dict[str, Any]:
    """Success rate, error percentiles, the verdict's precision and recall, end reasons."""
    ok = np.array([success(s) for s in runs], bool)
    conv = np.array([s['converged'] for s in runs], bool)
    pos = np.array([s['final_error']['position_m'] for s in runs])
    ph = np.array([s['final_error']['phi_deg'] for s in runs])
    qs = (('p50', 50), ('p90', 90), ('p99', 99), ('max', 100))
    reasons: dict[str, int] = {}
    for s in runs:
        reasons[s.get('end_reason', 'unknown')] = reasons.get(s.get('end_reason', 'unknown'),
                                                              0) + 1
    return {
        'n': len(runs), **info,
        'success_rate': float(ok.mean()) if runs else math.nan,
        'position_m': {q: float(np.percentile(pos, p)) for q, p in qs} if runs else {},
        'phi_deg': {q: float(np.percentile(ph, p)) for q, p in qs} if runs else {},
        'converged_rate': float(conv.mean()) if runs else math.nan,
        # of the runs that claim convergence, the share that is there (5 cm / 1 deg), and of
        # the runs that are there, the share that says so
        'verdict_precision': float(ok[conv].mean()) if conv.any() else math.nan,
        'verdict_recall': float(conv[ok].mean()) if ok.any() else math.nan,
        'end_reasons': reasons,
    }


def plot_success_map(runs: list[dict], path: str, title: str = '') -> None:
    """Starts on the floor plan (paper frame), coloured by final error, heading arrows, the
    end reason as the marker (o converged and there, x failed, marker per reason)."""
    from .plots import _plt
    plt = _plt()
    import matplotlib.colors as mcolors
    fig, ax = plt.subplots(figsize=(9, 8))
    markers = {'converged': 'o', 'timed_out': 's', 'target_lost': 'v', 'no_model': 'X',
               'interrupted': 'P', 'error': 'D'}
    norm = mcolors.LogNorm(vmin=0.005, vmax=1.0)
    cmap = plt.get_cmap('RdYlGn_r')
    for reason, mk in markers.items():
        sel = [s for s in runs if s.get('end_reason') == reason]
        if not sel:
            continue
        xs = [s['start']['x'] for s in sel]
        zs = [s['start']['z'] for s in sel]
        err = [max(s['final_error']['position_m'], 0.005) for s in sel]
        ax.scatter(xs, zs, c=err, cmap=cmap, norm=norm, marker=mk, s=70,
                   edgecolors=['k' if success(s) else 'r' for s in sel], linewidths=1.2,
                   label=f'{reason} ({len(sel)})')
    for s in runs:
        phi = math.radians(s['start']['phi_deg'])
        ax.annotate('', xy=(s['start']['x'] - 0.5 * math.sin(phi),
                            s['start']['z'] + 0.5 * math.cos(phi)),
                    xytext=(s['start']['x'], s['start']['z']),
                    arrowprops=dict(arrowstyle='->', color='0.4', lw=0.8))
    ax.plot([0], [0], 'k*', ms=16, label='target')
    sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(sm, ax=ax, label='final position error (m), log scale')
    ok = sum(success(s) for s in runs)
    ax.set_title(f'{title}\n{ok}/{len(runs)} within 5 cm and 1 deg (black edge: success, '
                 'red: failure)', fontsize=10)
    ax.set_xlabel('x (m, lateral, right of the target)')
    ax.set_ylabel('z (m, along the target axis)')
    ax.set_aspect('equal', adjustable='datalim')
    ax.legend(fontsize=8, loc='lower left')
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _one_thread() -> None:
    """A process renders and matches on one core (no OpenCV thread pool; BLAS is set by the
    engine before its workers start)."""
    import cv2
    cv2.setNumThreads(1)


def run_sweep(jobs: list[RenderedRun], engine: engines.Engine | int, on_done=None
              ) -> list[dict]:
    """Every job on ``engine`` (``engines``: this process, a local pool, a Dask cluster; an
    int: that many local workers), in the order of ``jobs``. ``on_done(i, summary)`` is
    called as each run finishes (progress).
    """
    if isinstance(engine, int):
        engine = engines.Engine('local', engine)
    out: list[Optional[dict]] = [None] * len(jobs)

    def done(i: int, s: dict) -> None:
        out[i] = s
        if on_done:
            on_done(i, s)

    engines.run(run_rendered, jobs, engine, done, setup=_one_thread)
    return [s for s in out if s is not None]


def jobs_for(n: int, seed: int, scene: str, params: Optional[str],
             give_up_s: Optional[float], duration_s: Optional[float] = None,
             image_profile: str = 'clean', front: str = 'ours') -> list[RenderedRun]:
    """The sweep's runs: ``n`` starts from ``seed`` in ``scene`` (scene seed 0), their
    frames through ``image_profile``, the servo behind the front end ``front``."""
    return [RenderedRun(start=s, scene=scene, scene_seed=0, params=params,
                        duration_s=duration_s, give_up_s=give_up_s, index=i,
                        image_profile=image_profile, front=front)
            for i, s in enumerate(sample_starts(n, seed))]
