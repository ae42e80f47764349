"""The node layer in one process: matcher -> estimator -> controller on a private Context.

No launch_testing: the nodes and a probe node share one SingleThreadedExecutor, spun in a
deadline loop. The image pair is synthetic: a textured plane seen from the target and from a
camera turned and moved with respect to it (an exact homography warp).
"""
import math
import time

import cv2
import numpy as np
import pytest

import rclpy  # noqa: E402 - an install requirement of the test extra, never skipped
from geometry_msgs.msg import Twist  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import Image, PointCloud2  # noqa: E402
from std_msgs.msg import Float64MultiArray, Header  # noqa: E402

from twoview_servo_ros.core.camera import PinholeCamera  # noqa: E402
from twoview_servo_ros.nodes import conversions as conv  # noqa: E402
from twoview_servo_ros.nodes.common import latest_only_qos, transient_local_qos  # noqa: E402
from twoview_servo_ros.nodes.controller_node import ControllerNode  # noqa: E402
from twoview_servo_ros.nodes.estimator_node import EstimatorNode  # noqa: E402
from twoview_servo_ros.nodes.matcher_node import MatcherNode  # noqa: E402
from twoview_servo_ros.experiments.evaluator import trigger_reply
from twoview_servo_ros.wire import layouts

pytestmark = pytest.mark.ros

DOMAIN_ID = 101
CAM = PinholeCamera.from_fov(60.0, 640, 480)


@pytest.fixture
def ctx():
    c = Context()
    rclpy.init(context=c, domain_id=DOMAIN_ID)
    yield c
    rclpy.try_shutdown(context=c)


def textured(seed: int = 3) -> np.ndarray:
    """(480, 640, 3) RGB with shapes of several sizes: plenty of ORB features."""
    rng = np.random.default_rng(seed)
    img = np.full((480, 640, 3), 128, np.uint8)
    for _ in range(400):
        c = tuple(int(v) for v in rng.integers(0, 256, 3))
        x, y = int(rng.integers(0, 640)), int(rng.integers(0, 480))
        r = int(rng.integers(3, 30))
        if rng.random() < 0.5:
            cv2.circle(img, (x, y), r, c, -1)
        else:
            cv2.rectangle(img, (x, y), (x + r, y + int(rng.integers(3, 30))), c, -1)
    return img


def plane_pair() -> tuple[np.ndarray, np.ndarray]:
    """(target, current): a fronto-parallel plane 8 m ahead, the camera 1 m back, turned 3 deg."""
    tgt = textured()
    K = CAM.K
    a = math.radians(3.0)
    R = np.array([[math.cos(a), 0, -math.sin(a)], [0, 1, 0], [math.sin(a), 0, math.cos(a)]])
    t = np.array([[0.3], [0.0], [1.0]])
    n = np.array([[0.0, 0.0, 1.0]])
    H = K @ (R + t @ n / 8.0) @ np.linalg.inv(K)
    cur = cv2.warpPerspective(tgt, H, (640, 480), borderValue=(128, 128, 128))
    return tgt, cur


class Probe:
    def __init__(self, ctx):
        self.node = rclpy.create_node('probe', context=ctx)
        self.got = {'matches': [], 'geometry': [], 'cmd': []}
        n = self.node
        n.create_subscription(PointCloud2, 'two_view/matches',
                              lambda m: self.got['matches'].append(m), 10)
        n.create_subscription(Float64MultiArray, 'two_view/geometry',
                              lambda m: self.got['geometry'].append(m), 10)
        n.create_subscription(Twist, 'cmd_vel',
                              lambda m: self.got['cmd'].append((time.monotonic(), m)), 10)
        self.image_pub = n.create_publisher(Image, 'camera/image_raw', latest_only_qos())
        self.target_pub = n.create_publisher(Image, 'target/image', transient_local_qos())
        self.geom_pub = n.create_publisher(Float64MultiArray, 'two_view/geometry', 10)

    def image(self, arr: np.ndarray) -> Image:
        h = Header(frame_id='cam')
        h.stamp = self.node.get_clock().now().to_msg()
        return conv.array_to_image_msg(arr, 'rgb8', h)


def spin_until(executor, cond, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)
        if cond():
            return True
    return False


def make_pipeline(ctx, detector=None):
    """The three nodes on one executor, the package defaults but for the camera, autostart
    and, where given, ``matcher.detector``."""
    over = [Parameter('autostart', value=True), Parameter('watchdog_timeout_s', value=0.5),
            Parameter('camera.alpha_x', value=CAM.alpha_x)]
    cam = [Parameter(f'camera.{k}', value=getattr(CAM, k))
           for k in ('alpha_x', 'alpha_y', 'cx', 'cy', 'width', 'height')]
    mover = [] if detector is None else [Parameter('matcher.detector', value=detector)]
    matcher = MatcherNode(context=ctx, parameter_overrides=mover)
    estimator = EstimatorNode(context=ctx, parameter_overrides=cam)
    controller = ControllerNode(context=ctx, parameter_overrides=over)
    probe = Probe(ctx)
    ex = SingleThreadedExecutor(context=ctx)
    for n in (matcher, estimator, controller, probe.node):
        ex.add_node(n)
    return ex, matcher, estimator, controller, probe


def teardown(ex, *nodes):
    for n in nodes:
        ex.remove_node(n)
        n.destroy_node()
    ex.shutdown()


def test_image_pair_to_cmd_vel(ctx):
    ex, matcher, estimator, controller, probe = make_pipeline(ctx)
    try:
        tgt, cur = plane_pair()
        probe.target_pub.publish(probe.image(tgt))
        assert spin_until(ex, lambda: matcher.matcher.has_target, 5.0), 'target not set'
        end = time.monotonic() + 10.0
        while time.monotonic() < end and not probe.got['cmd']:
            probe.image_pub.publish(probe.image(cur))
            spin_until(ex, lambda: bool(probe.got['cmd']), 0.3)
        assert probe.got['cmd'], 'no cmd_vel'
        g = conv.geometry_from_msg(probe.got['geometry'][-1])
        assert g.h_valid, g.reason
        # the geometry carries the stamp of its source image (newer matches may be in flight)
        same = [m for m in probe.got['matches']
                if conv.stamp_to_sec(m.header.stamp) == pytest.approx(g.stamp, abs=1e-9)]
        assert same, 'no matches message with the geometry stamp'
        c, t, _ = conv.matches_from_msg(same[-1])
        assert c.shape[0] >= 30
        assert g.n_matches == c.shape[0]
    finally:
        teardown(ex, matcher, estimator, controller, probe.node)


def test_bad_image_is_counted_not_fatal(ctx):
    ex, matcher, estimator, controller, probe = make_pipeline(ctx)
    try:
        bad = probe.image(textured())
        bad.encoding = 'yuv422_weird'
        short = probe.image(textured())
        short.step = short.step + 4  # step mismatch with the data size
        empty = Image(encoding='rgb8')
        for msg in (bad, short, empty):
            probe.image_pub.publish(msg)
            spin_until(ex, lambda: False, 0.3)
        assert matcher.diag.counters.get('rejected_images', 0) == 3
        assert not probe.got['matches']
        st = matcher.diag.status()
        assert any(kv.key == 'rejected_images' and kv.value == '3' for kv in st.values)
        # still alive: a good image (no target yet) gives an empty matches cloud
        probe.image_pub.publish(probe.image(textured()))
        assert spin_until(ex, lambda: bool(probe.got['matches']), 3.0)
        assert probe.got['matches'][-1].width == 0
    finally:
        teardown(ex, matcher, estimator, controller, probe.node)


def test_controller_zero_when_geometry_stops(ctx):
    # ORB: on one executor the matcher's callbacks pace everything, and SIFT on a loaded
    # machine (0.5-1 s a frame) answers slower than the 0.5 s watchdog even while images
    # flow; this test is of the watchdog, which needs geometry faster than its timeout
    ex, matcher, estimator, controller, probe = make_pipeline(ctx, detector='orb')
    try:
        tgt, cur = plane_pair()
        matcher.matcher.set_target(tgt, True)
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            probe.image_pub.publish(probe.image(cur))
            spin_until(ex, lambda: False, 0.1)
        assert probe.got['cmd'], 'no cmd_vel while images flow'
        # frames still in flight (a loaded machine) may be answered first; then the watchdog
        assert spin_until(ex, lambda: controller.stale, 5.0), 'the watchdog never fired'
        n_stale = len(probe.got['cmd'])
        spin_until(ex, lambda: len(probe.got['cmd']) > n_stale, 1.0)
        t, last = probe.got['cmd'][-1]
        assert last.linear.x == 0.0 and last.angular.z == 0.0
        assert controller.diag.counters.get('watchdog_stops') == 1
        assert controller.stale
        # geometry back: the servo resumes
        probe.image_pub.publish(probe.image(cur))
        assert spin_until(ex, lambda: not controller.stale, 3.0)
    finally:
        teardown(ex, matcher, estimator, controller, probe.node)


def test_parameter_ranges_and_cross_field_validation(ctx):
    controller = ControllerNode(context=ctx)
    try:
        ok = controller.set_parameters([Parameter('controller.k_c', value=0.8)])[0]
        assert ok.successful
        out_of_range = controller.set_parameters([Parameter('controller.k_c', value=50.0)])[0]
        assert not out_of_range.successful
        bad_policy = controller.set_parameters([Parameter('policy.name', value='nope')])[0]
        assert not bad_policy.successful and 'policy' in bad_policy.reason
        assert controller.get_parameter('controller.k_c').value == 0.8
    finally:
        controller.destroy_node()


def test_stamped_cmd_vel_carries_the_image_stamp(ctx):
    from geometry_msgs.msg import TwistStamped
    from twoview_servo_ros.core.geometry_types import TwoViewGeometry
    controller = ControllerNode(context=ctx, parameter_overrides=[
        Parameter('use_stamped', value=True)])
    probe = rclpy.create_node('stamped_probe', context=ctx)
    got = []
    probe.create_subscription(TwistStamped, 'cmd_vel', got.append, 10)
    pub = probe.create_publisher(Float64MultiArray, 'two_view/geometry', 10)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(controller)
    ex.add_node(probe)
    try:
        g = TwoViewGeometry(stamp=12.5, n_matches=0, reason='test: no model')
        end = time.monotonic() + 5.0
        while not got and time.monotonic() < end:
            pub.publish(conv.geometry_to_msg(g))
            spin_until(ex, lambda: bool(got), 0.2)
        assert got, 'no TwistStamped'
        assert conv.stamp_to_sec(got[0].header.stamp) == pytest.approx(12.5)
        assert got[0].twist.linear.x == 0.0  # idle until `start`
    finally:
        teardown(ex, controller, probe)


def matcher_with_probe(ctx, overrides=()):
    """A matcher node and a probe on one executor."""
    matcher = MatcherNode(context=ctx, parameter_overrides=list(overrides))
    probe = Probe(ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(matcher)
    ex.add_node(probe.node)
    return ex, matcher, probe


def target_file(tmp_path):
    """The plane pair's target written as a PNG: (its path, the current image)."""
    tgt, cur = plane_pair()
    path = tmp_path / 'target.png'
    cv2.imwrite(str(path), cv2.cvtColor(tgt, cv2.COLOR_RGB2BGR))
    return path, cur


def test_matcher_keeps_only_the_newest_frame(ctx):
    """Drop-oldest: a burst of frames while the matcher is busy leaves only the last one."""
    ex, matcher, probe = matcher_with_probe(ctx)
    try:
        assert spin_until(ex, lambda: probe.image_pub.get_subscription_count() > 0, 5.0)
        stamps = []
        for k in range(5):  # published without spinning: the matcher is "busy"
            msg = probe.image(textured())
            msg.header.stamp = conv.sec_to_stamp(100.0 + k)
            stamps.append(100.0 + k)
            probe.image_pub.publish(msg)
        time.sleep(0.5)
        spin_until(ex, lambda: False, 1.0)
        got = [conv.stamp_to_sec(m.header.stamp) for m in probe.got['matches']]
        assert got == [stamps[-1]]
    finally:
        teardown(ex, matcher, probe.node)


def test_matcher_tracks_a_sequence_and_detects_when_time_goes_back(ctx, tmp_path):
    """Frames in stamp order are tracked from the last detection; a frame older than the
    last one (a bag played again) is not the same sequence, so it is detected afresh."""
    path, cur = target_file(tmp_path)
    ex, matcher, probe = matcher_with_probe(ctx, [Parameter('target_image_path', value=str(path))])
    try:
        assert spin_until(ex, lambda: probe.image_pub.get_subscription_count() > 0, 5.0)
        tracked = []
        for k, t in enumerate((10.0, 10.1, 10.2, 5.0, 5.1)):
            msg = probe.image(np.roll(cur, 2 * k, axis=1))
            msg.header.stamp = conv.sec_to_stamp(t)
            probe.image_pub.publish(msg)
            assert spin_until(ex, lambda: len(probe.got['matches']) == k + 1, 5.0), k
            tracked.append(matcher.diag.counters.get('tracked_images', 0))
        assert tracked == [0, 1, 2, 2, 3], tracked
        assert probe.got['matches'][-1].width > 30
    finally:
        teardown(ex, matcher, probe.node)


def test_target_from_file_and_capture_service(ctx, tmp_path):
    from std_srvs.srv import Trigger
    path, cur = target_file(tmp_path)
    ex, matcher, probe = matcher_with_probe(ctx, [Parameter('target_image_path', value=str(path))])
    cli = probe.node.create_client(Trigger, 'capture_target')
    try:
        assert matcher.matcher.has_target
        assert matcher.diag.values['target_source'].startswith('file')
        # teach by showing: the newest current image becomes the target
        assert spin_until(ex, lambda: cli.service_is_ready(), 5.0)
        msg = probe.image(cur)
        msg.header.stamp = conv.sec_to_stamp(42.0)
        probe.image_pub.publish(msg)
        assert spin_until(ex, lambda: matcher.last_image is not None, 3.0)
        fut = cli.call_async(Trigger.Request())
        assert spin_until(ex, fut.done, 5.0)
        res = fut.result()
        ok, reply = trigger_reply('capture_target', res)  # the JSON sim_run reads
        assert ok and reply['image_stamp_s'] == 42.0 and reply['features'] > 0, reply
        assert reply['text'].startswith('target from image stamp 42.000000000'), reply
        assert matcher.diag.values['target_source'] == 'capture_target'
    finally:
        teardown(ex, matcher, probe.node)


def test_bad_target_file_keeps_waiting(ctx, tmp_path):
    matcher = MatcherNode(context=ctx, parameter_overrides=[
        Parameter('target_image_path', value=str(tmp_path / 'missing.png'))])
    try:
        assert not matcher.matcher.has_target
        assert matcher.diag.counters['target_file_errors'] == 1
        assert matcher.diag.level == matcher.diag.WARN
    finally:
        matcher.destroy_node()


def test_controller_publishes_zero_on_shutdown(ctx):
    controller = ControllerNode(context=ctx)
    probe = Probe(ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(controller)
    ex.add_node(probe.node)
    try:
        assert spin_until(ex, lambda: controller.cmd_pub.get_subscription_count() > 0, 5.0)
        assert not probe.got['cmd']
        ex.remove_node(controller)
        controller.destroy_node()
        assert spin_until(ex, lambda: bool(probe.got['cmd']), 3.0), 'no final cmd_vel'
        last = probe.got['cmd'][-1][1]
        assert last.linear.x == 0.0 and last.angular.z == 0.0
    finally:
        ex.remove_node(probe.node)
        probe.node.destroy_node()
        ex.shutdown()


LOST_TARGET_DOMAIN_ID = 162


def test_lost_target_stops_reports_and_resumes():
    """Images that match nothing (a blank, uniformly grey view) while the servo drives: the
    controller commands zero at once (no valid model), says why on servo/state and in its
    diagnostics, and drives again when the target is back in view."""
    c = Context()
    rclpy.init(context=c, domain_id=LOST_TARGET_DOMAIN_ID)
    ex, matcher, estimator, controller, probe = make_pipeline(c)
    states = []  # (arrival, state)
    wire = []  # (layout version, number of values) of each servo/state message

    def on_state(m):
        wire.append((m.data[0], len(m.data)))
        states.append((time.monotonic(), conv.state_from_msg(m)))

    probe.node.create_subscription(Float64MultiArray, 'servo/state', on_state, 100)
    grey = np.full((480, 640, 3), 128, np.uint8)

    def feed(img, cond, timeout_s):
        """Images at about 10 Hz until cond() holds; the stamp of the first one."""
        first = None
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            msg = probe.image(img)
            first = conv.stamp_to_sec(msg.header.stamp) if first is None else first
            probe.image_pub.publish(msg)
            spin_until(ex, lambda: False, 0.1)
            if cond(first):
                return first
        pytest.fail(f'timed out after {timeout_s:g} s')

    def moving(_):
        return bool(probe.got['cmd']) and (probe.got['cmd'][-1][1].linear.x != 0.0
                                           or probe.got['cmd'][-1][1].angular.z != 0.0)

    def answered(stamp):
        return any(s['stamp'] >= stamp for _, s in states)

    try:
        tgt, cur = plane_pair()
        matcher.matcher.set_target(tgt, True)
        # moving, and a servo/state heard (its subscription may match after cmd_vel's)
        feed(cur, lambda s: moving(s) and bool(states), 15.0)
        assert states[-1][1]['delta'] >= 0, states[-1]
        # the current layout, with the end phase's estimates (NaN until it has learnt)
        assert set(wire) == {(layouts.SERVO_STATE_LAYOUT_VERSION, layouts.SERVO_STATE_LEN)}
        assert all(math.isnan(s['d_over_nz_est']) or s['d_over_nz_est'] < 0 for _, s in states)
        # the target leaves the view
        lost = feed(grey, answered, 10.0)
        t_first, first = next((t, s) for t, s in states if s['stamp'] >= lost)
        assert first['v'] == 0.0 and first['w'] == 0.0
        assert first['delta'] == -1 and first['phase'] == 'stopped'
        assert 'too few matches' in first['reason'], first['reason']
        # it stays stopped while the view stays blank, and the diagnostics say why
        t_end = time.monotonic() + 1.0
        feed(grey, lambda _: time.monotonic() > t_end, 5.0)
        spin_until(ex, lambda: False, 0.3)
        blank = [s for _, s in states if s['stamp'] >= lost]
        assert len(blank) >= 3
        assert all(s['v'] == 0.0 and s['w'] == 0.0 and s['delta'] == -1 for s in blank)
        cmds = [m for t, m in probe.got['cmd'] if t >= t_first]
        assert cmds and all(m.linear.x == 0.0 and m.angular.z == 0.0 for m in cmds)
        assert controller.diag.level == controller.diag.WARN
        assert 'too few matches' in controller.diag.message, controller.diag.message
        # the target is back: it drives again and the report clears (servo/state is its own
        # topic: the state of the frame that moved it may arrive after the cmd_vel)
        feed(cur, lambda s: moving(s) and states[-1][1]['delta'] >= 0, 15.0)
        back = states[-1][1]
        assert back['delta'] >= 0 and (back['v'] != 0.0 or back['w'] != 0.0), back
        assert 'no valid model' not in back['reason']
        assert controller.diag.level == controller.diag.OK, controller.diag.message
    finally:
        teardown(ex, matcher, estimator, controller, probe.node)
        rclpy.try_shutdown(context=c)
