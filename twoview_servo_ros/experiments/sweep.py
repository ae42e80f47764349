"""``twoview-servo sweep --world sim``: the rendered closed loop from many random starts.

Each run is the loop of ``twoview-servo sim`` without the DDS hops: the PyBullet world
renders a frame at its exposure time, :class:`~twoview_servo_ros.core.pipeline.Pipeline` (the
matcher, estimator and servo loop the nodes run, matches passed as the wire's float32) answers
it, and the command drives the world from its act time on. The target image is rendered at
the target pose first (teach by showing). The controller sees only the images, the
intrinsics and the params file; the world's ground truth is read at each processed frame's
exposure for evaluation only.

Time (``core.latency``): the camera exposes frame k at k / ``camera_hz`` (0.5-30 Hz, default
10), its stamp; the job's ``LatencyModel`` says which frames the pipeline processes (those
that arrive while it is busy are dropped, keep-last-1) and when each command acts (exposure
+ camera latency + the compute of a detection or a tracked frame). The world drives from
frame to frame, its command changed at each act time on the way (a command that acts at an
exposure exactly takes effect before that frame is rendered). With no latency this is the
lockstep loop: every frame processed, each command acting at its frame's stamp for one
period. The world moves in whole physics substeps (1/240 s) on the run's own clock
(``_Substeps``): a frame is rendered, and a command applied, at the first substep boundary
at or after its time (exactly at it for 10 Hz and every rate that divides 240 Hz), so runs
in one process do not shift each other's grid. Rows carry ``t_act`` (the act time) and
``dropped`` (frames dropped just before that one); the summary ``frames_dropped``. With a
latency or a lagging base, ``final_error`` is where a real robot would stand: the run's end
sends zero, every command sent acts, and the base comes to rest; ``final_error_at_frame``
keeps the pose at the last processed frame's exposure. In lockstep with an ideal base the
two are the same pose, and ``final_error`` is the last frame's, as it always was.

Rigs (``sim.rigs``): ``rig`` sets the world's camera (mount, lens, size, field of view) and
base (lag, slip, seeded by the run's index), the clock (rate, latency) and the image
profile; the nodes believe the rig (its params overlay under the params file) unless
``belief_error`` makes them wrong on purpose. Other front ends than ``ours`` do not
rectify the points (a comparison on the ideal camera).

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

import functools
import math
import time
import traceback
from collections import deque
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

from ..processes import engines
from ..core.frames import Pose2D
from ..core.latency import FrameClock, LatencyModel
from ..core.metrics import success, switch_times
from ..core.outcome import check_reason
from ..core.pipeline import Pipeline
from .bench.fronts import FRONT_NAMES, front_stages
from ..sim.image_profiles import apply_profile, frame_rng, get_profile
from ..sim.rigs import Rig, load_rig

Z_RANGE_M = (-10.0, -1.5)
LATERAL_FRACTION = 0.3
AIM_Z_M = 8.0
HEADING_SPREAD_DEG = 10.0
CAMERA_HZ = 10.0                          # the default camera rate
CAMERA_HZ_RANGE = (0.5, 30.0)
# the control loop's rate where the camera is slower (ticks between frames, not in lockstep)
CONTROL_HZ = 10.0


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
    """One rendered run's inputs (picklable, for worker processes).

    ``rig`` (``sim.rigs``: a name or a rig file) is the simulated robot's camera, mount,
    clock and base; ``image_profile``, ``camera_hz`` and ``latency`` override the rig's where
    given. The nodes' belief is the rig's (its ``belief()`` overlay under ``params``), off by
    ``belief_error`` (``{'mount.pitch_deg': 1.0, ...}``) where given. ``front_params``: the
    params file of the front end (matcher, estimator, mount) where it is not ``params``, whose
    controller, policy and limits the servo keeps (``bench --params`` beside its
    ``--loop-params``, as ``bench.fronts.Front.build`` combines them).
    """

    start: Pose2D
    scene: str = 'mixed'
    scene_seed: int = 0
    params: Optional[str] = None              # the params file: an overlay on the defaults
    duration_s: Optional[float] = None        # default the rig's, else 1.5 controller.T2
    give_up_s: Optional[float] = None         # default controller.give_up_s
    keep_rows: bool = False
    index: int = 0
    image_profile: Optional[str] = None       # sim.image_profiles; None: the rig's
    front: str = 'ours'                       # matcher + estimator: bench.fronts.FRONT_NAMES
    camera_hz: Optional[float] = None         # exposures per second; None: the rig's
    latency: Optional[LatencyModel] = None    # None: the rig's (ideal: lockstep)
    rig: str = 'ideal'
    belief_error: Optional[dict] = None       # added to the believed mount / timing
    front_params: Optional[str] = None        # None: the front end of ``params`` too

    def __post_init__(self) -> None:
        rig = load_rig(self.rig)  # an unknown rig or a bad file: ValueError before any run
        rig.belief(self.belief_error)
        get_profile(self.profile)  # an unknown profile: ValueError before any run
        if self.front not in FRONT_NAMES:
            raise ValueError(f'front end {self.front!r} not in {FRONT_NAMES}')
        lo, hi = CAMERA_HZ_RANGE
        hz = self.camera_hz
        if hz is not None and not (isinstance(hz, (int, float)) and lo <= hz <= hi):
            raise ValueError(f'camera_hz must be in [{lo}, {hi}] Hz, got {hz!r}')
        if hz is not None:
            self.camera_hz = float(hz)
        if self.latency is not None and not isinstance(self.latency, LatencyModel):
            raise ValueError(f'latency must be a core.latency.LatencyModel, got '
                             f'{self.latency!r}')

    @functools.cached_property
    def the_rig(self) -> Rig:
        """The rig, read once per job: ``frame`` asks for its profile at every frame."""
        return load_rig(self.rig)

    @property
    def profile(self) -> str:
        return self.image_profile if self.image_profile is not None else (
            self.the_rig.image_profile)

    @property
    def hz(self) -> float:
        return self.camera_hz if self.camera_hz is not None else self.the_rig.clock.camera_hz

    @property
    def delays(self) -> LatencyModel:
        if self.latency is not None:
            return self.latency
        c = self.the_rig.clock
        return LatencyModel(camera_s=c.latency_s, detect_s=c.detect_s, track_s=c.track_s)

    def frame(self, world: Any, frame: int, phase: str) -> np.ndarray:
        """The world's camera image now, through the image profile (module docstring)."""
        return apply_profile(world.render(), self.profile,
                             frame_rng(self.scene_seed, frame, run=self.index), phase)


_WORLDS: dict[tuple, Any] = {}


def _world(scene: str, seed: int, rig: Optional[Rig] = None) -> Any:
    """One world per scene, seed and rig (camera and base) in this process (building one
    takes seconds)."""
    from ..sim.world import CameraSpec, P3DXWorld
    rig = rig if rig is not None else load_rig('ideal')
    key = (scene, int(seed), rig.camera, rig.mount, rig.base)
    if key not in _WORLDS:
        cam = rig.camera
        spec = CameraSpec.with_rig(rig.mount, cam.lens, width=cam.width, height=cam.height,
                                   hfov_deg=cam.hfov_deg)
        _WORLDS[key] = P3DXWorld(scene=scene, seed=seed, camera=spec,
                                 time_constant_s=rig.base.time_constant_s,
                                 slip_sigma=rig.base.slip_sigma,
                                 slip_hold_s=rig.base.slip_hold_s)
    return _WORLDS[key]


def run_rendered(job: RenderedRun) -> dict[str, Any]:
    """The closed loop from ``job.start``; the summary (``core.metrics.summarise`` schema)."""
    import dataclasses

    from ..core.metrics import summarise
    from ..core.params import node_configs
    t_wall = time.perf_counter()
    rows: list[dict] = []
    reason = 'timed_out'
    err = ''
    dropped = 0
    ticks = 0
    settled: Optional[Pose2D] = None
    told = False
    pipe = None
    try:
        rig = job.the_rig
        # as the nodes would build them: the rig's belief under the params file
        configs, limits = node_configs(job.params, rig.belief(job.belief_error))
        if job.front_params is not None:  # the servo of one file behind the front of another
            front_configs, _ = node_configs(job.front_params, rig.belief(job.belief_error))
            configs = dict(front_configs, controller=configs['controller'],
                           policy=configs['policy'])
        if job.give_up_s is not None:
            configs['controller'] = dataclasses.replace(configs['controller'],
                                                        give_up_s=float(job.give_up_s))
        duration = (job.duration_s if job.duration_s is not None
                    else rig.servo.duration_s if rig.servo.duration_s is not None
                    else 1.5 * configs['controller'].T2)
        world = _world(job.scene, job.scene_seed, rig)
        world.reset(Pose2D(0.0, 0.0, 0.0))
        camera = world.camera_model()  # the camera_info: intrinsics and lens
        make_matcher, make_estimator, _ = front_stages(job.front, configs, camera)
        pipe = Pipeline(configs, camera, limits,
                        matcher=make_matcher() if make_matcher else None,
                        estimator=make_estimator() if make_estimator else None,
                        lens=world.lens())
        pipe.set_target(job.frame(world, 0, 'target'))
        world.reset(job.start, slip_seed=job.index)
        pipe.start()
        # stamps from this run's start: the world's clock runs on across the runs of a
        # process, and an offset would round them differently (a run must be a function of
        # its job alone, whichever worker ran what before)
        clock = FrameClock(job.delays, job.hz)
        steps = _Substeps(world)
        lockstep = job.delays.is_zero
        told = not lockstep
        pending: deque[tuple[float, float, float]] = deque()  # (t_act, v, w), in act order
        k = 0  # the frame to process: the world stands at its exposure, k * period
        while True:
            t = clock.exposure(k)
            while pending and pending[0][0] <= t:  # acting at this exposure, exactly
                _, v, w = pending.popleft()
                world.set_command(v, w)
            image = job.frame(world, k + 1, 'homing')
            if lockstep:
                res = pipe.step(image, t)
            else:  # the servo is told when its command will act
                res = pipe.step(image, t, now=lambda m, k=k: clock.act_time(k, _tracked(m)))
            sched = clock.processed(k, _tracked(res.matches))
            dropped += sched.dropped
            pose = world.pose()  # ground truth at this frame's exposure: evaluation only
            s, g = res.state, res.geometry
            rows.append({'t': s['t_servo'], 'x': pose.x, 'z': pose.z, 'phi': pose.phi,
                         'v': res.v, 'w': res.w, 'delta': s['delta'],
                         'phase': s['phase'], 'converged': s['converged'],
                         'n_matches': g.n_matches, 'f_inliers': g.f_inliers,
                         'h_inliers': g.h_inliers, 'parallax_px': g.parallax_px,
                         'h_residual_px': g.h_residual_px,
                         **{key: s.get(key, math.nan) for key in
                            ('e_cx', 'e_tx', 'e_cx_d', 'e_tx_d', 'h13', 'h33', 'h13_d',
                             'h33_d', 'focal_scale')},
                         't_act': sched.t_act, 'dropped': sched.dropped})
            pending.append((sched.t_act, res.v, res.w))
            if s['end_reason']:  # converged, or no valid model for give_up_s (the servo's)
                reason = s['end_reason']
                break
            if s['t_servo'] >= duration:
                break
            k = clock.next_index()
            if not lockstep and job.hz < CONTROL_HZ:
                # a camera slower than the control loop: commands between its frames from
                # the observer's prediction (ServoLoop.tick), each acting when computed
                tc = sched.t_act + 1.0 / CONTROL_HZ
                while tc < clock.exposure(k) - 1e-9:
                    _drive(steps, pending, tc)
                    cmd = pipe.servo.tick(tc)
                    if cmd is not None:
                        pending.append((tc, *cmd))
                        ticks += 1
                    tc += 1.0 / CONTROL_HZ
            _drive(steps, pending, clock.exposure(k))  # through the act times on the way
        if not lockstep or world.lags:
            # where a real robot would stand: the run's end stops it (a zero command, as the
            # controller node sends on its way out), every command sent acts, and the base
            # comes to rest (five of its time constants)
            pending.append((max(pending[-1][0] if pending else t, t), 0.0, 0.0))
            rest = pending[-1][0] + 5.0 * world.time_constant_s + 0.2
            _drive(steps, pending, rest)
            settled = world.pose()
    except Exception as exc:  # one broken run must not end the sweep: it is reported
        reason, err = 'error', f'{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=4)}'
    check_reason(reason)
    if not rows:
        rows = [{'t': 0.0, 'x': job.start.x, 'z': job.start.z, 'phi': job.start.phi,
                 'v': 0.0, 'w': 0.0, 'delta': -1}]
    rig_name = job.rig
    summary = summarise(rows, job.start, reason == 'converged', switch_times(rows),
                        {'scene': job.scene, 'scene_seed': job.scene_seed,
                         'image_profile': job.profile, 'front': job.front, 'rig': rig_name,
                         'end_reason': reason, 'index': job.index,
                         'frames': len(rows), 'frames_dropped': dropped,
                         'ticks_between_frames': ticks,
                         'camera_hz': job.hz,
                         'latency_s': dataclasses.asdict(job.delays),
                         'belief_error': job.belief_error or {},
                         # whether the servo was told each command's act time (``now``)
                         'servo_told_act_time': told,
                         'wall_s': time.perf_counter() - t_wall,
                         'min_matches': int(min(r.get('n_matches', 0) for r in rows)),
                         # back-offs from beside the goal (the posture law's re-approach)
                         'reapproaches': 0 if pipe is None else int(
                             pipe.servo.ctrl.reapproaches),
                         'world': 'sim'}).summary
    if settled is not None:
        # judged where the robot stands once every command has acted and the base is at
        # rest; the pose at the last processed frame's exposure is kept beside it
        summary['final_error_at_frame'] = summary['final_error']
        summary['final'] = {'x': settled.x, 'z': settled.z,
                            'phi_deg': math.degrees(settled.phi)}
        summary['final_error'] = {
            'position_m': math.hypot(settled.x, settled.z), 'x_m': abs(settled.x),
            'z_m': abs(settled.z), 'phi_deg': abs(math.degrees(settled.phi))}
    if err:
        summary['error'] = err
    if job.keep_rows:
        summary['rows'] = rows
    return summary


def _tracked(m: Any) -> bool:
    """Whether the matcher tracked (``Matches.tracked``) rather than detected in this frame;
    a front end without tracking detects in every frame."""
    return bool(getattr(m, 'tracked', False))


class _Substeps:
    """The world driven on this run's own clock, in whole physics substeps: the world steps on
    a grid of 1 / ``physics_hz`` and its clock runs on across the runs of a process, so a
    step to a time between grid points would leave the next run another phase (and so other
    trajectories). ``to(t)`` advances to the first substep boundary at or after ``t`` s from
    the run's start; a command set there acts from that boundary on (at most one substep,
    1/240 s, after its act time). Every exposure of a 10 Hz camera lies on the grid."""

    def __init__(self, world: Any) -> None:
        self.world = world
        self.hz = float(world.physics_hz)
        self.done = 0  # substeps run in this run

    def to(self, t: float) -> None:
        n = int(math.ceil(t * self.hz - 1e-6)) - self.done
        if n > 0:
            self.world.step(n / self.hz)
            self.done += n


def _drive(steps: _Substeps, pending: deque, t1: float) -> None:
    """Drive the world to ``t1`` (s, the run's clock), applying the pending commands that act
    before ``t1`` at their act times; one that acts at ``t1`` is applied there by the caller,
    before that frame. With every command acting at the frame's own stamp (no latency) this is
    one ``world.step(period)`` after ``set_command``, as the lockstep loop stepped."""
    while pending and pending[0][0] < t1:
        t_act, v, w = pending.popleft()
        steps.to(t_act)
        steps.world.set_command(v, w)
    steps.to(t1)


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
        'reapproached': int(sum(1 for s in runs if s.get('reapproaches', 0))),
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
             image_profile: Optional[str] = None, front: str = 'ours',
             camera_hz: Optional[float] = None, latency: Optional[LatencyModel] = None,
             rig: str = 'ideal', belief_error: Optional[dict] = None) -> list[RenderedRun]:
    """The sweep's runs: ``n`` starts from ``seed`` in ``scene`` (scene seed 0) on ``rig``,
    their frames through ``image_profile`` at ``camera_hz`` with ``latency`` (None: the
    rig's), the servo behind the front end ``front``, believing the rig off by
    ``belief_error``."""
    return [RenderedRun(start=s, scene=scene, scene_seed=0, params=params,
                        duration_s=duration_s, give_up_s=give_up_s, index=i,
                        image_profile=image_profile, front=front, camera_hz=camera_hz,
                        latency=latency, rig=rig, belief_error=belief_error)
            for i, s in enumerate(sample_starts(n, seed))]
