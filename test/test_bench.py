"""``twoview-servo bench --quick``: the JSON has every figure, finite and positive.

Behaviour only, no timing thresholds: the machine running the tests may be slow or loaded.
The ROS part runs when rclpy is importable (three node processes on a private domain).
"""
import json
import math
import os

import pytest


from twoview_servo_ros import cli  # noqa: E402
from twoview_servo_ros.tools import bench  # noqa: E402

DOMAIN_ID = 187
STAGES = ('image_conversion', 'detect_describe', 'match', 'F', 'H', 'controller',
          'message_encoding')


def positive(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


def non_negative(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x) and x >= 0


@pytest.fixture(scope='module')
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp('bench') / 'bench.json'
    argv = ['bench', '--quick', '--frames', '4', '--json', str(out), '--quiet',
            '--domain-id', str(DOMAIN_ID), '--ros-duration', '1.5', '--rates', '30', '60']
    env_before = os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    affinity = os.sched_getaffinity(0)
    try:
        assert cli.main(argv) == 0
    finally:
        if env_before is None:
            os.environ.pop('ROS_AUTOMATIC_DISCOVERY_RANGE', None)
        else:
            os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = env_before
    assert os.sched_getaffinity(0) == affinity  # the bench unpins itself
    return json.loads(out.read_text())


def test_subcommand_is_registered():
    args = cli.build_parser().parse_args(['bench', '--quick', '--frames', '3'])
    assert args.func is bench.run and args.quick and args.frames == 3


def test_vision_figures(result):
    for key in ('per_frame_ms', 'baseline_per_frame_ms'):
        assert positive(result[key]['median']) and positive(result[key]['p99'])
        assert result[key]['p99'] >= result[key]['median']
    assert positive(result['speedup_vs_baseline'])
    for s in STAGES:
        assert non_negative(result['stages_ms'][s]), s
        assert non_negative(result['baseline_stages_ms'][s]), s
    # detection, matching and the robust fits run on every frame: they take time
    for s in ('detect_describe', 'match', 'F', 'H', 'controller'):
        assert positive(result['stages_ms'][s]), s
    assert sum(result['stages_ms'].values()) <= 1.5 * result['per_frame_ms']['p99'] + 1.0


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


def test_sim_figures(result):
    sim = result['sim']
    for k in ('fps_640x480', 'fps_320x240', 'real_time_factor'):
        assert positive(sim[k]), k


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


def test_approach_poses_end_near_the_target():
    poses = bench.approach_poses(10)
    assert poses[0] == bench.START
    assert math.hypot(poses[-1].x, poses[-1].z) < 0.15
    assert all(abs(p.phi) < math.radians(30.0) for p in poses)
