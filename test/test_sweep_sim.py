"""The rendered sweep (experiments/sweep.py): its starts, its report and its runs' endings."""
import math

import numpy as np
import pytest

from twoview_servo_ros.core.frames import Pose2D
from twoview_servo_ros.experiments import sweep as S


def test_starts_keep_the_scene_in_view():
    """Every start sees the aim point within the 60 deg view, and the draw is seeded."""
    starts = S.sample_starts(200, seed=4)
    assert starts == S.sample_starts(200, seed=4)
    assert starts != S.sample_starts(200, seed=5)
    for s in starts:
        assert S.Z_RANGE_M[0] <= s.z <= S.Z_RANGE_M[1]
        assert abs(s.x) <= S.LATERAL_FRACTION * abs(s.z) + 1e-12
        # bearing of the aim point in the camera: within half the field of view
        aim = math.atan2(s.x, S.AIM_Z_M - s.z)
        assert abs(math.degrees(s.phi - aim)) <= S.HEADING_SPREAD_DEG + 1e-9 < 30.0
    zs = np.array([s.z for s in starts])
    assert zs.min() < -9.0 and zs.max() > -2.5  # the whole depth range is drawn


def run(x, z, phi, e_pos, e_phi, converged, reason='converged'):
    return {'start': {'x': x, 'z': z, 'phi_deg': phi}, 'converged': converged,
            'final_error': {'position_m': e_pos, 'x_m': e_pos, 'z_m': 0.0, 'phi_deg': e_phi},
            'end_reason': reason}


def test_report_precision_and_recall():
    runs = [run(0, -3, 0, 0.01, 0.1, True),             # claims it, is there
            run(0, -4, 0, 0.11, 1.2, True),             # claims it, is not (false verdict)
            run(0, -5, 0, 0.02, 0.3, False, 'timed_out'),  # there, does not say so
            run(0, -6, 0, 0.60, 40.0, False, 'target_lost')]
    rep = S.report(runs, scene='mixed')
    assert rep['n'] == 4 and rep['success_rate'] == 0.5
    assert rep['verdict_precision'] == 0.5 and rep['verdict_recall'] == 0.5
    assert rep['end_reasons'] == {'converged': 2, 'timed_out': 1, 'target_lost': 1}
    assert rep['position_m']['max'] == 0.60 and rep['scene'] == 'mixed'


@pytest.mark.slow
def test_success_map_is_drawn(tmp_path):
    runs = [run(0.5, -3, 5, 0.01, 0.1, True), run(-1, -8, -5, 0.3, 4.0, False, 'no_model')]
    path = tmp_path / 'map.png'
    S.plot_success_map(runs, str(path), 'test')
    assert path.stat().st_size > 10_000 and path.read_bytes()[:4] == b'\x89PNG'


@pytest.mark.sim
def test_a_start_facing_away_ends_with_no_model():
    """Heading 180 deg: the scene is behind the camera, the servo gives up by itself (the
    controller's give_up_s) and the run names why, in seconds of servo time."""
    s = S.run_rendered(S.RenderedRun(start=Pose2D(0.0, -4.0, math.pi), give_up_s=1.0))
    assert s['end_reason'] == 'no_model', s.get('error')
    assert s['converged'] is False and s['duration_s'] <= 1.2
    assert s['final_error']['phi_deg'] == pytest.approx(180.0, abs=0.5)


@pytest.mark.sim  # rendered; the table of conftest marks it by its name too
def test_a_start_facing_away_runs_front_params_front_end_before_the_params_servo(
        monkeypatch, tmp_path):
    """``front_params`` (the bench's ``--params`` beside its ``--loop-params``): the matcher
    and estimator of that file, the controller, policy and limits of ``params``, as
    ``bench.fronts.Front.build`` combines them; without it, everything is ``params``'."""
    servo = tmp_path / 'servo.yaml'
    servo.write_text('/**:\n  ros__parameters:\n    controller:\n      k_c: 0.31\n'
                     '    matcher:\n      n_features: 700\n')
    front = tmp_path / 'front.yaml'
    front.write_text('/**:\n  ros__parameters:\n    controller:\n      k_c: 0.77\n'
                     '    matcher:\n      n_features: 900\n')
    seen = []

    class Recording(S.Pipeline):
        def __init__(self, configs, camera, limits, **kw):
            seen.append((configs, limits))
            super().__init__(configs, camera, limits, **kw)

    monkeypatch.setattr(S, 'Pipeline', Recording)
    away = Pose2D(0.0, -4.0, math.pi)  # no model at once: the run ends after give_up_s
    for fp in (str(front), None):
        s = S.run_rendered(S.RenderedRun(start=away, give_up_s=0.3, params=str(servo),
                                         front_params=fp))
        assert s['end_reason'] == 'no_model', s.get('error')
    (mixed, limits), (alone, _) = seen
    assert mixed['matcher'].n_features == 900 and mixed['controller'].k_c == 0.31
    assert alone['matcher'].n_features == 700 and alone['controller'].k_c == 0.31
    assert mixed['estimator'] == alone['estimator'] and limits == seen[1][1]


def test_the_image_profile_reaches_the_runs():
    """jobs_for gives every run the profile; an unknown one fails before any run."""
    jobs = S.jobs_for(3, 0, 'photo', None, None, image_profile='harsh')
    assert [j.image_profile for j in jobs] == ['harsh'] * 3
    assert all(j.scene == 'photo' for j in jobs)
    assert S.RenderedRun(start=Pose2D(0.0, -3.0, 0.0)).profile == 'clean'  # the ideal rig's
    assert S.RenderedRun(start=Pose2D(0.0, -3.0, 0.0), rig='typical').profile == 'realistic'
    with pytest.raises(ValueError, match='image profile'):
        S.RenderedRun(start=Pose2D(0.0, -3.0, 0.0), image_profile='foggy')


@pytest.mark.sim
def test_run_rendered_feeds_the_pipeline_profiled_frames(monkeypatch):
    """The target and every homing frame reach the pipeline through the run's profile, its
    noise drawn per (scene seed, run index, frame): the target capture is frame 0 with the
    target's lighting, the homing frames 1, 2, ... with the homing lighting."""
    from twoview_servo_ros.sim.image_profiles import apply_profile, frame_rng
    seen = {'target': [], 'step': []}

    class Recording(S.Pipeline):
        def set_target(self, image, rgb=True):
            seen['target'].append(image.copy())
            return super().set_target(image, rgb)

        def step(self, image, stamp, rgb=True):
            seen['step'].append(image.copy())
            return super().step(image, stamp, rgb)

    monkeypatch.setattr(S, 'Pipeline', Recording)
    job = S.RenderedRun(start=Pose2D(0.0, -4.0, math.pi), give_up_s=0.5,
                        image_profile='harsh', index=2)
    s = S.run_rendered(job)
    assert s['end_reason'] == 'no_model', s.get('error')
    assert s['image_profile'] == 'harsh'
    world = S._world('mixed', 0)
    world.reset(Pose2D(0.0, 0.0, 0.0))
    clean = world.render()
    want = apply_profile(clean, 'harsh', frame_rng(0, 0, run=2), 'target')
    assert len(seen['target']) == 1 and np.array_equal(seen['target'][0], want)
    assert not np.array_equal(want, clean)
    other_run = apply_profile(clean, 'harsh', frame_rng(0, 0, run=3), 'target')
    assert not np.array_equal(want, other_run)  # the runs of a sweep see other noise
    world.reset(job.start)
    first = apply_profile(world.render(), 'harsh', frame_rng(0, 1, run=2), 'homing')
    assert len(seen['step']) >= 2 and np.array_equal(seen['step'][0], first)


def test_sweep_cli_passes_the_profile_and_reports_it(monkeypatch, tmp_path, capsys):
    """``sweep --world sim --image-profile realistic`` builds its runs with the profile and
    the JSON report names it; the synthetic world refuses a profile and the photo scene."""
    import json

    from twoview_servo_ros import cli
    got = []

    def fake_sweep(jobs, workers, on_done=None):
        got.extend(jobs)
        return []

    monkeypatch.setattr(S, 'run_sweep', fake_sweep)
    out = tmp_path / 'sweep.json'
    assert cli.main(['sweep', '--world', 'sim', '--n', '2', '--scene', 'photo',
                     '--image-profile', 'realistic', '--json', str(out), '-q']) == 0
    assert [j.image_profile for j in got] == ['realistic', 'realistic']
    assert [j.scene for j in got] == ['photo', 'photo']
    rep = json.loads(out.read_text())['report']
    assert rep['image_profile'] == 'realistic' and rep['scene'] == 'photo'
    got.clear()
    assert cli.main(['sweep', '--world', 'sim', '--n', '1', '-q']) == 0
    assert got[0].profile == 'clean'
    capsys.readouterr()
    assert cli.main(['sweep', '--n', '1', '--image-profile', 'harsh', '-q']) == 2
    assert '--world sim' in capsys.readouterr().err
    assert cli.main(['sweep', '--n', '1', '--scene', 'photo', '-q']) == 2
    assert '--world sim' in capsys.readouterr().err


@pytest.mark.sim
def test_the_front_end_reaches_the_runs_and_their_pipelines(monkeypatch, tmp_path, capsys):
    """``sweep --world sim --front strong`` runs bench's strong baseline before the same
    servo, from the same starts as ours; the synthetic world refuses a front end."""
    import json

    from twoview_servo_ros import cli
    from twoview_servo_ros.experiments.bench.fronts import OpenCVEstimator, StrongMatcher
    got = []
    monkeypatch.setattr(S, 'run_sweep', lambda jobs, workers, on_done=None: got.extend(jobs))
    out = tmp_path / 'sweep.json'
    assert cli.main(['sweep', '--world', 'sim', '--n', '2', '--front', 'strong',
                     '--json', str(out), '-q']) == 0
    assert [j.front for j in got] == ['strong', 'strong']
    assert [j.start for j in got] == [j.start for j in S.jobs_for(2, 0, 'mixed', None, None)]
    assert json.loads(out.read_text())['report']['front'] == 'strong'
    capsys.readouterr()
    assert cli.main(['sweep', '--n', '1', '--front', 'strong', '-q']) == 2
    assert '--world sim' in capsys.readouterr().err
    with pytest.raises(ValueError, match='front end'):
        S.RenderedRun(start=Pose2D(0.0, -3.0, 0.0), front='orb_tutorial')
    built = []

    class Recording(S.Pipeline):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            built.append(self)
    monkeypatch.setattr(S, 'Pipeline', Recording)
    s = S.run_rendered(S.RenderedRun(start=Pose2D(0.0, -3.0, 0.0), front='strong',
                                     duration_s=0.3))
    assert s['front'] == 'strong' and s['end_reason'] != 'error', s.get('error')
    assert isinstance(built[0].matcher, StrongMatcher)
    assert isinstance(built[0].estimator, OpenCVEstimator)
    assert s['frames'] >= 3 and s['min_matches'] > 20


def test_a_run_checks_its_camera_rate_and_latency():
    """0.5-30 Hz; the latency is a core.latency.LatencyModel (picklable, for the workers)."""
    import pickle

    from twoview_servo_ros.core.latency import LatencyModel
    job = S.RenderedRun(start=Pose2D(0.0, -3.0, 0.0))  # the ideal rig's: 10 Hz, lockstep
    assert job.hz == 10.0 and job.delays == LatencyModel() and job.delays.is_zero
    typical = S.RenderedRun(start=Pose2D(0.0, -3.0, 0.0), rig='typical')
    assert typical.hz == 15.0 and typical.delays == LatencyModel(0.10, 0.15, 0.03)
    with pytest.raises(ValueError, match="unknown rig 'typcal'"):
        S.RenderedRun(start=Pose2D(0.0, -3.0, 0.0), rig='typcal')
    for bad in (0.4, 31.0, float('nan'), '10'):
        with pytest.raises(ValueError, match='camera_hz'):
            S.RenderedRun(start=Pose2D(0.0, -3.0, 0.0), camera_hz=bad)
    with pytest.raises(ValueError, match='latency'):
        S.RenderedRun(start=Pose2D(0.0, -3.0, 0.0), latency=(0.1, 0.2, 0.03))
    job = S.RenderedRun(start=Pose2D(0.0, -3.0, 0.0), camera_hz=15,
                        latency=LatencyModel(0.1, 0.15, 0.03))
    assert pickle.loads(pickle.dumps(job)) == job and job.camera_hz == 15.0


# the keys a row had before the loop knew latency (t_act and dropped came with it)
LOCKSTEP_KEYS = ('t', 'x', 'z', 'phi', 'v', 'w', 'delta', 'phase', 'converged', 'n_matches',
                 'f_inliers', 'h_inliers', 'parallax_px', 'h_residual_px', 'e_cx', 'e_tx',
                 'e_cx_d', 'e_tx_d', 'h13', 'h33', 'h13_d', 'h33_d', 'focal_scale')
# sha256 of those rows (json, sorted keys) of the 3 s run below, as the lockstep loop made them
# before the latency model (31 frames). A change of the matcher, the estimator, the servo or
# the world moves it too: then re-pin it from a run of the code before the change.
LOCKSTEP_DIGEST = '7e41b8a2406a7a4c235904b889df88ee0059538db3f78abf0171357f373805c7'
START = Pose2D(-1.2, -5.0, math.radians(4.0))


def _digest(rows):
    import hashlib
    import json
    return hashlib.sha256(json.dumps([{k: r[k] for k in LOCKSTEP_KEYS} for r in rows],
                                     sort_keys=True).encode()).hexdigest()


@pytest.mark.sim
def test_no_latency_at_10_hz_is_the_lockstep_loop():
    """With no latency every frame is processed at its exposure k / 10 and its command acts
    then: the rows are bit for bit those of the lockstep loop."""
    s = S.run_rendered(S.RenderedRun(START, 'mixed', duration_s=3.0, keep_rows=True))
    assert s['end_reason'] == 'timed_out', s.get('error')
    rows = s['rows']
    assert len(rows) == 31 and s['frames_dropped'] == 0 and 'final_error_at_frame' not in s
    assert all(r['t_act'] == r['t'] == k * 0.1 and r['dropped'] == 0
               for k, r in enumerate(rows))
    assert _digest(rows) == LOCKSTEP_DIGEST


@pytest.mark.sim
def test_a_rendered_run_with_latency_drops_frames_and_repeats_itself():
    """10 Hz, camera 0.1 s, detection 0.2 s, tracking 0.03 s: frames that arrive during a
    detection are dropped, every command acts at least the camera's latency after its
    stamp, and the run is a function of its job (the same rows twice)."""
    from twoview_servo_ros.core.latency import LatencyModel
    job = S.RenderedRun(START, 'mixed', duration_s=4.0, keep_rows=True,
                        latency=LatencyModel(camera_s=0.1, detect_s=0.2, track_s=0.03))
    a = S.run_rendered(job)
    b = S.run_rendered(job)
    assert a['end_reason'] == 'timed_out', a.get('error')
    a.pop('wall_s'), b.pop('wall_s')
    assert a == b
    rows = a['rows']
    assert a['frames'] == len(rows) and a['frames_dropped'] == sum(r['dropped'] for r in rows)
    assert a['frames_dropped'] > 0 and a['frames'] + a['frames_dropped'] >= 40
    ks = [round(r['t'] / 0.1) for r in rows]
    assert all(r['t'] == k * 0.1 for k, r in zip(ks, rows))  # stamps: the exposure times
    assert all(k1 - k0 == 1 + r1['dropped'] for k0, k1, r1 in zip(ks, ks[1:], rows[1:]))
    lag = [r['t_act'] - r['t'] for r in rows]
    assert min(lag) >= 0.1 + 0.03 - 1e-9 and max(lag) >= 0.3 - 1e-9
    assert 'final_error_at_frame' in a and a['latency_s']['detect_s'] == 0.2


@pytest.mark.sim
def test_a_run_with_latency_leaves_nothing_to_the_next_in_its_process():
    """Act times between the physics substeps and a 7 Hz camera (a period of 34.3 substeps)
    must not shift the grid of the next run in the same world: it steps whole substeps on
    its own clock."""
    from twoview_servo_ros.core.latency import LatencyModel
    odd, second = S.jobs_for(2, 4, 'mixed', None, None, duration_s=1.5, camera_hz=7.0,
                             latency=LatencyModel(0.013, 0.117, 0.011))
    assert odd.camera_hz == 7.0 and odd.latency.detect_s == 0.117
    assert_the_run_is_its_jobs_alone(odd, second)


def assert_the_run_is_its_jobs_alone(first, second) -> None:
    """``second`` in a fresh world and after ``first`` in the same world: the same run."""
    import json

    def without_wall(s):
        return json.dumps({k: v for k, v in s.items() if k != 'wall_s'}, sort_keys=True)

    S._WORLDS.clear()
    fresh = S.run_rendered(second)
    S._WORLDS.clear()
    S.run_rendered(first)
    after = S.run_rendered(second)
    assert fresh['end_reason'] != 'error', fresh.get('error')
    assert without_wall(after) == without_wall(fresh)
