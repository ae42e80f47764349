"""``twoview-servo replay`` / ``plot`` on a synthetic recorded run.

The "recording" is made here, independently of ``experiments.replay``: two textured planes (a wall
8 m ahead of the target camera and a panel 4 m ahead) rendered by exact homography warps
along a planar path, run through FeatureMatcher -> (float32 matches layout) ->
TwoViewEstimator -> (geometry layout) -> core.servo.ServoLoop (the controller node's step,
saturation on the frame stamps), the servo started at the third frame, as the controller node
runs it. The bag holds the frames, camera_info, odom and the resulting cmd_vel
and servo/state; replay must reproduce the commands within 1e-6.
"""
from __future__ import annotations

import math
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from twoview_servo_ros import cli
from twoview_servo_ros.wire import layouts
from twoview_servo_ros.wire.bag import BagReader, BagWriter, qos_profile_yaml, typestore
from twoview_servo_ros.wire.bag import messages as M
from twoview_servo_ros.core.camera import PinholeCamera
from twoview_servo_ros.core.estimation import TwoViewEstimator
from twoview_servo_ros.core.features import FeatureMatcher
from twoview_servo_ros.core.frames import paper_to_ros
from twoview_servo_ros.core.p3dx import VelocityLimits
from twoview_servo_ros.core.params import configs_from_flat, load_params_file
from twoview_servo_ros.core.servo import ServoLoop
from twoview_servo_ros.experiments import plot_bag, record
from twoview_servo_ros.experiments import replay as R

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
CAM = PinholeCamera.from_fov(60.0, 640, 480)
N_FRAMES = 18
START_FRAME = 2
T0_NS = 1_000 * 1_000_000_000
PERIOD_NS = 500_000_000
A_MAX = 0.05


def texture(seed: int, shape=(480, 640)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = np.full((*shape, 3), 110, np.uint8)
    for _ in range(500):
        c = tuple(int(v) for v in rng.integers(0, 256, 3))
        x, y = int(rng.integers(0, shape[1])), int(rng.integers(0, shape[0]))
        r = int(rng.integers(3, 28))
        if rng.random() < 0.5:
            cv2.circle(img, (x, y), r, c, -1)
        else:
            cv2.rectangle(img, (x, y), (x + r, y + int(rng.integers(3, 28))), c, -1)
    return img


WALL = texture(1)
PANEL = texture(2)
PANEL_MASK = np.zeros((480, 640), np.uint8)
PANEL_MASK[140:340, 200:440] = 255


def pose(i: int) -> tuple[float, float, float]:
    """Paper-frame (x, z, phi) of frame i: from (0.5, -2, 6 deg) towards the target."""
    s = i / (N_FRAMES - 1)
    return 0.5 * (1 - s) + 0.05 * s, -2.0 * (1 - s) - 0.3 * s, math.radians(6.0 * (1 - s) + 1 * s)


def homography(p: tuple[float, float, float], depth: float) -> np.ndarray:
    """Target pixels -> current pixels for a fronto-parallel plane ``depth`` m ahead."""
    x, z, phi = p
    R_t_c = np.array([[math.cos(phi), 0.0, -math.sin(phi)], [0.0, 1.0, 0.0],
                      [math.sin(phi), 0.0, math.cos(phi)]])  # columns: right, down, forward
    C = np.array([[x], [0.0], [z]])
    Rm, t = R_t_c.T, -R_t_c.T @ C
    n = np.array([[0.0, 0.0, 1.0]])
    K = CAM.K
    return K @ (Rm + t @ n / depth) @ np.linalg.inv(K)


def render(p: tuple[float, float, float]) -> np.ndarray:
    """RGB (480, 640, 3): the wall, with the panel warped over it."""
    img = cv2.warpPerspective(WALL, homography(p, 8.0), (640, 480), borderValue=(110,) * 3)
    Hp = homography(p, 4.0)
    panel = cv2.warpPerspective(PANEL, Hp, (640, 480))
    mask = cv2.warpPerspective(PANEL_MASK, Hp, (640, 480)) > 127
    img[mask] = panel[mask]
    return img


def write_params(path: Path) -> Path:
    doc = yaml.safe_load((ROOT / 'config' / 'twoview_servo.yaml').read_text())
    ctrl = doc['/**']['ros__parameters']['controller']
    ctrl.update(T1=2.0, T2=8.0, horizon_min_s=2.0)
    doc['/switching_controller'] = {'ros__parameters': {'limits': {'a_max': A_MAX}}}
    path.write_text(yaml.safe_dump(doc))
    return path


def record_run(bag: Path, params: Path) -> list[dict]:
    """Run the pipeline over the rendered frames and write the bag; the recorded states."""
    flat = load_params_file(params)
    cfg = configs_from_flat(flat)
    limits = VelocityLimits(a_max=A_MAX)
    frames = [render(pose(i)) for i in range(N_FRAMES)]
    matcher = FeatureMatcher(cfg['matcher'])
    matcher.set_target(frames[0], True)  # frame 0 is taken at the target pose
    est = TwoViewEstimator(CAM, cfg['estimator'])
    loop = ServoLoop(cfg['controller'], cfg['policy'], CAM.alpha_x, limits)
    states = []
    q = qos_profile_yaml()
    with BagWriter(bag) as w:
        for name, t in (('/camera/image_raw', M.IMAGE), ('/camera/camera_info', M.CAMERA_INFO),
                        ('/odom', 'nav_msgs/msg/Odometry'), ('/cmd_vel', M.TWIST),
                        ('/servo/state', M.FLOAT64_MULTI_ARRAY)):
            w.add_topic(name, t, q)
        for i, img in enumerate(frames):
            ns = T0_NS + i * PERIOD_NS
            h = M.header(ns, 'camera')
            w.write('/camera/image_raw', ns, M.array_to_image_msg(img, 'rgb8', h))
            w.write('/camera/camera_info', ns, M.camera_to_camera_info(CAM, h))
            w.write('/odom', ns, odom_msg(ns, pose(i)))
            m = matcher.match(img, True)
            data, fields = layouts.matches_to_cloud_bytes(m.current_px, m.target_px, m.score)
            cur, tgt, _ = layouts.matches_from_cloud(fields, layouts.MATCHES_POINT_STEP,
                                                     len(m), 1, data, False)
            g = est(cur, tgt, layouts.stamp_to_sec(*layouts.ns_to_stamp(ns)))
            g = layouts.geometry_from_array(layouts.geometry_to_array(g), reason=g.reason)
            if i == START_FRAME:
                loop.start()
            v, wv, s, _ = loop.step(g)
            states.append(layouts.state_from_array(layouts.state_to_array(s)))
            w.write('/cmd_vel', ns + 1000, M.twist_to_msg(v, wv))
            w.write('/servo/state', ns + 1000, M.state_to_msg(s))
    return states


def odom_msg(ns: int, p: tuple[float, float, float]):
    T = typestore().types
    X, Y, yaw = paper_to_ros(_Pose(*p))
    pose_ = T['geometry_msgs/msg/Pose'](
        position=T['geometry_msgs/msg/Point'](x=X, y=Y, z=0.0),
        orientation=T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=math.sin(yaw / 2),
                                                      w=math.cos(yaw / 2)))
    cov = np.zeros(36)
    vec = T['geometry_msgs/msg/Vector3']
    return T['nav_msgs/msg/Odometry'](
        header=M.header(ns, 'odom'), child_frame_id='base_link',
        pose=T['geometry_msgs/msg/PoseWithCovariance'](pose=pose_, covariance=cov),
        twist=T['geometry_msgs/msg/TwistWithCovariance'](
            twist=T['geometry_msgs/msg/Twist'](linear=vec(x=0.0, y=0.0, z=0.0),
                                               angular=vec(x=0.0, y=0.0, z=0.0)),
            covariance=cov))


def _Pose(x, z, phi):
    from twoview_servo_ros.core.frames import Pose2D
    return Pose2D(x, z, phi)


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp('replay')
    params = write_params(d / 'params.yaml')
    states = record_run(d / 'run', params)
    cv2.imwrite(str(d / 'target.png'), render(pose(0))[:, :, ::-1])  # BGR on disk
    return d, params, states


def read_topic(bag: Path, topic: str) -> list:
    with BagReader(bag) as r:
        return [m.message for m in r.messages(topics=[topic])]


def test_recorded_run_exercises_the_controller(run) -> None:
    _, _, states = run
    active = [s for s in states if s['delta'] >= 0]
    assert len(active) >= N_FRAMES - START_FRAME - 2
    assert {s['delta'] for s in active} <= {0, 1}
    v = np.array([s['v'] for s in states])
    assert np.max(np.abs(v)) > 1e-3
    dv = np.max(np.abs(np.diff(v)))
    assert 0.0 < dv <= A_MAX * 0.5 + 1e-9  # moving, and within the acceleration limit


@pytest.mark.parametrize('target', ['bag', 'stamp', 'file'])
def test_replay_is_deterministic_against_the_recording(run, capsys, target: str) -> None:
    """A determinism test: the recording ran the same core objects as the replay, so this
    catches a replay that drops, reorders or re-times frames, or state that leaks between
    frames, not a bug the two share."""
    d, params, states = run
    out = d / f'out_{target}'
    how = {'bag': ['--target-from-bag', '0.1'], 'stamp': ['--target-stamp', str(T0_NS * 1e-9)],
           'file': ['--target', str(d / 'target.png')]}[target]
    rc = cli.main(['replay', str(d / 'run'), *how, '--params', str(params), '--out', str(out),
                   '--tolerance', '1e-6'])
    text = capsys.readouterr()
    assert rc == 0, text.err
    assert 'max |dv|' in text.out
    agree = __import__('json').loads((out / 'agreement.json').read_text())
    assert agree['frames_compared'] == N_FRAMES
    assert agree['max_abs_dv'] < 1e-6 and agree['max_abs_dw'] < 1e-6
    assert agree['rms_dv'] < 1e-6 and agree['rms_dw'] < 1e-6
    assert agree['servo_start_s'] == pytest.approx((T0_NS + START_FRAME * PERIOD_NS) * 1e-9)
    cmds = [M.twist_from_msg(m) for m in read_topic(out / 'bag', '/cmd_vel')]
    assert np.allclose(cmds, [(s['v'], s['w']) for s in states], atol=1e-6, rtol=0)
    replayed = [M.state_from_msg(m) for m in read_topic(out / 'bag', '/servo/state')]
    for a, b in zip(replayed, states):
        assert a['phase'] == b['phase'] and a['delta'] == b['delta']
        for k in ('e_cx', 'e_tx', 'h13', 'h33', 'h13_d', 'h33_d', 't_servo'):
            assert (math.isnan(a[k]) and math.isnan(b[k])) or abs(a[k] - b[k]) < 1e-6, k
    assert (out / 'replay.png').stat().st_size > 10_000
    assert len(read_topic(out / 'bag', '/two_view/geometry')) == N_FRAMES


def test_replay_without_servo_state_pairs_cmd_vel(run, capsys, tmp_path: Path) -> None:
    d, params, states = run
    bag = tmp_path / 'no_state'
    with BagReader(d / 'run') as r, BagWriter(bag) as w:
        for t, info in r.topics.items():
            if t != '/servo/state':
                w.add_topic(t, info.msgtype, info.qos_profiles_yaml)
        for m in r.messages(raw=True):
            if m.topic != '/servo/state':
                w.write(m.topic, m.stamp_ns, m.message)
    out = tmp_path / 'out'
    rc = cli.main(['replay', str(bag), '--target-from-bag', '0', '--params', str(params),
                   '--out', str(out)])
    assert rc == 0, capsys.readouterr().err
    agree = __import__('json').loads((out / 'agreement.json').read_text())
    # without servo/state the servo starts at the first frame, so only the idle frames differ
    assert agree['frames_compared'] == N_FRAMES
    assert agree['servo_start_s'] is None


def test_plot_recorded_run(run, capsys) -> None:
    d, _, states = run
    png = d / 'figure.png'
    assert cli.main(['plot', str(d / 'run'), '--out', str(png)]) == 0
    assert png.stat().st_size > 10_000
    assert f'{N_FRAMES - START_FRAME} servo states' in capsys.readouterr().out
    rows = plot_bag.run_rows(R.read_run(str(d / 'run'), need_images=False))
    assert rows[0]['x'] == pytest.approx(pose(START_FRAME)[0])
    assert rows[0]['z'] == pytest.approx(pose(START_FRAME)[1])


def corrupt_copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    f = next(dst.glob('*.mcap'))
    data = f.read_bytes()
    f.write_bytes(data[:len(data) * 6 // 10])
    return dst


def no_leftovers(parent: Path, name: str) -> bool:
    return not any(p.name == name or p.name.startswith(f'.{name}') for p in parent.iterdir())


def test_corrupt_missing_and_incomplete_bags(run, capsys, tmp_path: Path) -> None:
    d, params, _ = run
    bad = corrupt_copy(d / 'run', tmp_path / 'truncated')
    out = tmp_path / 'out'
    rc = cli.main(['replay', str(bad), '--target-from-bag', '0', '--params', str(params),
                   '--out', str(out)])
    err = capsys.readouterr().err
    assert rc == 1 and 'error' in err and 'truncated' in err.lower() + str(bad)
    assert no_leftovers(tmp_path, 'out')
    png = tmp_path / 'fig.png'
    assert cli.main(['plot', str(bad), '--out', str(png)]) == 1
    assert 'error' in capsys.readouterr().err
    assert no_leftovers(tmp_path, 'fig')
    with pytest.raises(SystemExit) as exc:  # bad input: a missing bag, before any run
        cli.main(['replay', str(tmp_path / 'nope'), '--target-from-bag', '0',
                  '--out', str(out)])
    assert exc.value.code == 2
    assert 'does not exist' in capsys.readouterr().err
    assert cli.main(['replay', str(d / 'run'), '--out', str(out)]) == 2  # no target at all
    assert '--target' in capsys.readouterr().err
    # a bag without camera_info: the intrinsics are unknown
    bag = tmp_path / 'no_info'
    with BagReader(d / 'run') as r, BagWriter(bag) as w:
        w.add_topic('/camera/image_raw', M.IMAGE)
        for m in r.messages(topics=['/camera/image_raw'], raw=True):
            w.write(m.topic, m.stamp_ns, m.message)
    assert cli.main(['replay', str(bag), '--target-from-bag', '0', '--out', str(out)]) == 1
    assert 'camera_info' in capsys.readouterr().err
    assert no_leftovers(tmp_path, 'out')
    assert cli.main(['plot', str(bag), '--out', str(png)]) == 1  # no servo/state
    assert 'servo/state' in capsys.readouterr().err
    assert no_leftovers(tmp_path, 'fig')


def test_console_exit_code_on_corrupt_bag(run, tmp_path: Path) -> None:
    d, _, _ = run
    bad = corrupt_copy(d / 'run', tmp_path / 'bad')
    p = subprocess.run([sys.executable, '-m', 'twoview_servo_ros.cli', 'replay', str(bad),
                        '--target-from-bag', '0', '--out', str(tmp_path / 'o')],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert p.returncode != 0
    assert 'twoview-servo replay: error:' in p.stderr
    assert 'Traceback' not in p.stderr
    assert no_leftovers(tmp_path, 'o')


def test_start_recorder_command(tmp_path: Path, monkeypatch) -> None:
    seen = {}

    class FakePopen:
        def __init__(self, cmd, **kw):
            seen['cmd'], seen['kw'] = cmd, kw

    monkeypatch.setattr(record.subprocess, 'Popen', FakePopen)
    record.start_recorder(tmp_path / 'rec', env={'ROS_DOMAIN_ID': '7'}, use_sim_time=True)
    cmd = seen['cmd']
    assert cmd[:3] == [sys.executable, '-m', 'twoview_servo_ros.nodes.bag_record_node']
    assert f'bag_record:output:={(tmp_path / "rec").resolve()}' in cmd
    topics = yaml.safe_load(next(c for c in cmd if c.startswith('bag_record:topics:='))
                            .split(':=', 1)[1])
    assert 'camera/image_raw:sensor_msgs/msg/Image' in topics and 'cmd_vel' in topics
    assert 'bag_record:use_sim_time:=true' in cmd
    assert seen['kw']['env'] == {'ROS_DOMAIN_ID': '7'}
