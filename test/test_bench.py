"""``twoview-servo bench --quick``: the JSON has every figure, finite and positive.

Behaviour only, no timing thresholds: the machine running the tests may be slow or loaded.
What a speed figure stood for is checked as behaviour instead (ours detects the target's
features once; the simulator's figures are what its renders and steps took, on a fake
clock). The ROS part runs when rclpy is importable (three node processes on a private
domain). Only the tests of a real bench run (:func:`whole_bench`) are ros, sim and slow.
"""
import json
import math
import os

import numpy as np
import pytest


from twoview_servo_ros import cli  # noqa: E402
from twoview_servo_ros.experiments import bench
from twoview_servo_ros.experiments.bench import accuracy, common, load
from twoview_servo_ros.experiments.bench import ros as bench_ros

DOMAIN_ID = 187
LOAD_DOMAIN_ID = 160  # the short load benchmark (`bench --load`)
STAGES = ('image_conversion', 'detect_describe', 'track', 'match', 'F', 'H', 'controller',
          'message_encoding')


def whole_bench(test):
    """A test of the module's real bench runs: the node processes, the world, many seconds."""
    return pytest.mark.ros(pytest.mark.sim(pytest.mark.slow(test)))


def positive(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


def non_negative(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x) and x >= 0


def run_bench(argv, codes=(0,)) -> int:
    env_before = os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    affinity = os.sched_getaffinity(0)
    try:
        rc = cli.main(argv)
        assert rc in codes
    finally:
        if env_before is None:
            os.environ.pop('ROS_AUTOMATIC_DISCOVERY_RANGE', None)
        else:
            os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = env_before
    assert os.sched_getaffinity(0) == affinity  # the bench unpins itself
    return rc


@pytest.fixture(scope='module')
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp('bench') / 'bench.json'
    run_bench(['bench', '--quick', '--frames', '4', '--json', str(out), '--quiet',
               '--domain-id', str(DOMAIN_ID), '--ros-duration', '1.5', '--rates', '30', '60'])
    return json.loads(out.read_text())


def test_subcommand_is_registered():
    args = cli.build_parser().parse_args(['bench', '--quick', '--frames', '3'])
    assert args.func is bench.run and args.quick and args.frames == 3


@whole_bench
def test_vision_figures(result):
    for key in ('per_frame_ms', 'baseline_per_frame_ms'):
        assert positive(result[key]['median']) and positive(result[key]['p99'])
        assert result[key]['p99'] >= result[key]['median']
    # the speedups are the ratios of the medians (whether ours is faster is a measurement,
    # not a test: see test_only_the_tutorial_detects_the_target_every_frame)
    assert result['speedup_vs_baseline'] == pytest.approx(
        result['baseline_per_frame_ms']['median'] / result['per_frame_ms']['median'], rel=1e-3)
    sb = result['strong_baseline']
    assert positive(sb['per_frame_ms']['median']) and sb['per_frame_ms']['p99'] >= \
        sb['per_frame_ms']['median']
    assert sb['speedup'] == pytest.approx(sb['per_frame_ms']['median']
                                          / result['per_frame_ms']['median'])
    for s in STAGES:
        assert non_negative(result['stages_ms'][s]), s
        assert non_negative(result['baseline_stages_ms'][s]), s
    # matching (a detection or the tracking of the last frame's matches) and the robust fits
    # run on every frame: they take time
    for s in ('match', 'F', 'H', 'controller'):
        assert positive(result['stages_ms'][s]), s
    assert positive(result['stages_ms']['detect_describe'] + result['stages_ms']['track'])
    assert positive(result['baseline_stages_ms']['detect_describe'])
    # that the stages are parts of the frame time: test_the_stages_split_the_outer_stages


def test_the_stages_split_the_outer_stages():
    """The bench's stages are the pipeline's nested stage times made exclusive: they add up
    to the outer stages (decode, match, estimate, control, wire), each part once."""
    from twoview_servo_ros.experiments.bench import fronts
    timer = fronts.Timer()
    told = {'decode': 1.0, 'image_conversion': 0.5, 'detect_describe': 6.0, 'track': 0.0,
            'match': 9.0, 'F': 3.0, 'H': 2.0, 'estimate': 7.0, 'control': 0.25,
            'wire': 0.75}
    for stage, ms in told.items():
        timer(stage, ms / 2)  # twice each: a stage timed twice in a frame sums
        timer(stage, ms / 2)
    ex = timer.exclusive()
    assert set(ex) == set(fronts.STAGES)
    assert ex == pytest.approx({'image_conversion': 1.5, 'detect_describe': 6.0, 'track': 0.0,
                                'match': 2.5, 'F': 3.0, 'H': 2.0, 'estimate_other': 2.0,
                                'controller': 0.25, 'message_encoding': 0.75})
    outer = sum(told[s] for s in ('decode', 'match', 'estimate', 'control', 'wire'))
    assert sum(ex.values()) == pytest.approx(outer)
    timer.reset()
    assert sum(timer.exclusive().values()) == 0.0


@whole_bench
def test_accuracy_figures(result):
    for name in ('ours', 'baseline'):
        acc = result['accuracy'][name]
        assert 0.0 <= acc['f_valid_fraction'] <= 1.0
        assert 0.0 <= acc['h_valid_fraction'] <= 1.0
        assert acc['f_valid_fraction'] > 0.0 and acc['h_valid_fraction'] > 0.0
        for k in ('e_cx_px', 'e_tx_px', 'h13_px', 'h33'):
            assert non_negative(acc[f'{k}_median_abs_error']), (name, k)
        assert positive(result['final_error_m'][name])
    assert len(result['frames']['ours']) == result['meta']['frames'] == 4
    ours = result['accuracy']['ours']
    # the package's estimates against the analytic model (a sign or a scale error in the
    # estimator, the codecs or the model shows here): errors measured 1-1.5 px, 0.3 px, 0.002
    assert ours['f_valid_fraction'] >= 0.75 and ours['h_valid_fraction'] >= 0.75
    assert ours['e_cx_px_median_abs_error'] < 5.0 and ours['e_tx_px_median_abs_error'] < 5.0
    assert ours['h13_px_median_abs_error'] < 3.0 and ours['h33_median_abs_error'] < 0.02
    # ours fits the dominant wall (12 m ahead): the wall is the right reference for its H
    assert ours['d_over_nz_fitted'] == pytest.approx(-12.0, rel=0.2)


@whole_bench
def test_common_frame_accuracy(result):
    """Ours against the strong and the tutorial baselines on the frames valid for both:
    the same keys as accuracy.ours, medians over the common frames only."""
    keys = {f'{k}_median_abs_error' for k in ('e_cx_px', 'e_tx_px', 'h13_px', 'h33')}
    sb, bc = result['strong_baseline'], result['baseline_common']
    for ac, other in ((sb['accuracy_common'], 'strong'), (bc['accuracy_common'], 'tutorial')):
        assert set(ac) == {'ours', other}
        for name in ac:
            assert keys <= set(ac[name]) and keys <= set(result['accuracy']['ours'])
    n = result['meta']['frames']
    assert 1 <= sb['common_frames'] <= n and 1 <= sb['common_frames_h'] <= n
    frames = result['frames']
    both = [k for k in range(n) if frames['ours'][k]['f_valid'] and frames['strong'][k]['f_valid']]
    assert len(both) == sb['common_frames']
    med = float(np.median([frames['strong'][k]['e_cx_px'] for k in both]))
    assert sb['accuracy_common']['strong']['e_cx_px_median_abs_error'] == pytest.approx(med)
    # ours no worse than the strong baseline on the epipoles, on the same frames
    # (measured here: 1.1 / 1.5 px against 8.5 / 10 px)
    for k in ('e_cx_px', 'e_tx_px'):
        o = sb['accuracy_common']['ours'][f'{k}_median_abs_error']
        st_ = sb['accuracy_common']['strong'][f'{k}_median_abs_error']
        assert o <= st_ + 0.5, (k, o, st_)


def test_fit_plane_recovers_the_plane_of_exact_elements():
    from twoview_servo_ros.core import models
    from twoview_servo_ros.core.frames import Pose2D
    from twoview_servo_ros.core.geometry_types import TwoViewGeometry
    alpha = 554.0
    poses = common.approach_poses(6)
    geoms = []
    for p in poses:
        H = models.homography(p, np.array([0.0, 0.0, -1.0]), 5.0, alpha)
        geoms.append(TwoViewGeometry(stamp=0.0, n_matches=50, H=H, h_valid=True))
    geoms.append(TwoViewGeometry(stamp=0.0, n_matches=3))  # an invalid frame is ignored
    assert accuracy.fit_plane(geoms, poses + [Pose2D(1.0, -2.0, 0.1)], alpha) == \
        pytest.approx(-5.0, rel=1e-6)
    assert math.isnan(accuracy.fit_plane(geoms[-1:], poses[:1], alpha))


def test_latency_ratio_subtracts_the_compute_of_the_same_run():
    ros = {'rates': [{'rate_hz': 30.0, 'latency_ms': {'median': 22.0, 'p99': 80.0},
                      'hop_latency_ms': {}}],
           'machine_stalls': {'stalls_per_s': 2.0, 'longest_ms': 60.0}}
    lr = bench_ros.latency_ratio(ros, {'median': 11.0, 'p99': 20.0})
    r = lr['rates'][0]
    assert r['dds_overhead_ms'] == {'median': 11.0, 'p99': 60.0}
    assert r['latency_over_compute'] == {'median': 2.0, 'p99': 4.0}
    assert lr['machine_stalls'] == {'stalls_per_s': 2.0, 'longest_ms': 60.0}
    # a rate timed with its own compute (the same minute's load) uses that one
    ros['rates'][0]['compute_ms'] = {'median': 20.0, 'p99': 40.0}
    r = bench_ros.latency_ratio(ros, {'median': 11.0, 'p99': 20.0})['rates'][0]
    assert r['dds_overhead_ms'] == {'median': 2.0, 'p99': 40.0}
    assert r['latency_over_compute'] == {'median': 1.1, 'p99': 2.0}


def test_ros_rate_counts_the_frames_without_a_geometry():
    """_ros_rate against a fake node graph that answers every third frame with nothing,
    and one frame of an earlier rate late: dropped = the frames of this rate without a
    geometry, counted from the stamps, not from the other counters."""
    rec = {'published': {}, 'cmd': [], 'geom': [], 'n_pub': 0, 'geom_at': {},
           'matches_at': {}}
    rec['published'][1] = (1000, 0)    # a frame of an earlier rate, answered late
    rec['geom'].append((1, 50))
    rec['cmd'].append((1, 2000, 1))
    sent = []

    def publish(k):
        ns = (10_000 + k) * 1000
        rec['published'][ns // 1000] = (ns, rec['n_pub'])
        rec['n_pub'] += 1
        sent.append(ns // 1000)
        return ns

    class Ex:
        def spin_once(self, timeout_sec=0.0):
            while sent:
                key = sent.pop(0)
                k = key - 10_000
                if k % 3 == 2:
                    continue                      # dropped: no geometry, no command
                rec['matches_at'][key] = key * 1000 + 1_000_000
                rec['geom'].append((key, 40))
                rec['geom_at'][key] = key * 1000 + 2_000_000
                rec['cmd'].append((key, key * 1000 + 5_000_000, rec['n_pub']))

    r = bench_ros.ros_rate(Ex(), rec, publish, 200.0, 0.1)
    n = r['published']
    assert n >= 10
    assert r['dropped_frames'] == sum(1 for k in range(n) if k % 3 == 2)
    assert r['geometry'] == r['commands'] == n - r['dropped_frames']
    assert r['latency_ms']['median'] == pytest.approx(5.0)


@whole_bench
def test_sim_figures(result):
    assert set(result['sim']) == set(SIM_FIGURES)
    assert result['sim']['renderer'] in ('egl', 'tiny_renderer')


SIM_FIGURES = {'fps_640x480': 50.0, 'fps_320x240': 200.0, 'real_time_factor': 0.1 / 0.03,
               'camera_hz': 10.0, 'physics_ms_per_frame': 10.0, 'render_ms_per_frame': 20.0,
               'renderer': 'tiny_renderer'}


def test_sim_figures_are_what_the_renders_and_steps_took(monkeypatch):
    """On a fake clock a 640x480 render takes 20 ms, a 320x240 one 5 ms, a 0.1 s physics step
    10 ms: 50 and 200 fps, and 0.1 simulated s per 30 ms of wall time."""
    from twoview_servo_ros.experiments.bench import loops
    from twoview_servo_ros.sim import world as sim_world
    now = [0.0]

    class FakeWorld:
        using_egl = False

        def __init__(self, render_s):
            self.render_s, self.sim_time, self.renders = render_s, 0.0, 0

        def render(self, pose=None):
            now[0] += self.render_s
            self.renders += 1

        def step(self, dt):
            now[0] += 0.01
            self.sim_time += dt

        def reset(self, pose):
            pass

        def set_command(self, v, w):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

    small = []

    def make_small(scene, seed, camera):
        assert (camera.width, camera.height) == (320, 240)
        small.append(FakeWorld(0.005))
        return small[-1]

    monkeypatch.setattr(loops.time, 'perf_counter', lambda: now[0])
    monkeypatch.setattr(sim_world, 'P3DXWorld', make_small)
    big = FakeWorld(0.02)
    out = loops.sim_figures('mixed', 0, common.approach_poses(6), 4, big)
    assert out == pytest.approx(SIM_FIGURES)
    assert big.renders == 4 + 4 and small[0].renders == 4  # n frames each, then n steps


def test_only_the_tutorial_detects_the_target_every_frame(monkeypatch):
    """What the speedup over the tutorial stood for: ours and the strong baseline compute
    the target's features once (when it is set), the tutorial once per frame."""
    import cv2
    from twoview_servo_ros.core.camera import PinholeCamera
    from twoview_servo_ros.core.params import node_configs
    from twoview_servo_ros.experiments.bench import fronts
    seen: list[bytes] = []  # a digest of every image a detector ran on
    real = {name: getattr(cv2, name) for name in ('SIFT_create', 'ORB_create')}

    class Counting:
        def __init__(self, inner):
            self.inner = inner

        def detect(self, image, *args, **kw):
            seen.append(image.tobytes())
            return self.inner.detect(image, *args, **kw)

        def detectAndCompute(self, image, *args, **kw):
            seen.append(image.tobytes())
            return self.inner.detectAndCompute(image, *args, **kw)

        def __getattr__(self, name):
            return getattr(self.inner, name)

    for name, make in real.items():
        monkeypatch.setattr(cv2, name, lambda *a, _make=make, **kw: Counting(_make(*a, **kw)))
    rng = np.random.default_rng(0)
    texture = np.full((240, 320), 128, np.uint8)  # small and plain: SIFT takes no time
    for _ in range(30):
        x, y = rng.integers(0, 300), rng.integers(0, 220)
        texture[y:y + rng.integers(5, 20), x:x + rng.integers(5, 20)] = rng.integers(0, 256)
    target = np.dstack([texture] * 3)
    frames = [np.roll(target, (3 * k, 5 * k), axis=(0, 1)) for k in range(1, 3)]
    configs, limits = node_configs()
    camera = PinholeCamera(alpha_x=250.0, alpha_y=250.0, cx=160.0, cy=120.0, width=320,
                           height=240)
    codec = common.Codec()
    counts = {}
    for make in (fronts.ours_front, fronts.tutorial_front, fronts.strong_front):
        front = make(configs, camera, limits, codec, target)
        seen.clear()
        pipe = front.build([fronts.Timer()])
        target_digest = seen[0]  # setting the target is the first detection
        for k, frame in enumerate(frames):
            fronts.process_frame(pipe, codec, codec.image_msg(frame), k * 0.1, fronts.Timer())
        counts[front.name] = seen.count(target_digest)
    assert counts == {'ours': 1, 'strong': 1, 'baseline': 1 + len(frames)}


@whole_bench
def test_ros_figures(result):
    ros = result['ros']
    assert positive(ros['latency_ms']['median']) and positive(ros['latency_ms']['p99'])
    assert positive(ros['input_hz'])
    assert isinstance(ros['dropped_frames'], int) and ros['dropped_frames'] >= 0
    assert isinstance(ros['max_backlog'], int) and ros['max_backlog'] >= 0
    assert set(ros['peak_rss_mb']) == {'feature_matcher', 'model_estimator',
                                       'switching_controller'}
    assert all(positive(v) for v in ros['peak_rss_mb'].values())
    assert [r['rate_hz'] for r in ros['rates']] == [30.0, 60.0]
    for r in ros['rates']:
        assert r['geometry'] > 0 and r['commands'] > 0
        assert r['published'] >= r['geometry']
    assert all(c == 0 for c in ros['exit_codes'].values()), ros['exit_codes']
    st = ros['machine_stalls']
    assert set(st['cores']) == {str(c) for c in ros['cpus']}
    assert st['longest_ms'] >= 0.0 and st['stalls_per_s'] >= 0.0
    lr = result['latency_ratio']
    for r, x in zip(ros['rates'], lr['rates']):
        assert positive(r['compute_ms']['median']) and x['compute_ms'] == r['compute_ms']
        assert x['dds_overhead_ms']['median'] == pytest.approx(
            r['latency_ms']['median'] - r['compute_ms']['median'])


def test_stall_probe_counts_the_gaps_of_its_clock():
    """A clock that jumps 30 ms once and 5 ms once in a 1 s probe: one stall over 10 ms, the
    longest 30 ms, 3.5 % of the time lost (the gaps over 1 ms)."""
    steps = [1e-4] * 3000 + [0.0301] + [1e-4] * 3000 + [0.0051] + [1e-4] * 4000
    ticks = iter(np.cumsum([0.0] + steps))
    cpu = min(os.sched_getaffinity(0))
    out = bench_ros.stall_probe({cpu}, 1.0, clock=lambda: next(ticks))
    c = out['cores'][str(cpu)]
    assert c['stalls_per_s'] == 1.0 and out['stalls_per_s'] == 1.0
    assert c['longest_ms'] == pytest.approx(30.1, abs=0.05)
    assert c['lost_pct'] == pytest.approx(3.52, abs=0.02)


def test_approach_poses_end_near_the_target():
    poses = common.approach_poses(10)
    assert poses[0] == common.START
    assert math.hypot(poses[-1].x, poses[-1].z) < 0.15
    assert all(abs(p.phi) < math.radians(30.0) for p in poses)


# ----------------------------------------------------------------------------------------------
# The load benchmark (`bench --load`), about 4 s of 1920x1080 frames at 60 Hz: behaviour only
# (the nodes survive and answer, the figures are there); the targets are for the 60 s run.

LOAD_KEYS = {'mode', 'image', 'encoding', 'rate_hz', 'input_hz', 'duration_s', 'warmup_s',
             'published', 'answered', 'geometry', 'dropped', 'latency_ms', 'rss_mb',
             'alive_at_end', 'exit_codes', 'checks', 'pass', 'targets'}
NODES = {'feature_matcher', 'model_estimator', 'switching_controller'}


@pytest.fixture(scope='module')
def load_result(tmp_path_factory):
    out = tmp_path_factory.mktemp('load') / 'load.json'
    # 3 = a target missed (e.g. latency on a loaded machine): still a complete result
    rc = run_bench(['bench', '--load', '--load-duration', '4', '--frames', '3', '--json',
                    str(out), '--quiet', '--domain-id', str(LOAD_DOMAIN_ID)], codes=(0, 3))
    r = json.loads(out.read_text())
    r['_rc'] = rc
    return r


def test_load_subcommand_defaults():
    args = cli.build_parser().parse_args(['bench', '--load'])
    assert args.load and args.load_duration == 60.0 and args.load_rate == 60.0
    assert args.load_size == '1920x1080'


@whole_bench
def test_load_nodes_survive_and_answer(load_result):
    r = load_result
    assert LOAD_KEYS <= set(r), LOAD_KEYS - set(r)
    assert r['mode'] == 'load' and r['image'] == '1920x1080' and r['encoding'] == 'rgb8'
    assert r['alive_at_end'] == {n: True for n in NODES}
    assert r['exit_codes'] == {n: 0 for n in NODES}
    assert r['checks']['no_crash'] is True
    assert positive(r['input_hz']) and r['published'] > 0
    assert 0 < r['answered'] <= r['geometry'] <= r['published']
    # the exit code says what the checks say: 3 only for a target missed, and never for a
    # node lost (a crash fails this test whatever the machine's load)
    assert r['_rc'] == (0 if r['pass'] else 3)
    assert r['checks']['no_crash']
    lat = r['latency_ms']
    assert positive(lat['median']) and lat['median'] <= lat['p99'] <= lat['max']
    assert set(r['checks']) == {'memory', 'latency', 'no_crash'}
    assert r['pass'] == all(r['checks'].values())


@whole_bench
def test_load_memory_is_sampled(load_result):
    r = load_result
    assert set(r['rss_mb']) == NODES
    for name, f in r['rss_mb'].items():
        assert len(f['samples']) >= 4, name
        assert all(positive(mb) for _, mb in f['samples']), name
        for k in ('after_warmup_mb', 'end_mb', 'max_mb'):
            assert positive(f[k]), (name, k)
        assert f['max_mb'] >= max(f['after_warmup_mb'], f['end_mb'])
        assert isinstance(f['growth_pct'], float), name


def test_memory_figures_growth_and_leak():
    flat = [(0.5 * i, 100.0 + (50.0 if i < 4 else 0.0)) for i in range(40)]  # start-up bump
    f = load.memory_figures(flat, warmup_s=5.0, window_s=2.0)
    assert f['after_warmup_mb'] == f['end_mb'] == 100.0 and f['growth_pct'] == 0.0
    assert f['max_mb'] == 150.0
    leak = [(0.5 * i, 100.0 + 0.5 * i) for i in range(121)]  # 1 MB/s over 60 s
    f = load.memory_figures(leak, warmup_s=10.0, window_s=3.0)  # t in [10, 13), [57, 60]
    assert f['growth_pct'] == pytest.approx(100.0 * (158.5 - 111.25) / 111.25)
    assert f['slope_mb_per_min'] == pytest.approx(60.0)
    assert math.isnan(load.memory_figures([], 1.0, 1.0)['growth_pct'])
