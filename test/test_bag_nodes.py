"""bag_record and bag_play as their own processes, driven from a probe node (private Context).

Record: Image (type given as a ``topic:type`` pair), Twist, Float64MultiArray and a
transient-local topic (types discovered from the graph); stop with SIGINT; read the bag back.
Play: the same bag with a remap and /clock; the messages come back byte for byte, spaced as
recorded, and the transient-local topic keeps its durability. Then a synthetic sqlite3 bag
with a type that has no Python class here, played with rate and start offset, and the
error paths (missing bag, existing output).
"""
from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

import rclpy  # noqa: E402 - an install requirement of the test extra, never skipped
from geometry_msgs.msg import Twist  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from std_msgs.msg import Float64MultiArray, Header, String  # noqa: E402

from twoview_servo_ros.processes import graph
from twoview_servo_ros.wire.bag import BagReader, BagWriter, qos_profile_yaml, typestore
from twoview_servo_ros.wire.bag import messages as M
from twoview_servo_ros.nodes import conversions as conv  # noqa: E402

pytestmark = pytest.mark.ros

DOMAIN_ID = 152
ROOT = Path(__file__).resolve().parents[1]
RNG = np.random.default_rng(5)
IMAGES = [RNG.integers(0, 256, (24, 32, 3), dtype=np.uint8) for _ in range(5)]
PERIOD_S = 0.1
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def child_env() -> dict:
    return graph.child_env(DOMAIN_ID, one_host=False, localhost=True)


def node_proc(module: str, *params: str) -> subprocess.Popen:
    cmd = graph.command(module)
    for p in params:
        cmd += ['-p', p]
    return subprocess.Popen(cmd, env=child_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


@pytest.fixture
def probe():
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID)
    node = rclpy.create_node('bag_probe', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    yield node, ex
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def spin_until(ex, cond, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        ex.spin_once(timeout_sec=0.02)
    return cond()


def finish(p: subprocess.Popen, timeout_s: float = 10.0) -> tuple[int, str]:
    try:
        out, _ = p.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        p.kill()
        out, _ = p.communicate()
        pytest.fail(f'process did not exit:\n{out}')
    return p.returncode, out


def state(i: int) -> dict:
    return {'stamp': 10.0 + i, 't_servo': float(i), 'phase': 'tracking', 'delta': 0,
            'v': 0.1 * i, 'w': -0.01 * i, 'h13': 3.0 - i, 'h33': 1.1}


def test_record_then_play(probe, tmp_path: Path) -> None:
    node, ex = probe
    bag = tmp_path / 'run'
    rec = node_proc('bag_record_node', f'output:={bag}', 'discovery_period_s:=0.1',
                    'max_bytes:=6000', 'storage:=mcap',
                    "topics:=['camera/image_raw:sensor_msgs/msg/Image', 'cmd_vel', "
                    "'servo/state', 'latched', 'never_published']")
    pubs = {'img': node.create_publisher(Image, 'camera/image_raw', 10),
            'cmd': node.create_publisher(Twist, 'cmd_vel', 10),
            'state': node.create_publisher(Float64MultiArray, 'servo/state', 10),
            'latched': node.create_publisher(String, 'latched', LATCHED)}
    pubs['latched'].publish(String(data='target'))
    assert spin_until(ex, lambda: all(p.get_subscription_count() > 0 for p in pubs.values())
                      or rec.poll() is not None, 20.0), 'bag_record never subscribed'
    assert rec.poll() is None, finish(rec)[1]
    t_sent = []
    for i, img in enumerate(IMAGES):
        header = Header(frame_id='cam')
        header.stamp = conv.sec_to_stamp(100.0 + i * PERIOD_S)
        pubs['img'].publish(conv.array_to_image_msg(img, 'rgb8', header))
        pubs['cmd'].publish(conv.twist_to_msg(0.1 * i, -0.2 * i))
        pubs['state'].publish(conv.state_to_msg(state(i)))
        t_sent.append(time.monotonic())
        spin_until(ex, lambda: False, PERIOD_S)
    spin_until(ex, lambda: False, 0.5)
    rec.send_signal(signal.SIGINT)
    rc, out = finish(rec)
    assert rc == 0, out
    assert not [p for p in tmp_path.iterdir() if p.name.startswith('.')], 'staging left over'

    with BagReader(bag) as r:
        topics = r.topics
        assert len(r.files) > 1  # split by max_bytes
        assert set(topics) == {'/camera/image_raw', '/cmd_vel', '/servo/state', '/latched'}
        assert topics['/camera/image_raw'].msgtype == 'sensor_msgs/msg/Image'
        assert [topics[t].count for t in ('/camera/image_raw', '/cmd_vel', '/servo/state',
                                          '/latched')] == [5, 5, 5, 1]
        assert 'transient_local' in topics['/latched'].qos_profiles_yaml
        assert 'volatile' in topics['/cmd_vel'].qos_profiles_yaml
        msgs = list(r.messages())
        bag_range = (r.start_ns, r.end_ns)
    imgs = [M.image_msg_to_array(m.message) for m in msgs if m.topic == '/camera/image_raw']
    assert all(np.array_equal(a, b) for a, b in zip(imgs, IMAGES))
    assert [M.twist_from_msg(m.message) for m in msgs if m.topic == '/cmd_vel'] == \
        [pytest.approx((0.1 * i, -0.2 * i)) for i in range(5)]
    stamps = [m.stamp_ns for m in msgs if m.topic == '/camera/image_raw']
    assert np.all(np.diff(stamps) > 0)  # receive times, in the order sent

    # -- play it back: remap cmd_vel, publish /clock, keep transient-local
    for p in pubs.values():
        node.destroy_publisher(p)
    got = {'img': [], 'cmd': [], 'state': [], 'latched': [], 'clock': []}
    node.create_subscription(Image, 'camera/image_raw',
                             lambda m: got['img'].append((time.monotonic(), m)), 10)
    node.create_subscription(Twist, 'cmd_vel_replayed', lambda m: got['cmd'].append(m), 10)
    node.create_subscription(Float64MultiArray, 'servo/state',
                             lambda m: got['state'].append(m), 10)
    node.create_subscription(String, 'latched', lambda m: got['latched'].append(m), LATCHED)
    node.create_subscription(Clock, '/clock', lambda m: got['clock'].append(m), 100)
    play = node_proc('bag_play_node', f'bag:={bag}', 'clock:=true',
                     'wait_for_subscribers_s:=15.0',
                     "remap:=['cmd_vel:=/cmd_vel_replayed']")
    done = spin_until(ex, lambda: len(got['img']) == 5 and len(got['cmd']) == 5
                      and len(got['state']) == 5 and got['latched'], 20.0)
    rc, out = finish(play)
    assert done, f'received { {k: len(v) for k, v in got.items()} }\n{out}'
    assert rc == 0, out
    assert all(np.array_equal(conv.image_msg_to_array(m), a)
               for (_, m), a in zip(got['img'], IMAGES))
    assert [conv.twist_from_msg(m) for m in got['cmd']] == \
        [pytest.approx((0.1 * i, -0.2 * i)) for i in range(5)]
    assert [conv.state_from_msg(m)['v'] for m in got['state']] == \
        pytest.approx([0.1 * i for i in range(5)])
    assert got['latched'][0].data == 'target'
    # the pacing (the bag's spacing over rate) is test_bag_play_pacing.py's, on a fake clock
    clock = [layout_ns(m) for m in got['clock']]
    assert clock and clock == sorted(clock)
    assert bag_range[0] <= clock[0] and clock[-1] <= bag_range[1]


def layout_ns(m: Clock) -> int:
    return m.clock.sec * 1_000_000_000 + m.clock.nanosec


def test_play_rate_offset_unknown_type_sqlite(probe, tmp_path: Path) -> None:
    node, ex = probe
    bag = tmp_path / 'synthetic'
    t0 = 1_000_000_000_000
    with BagWriter(bag, storage='sqlite3') as w:
        w.add_topic('/cmd_vel', 'geometry_msgs/msg/Twist', qos_profile_yaml())
        w.add_topic('/tf', 'tf2_msgs/msg/TFMessage')  # no Python class for it here
        tf = typestore().types['tf2_msgs/msg/TFMessage'](transforms=[])
        for i in range(20):
            w.write('/cmd_vel', t0 + i * 100_000_000, M.twist_to_msg(float(i), 0.0))
            w.write('/tf', t0 + i * 100_000_000, tf)
    got = []
    node.create_subscription(Twist, 'cmd_vel',
                             lambda m: got.append((time.monotonic(), m)), 50)
    play = node_proc('bag_play_node', f'bag:={bag}', 'rate:=4.0', 'start_offset_s:=1.0',
                     'delay_s:=1.0', 'loop:=true')
    vals = []

    def full_pass() -> bool:  # the first pass may start before discovery completes
        vals[:] = [conv.twist_from_msg(m)[0] for _, m in got]
        return 10.0 in vals and len(vals) - vals.index(10.0) >= 11

    assert spin_until(ex, lambda: full_pass() or play.poll() is not None, 20.0)
    play.send_signal(signal.SIGINT)
    rc, out = finish(play)
    assert rc == 0, out
    assert 'skipping /tf' in out
    i = vals.index(10.0)
    assert vals[i:i + 11] == [float(k) for k in range(10, 20)] + [10.0]  # looped
    span = got[i + 9][0] - got[i][0]
    assert 0.9 * 0.9 / 4.0 < span < 3.0  # 0.9 s of bag at 4x


def test_errors(tmp_path: Path) -> None:
    play = node_proc('bag_play_node', f'bag:={tmp_path / "missing"}')
    rec_dir = tmp_path / 'exists'
    rec_dir.mkdir()
    rec = node_proc('bag_record_node', f'output:={rec_dir}')
    bad = tmp_path / 'truncated'
    with BagWriter(bad) as w:
        w.add_topic('/cmd_vel', 'geometry_msgs/msg/Twist')
        for i in range(200):
            w.write('/cmd_vel', 1_000_000 * (i + 1), M.twist_to_msg(float(i), 0.0))
    f = next(bad.glob('*.mcap'))
    f.write_bytes(f.read_bytes()[:f.stat().st_size // 2])
    play_bad = node_proc('bag_play_node', f'bag:={bad}')
    rc, out = finish(play)
    assert rc != 0 and 'does not exist' in out
    rc, out = finish(play_bad)
    assert rc != 0 and 'bag_play: error:' in out
    rc, out = finish(rec)
    assert rc != 0 and 'exists already' in out
    assert list(rec_dir.iterdir()) == []
