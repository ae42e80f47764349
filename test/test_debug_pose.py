"""The debug image (two_view/debug_image) and the pose topics (servo/pose, servo/goal).

In one process on a private Context, as test_nodes_inprocess: the debug image arrives at
the right size while subscribed and is not drawn (its inputs not even subscribed) while no
one listens, at most ``debug_image_max_hz`` a second of image time; servo/pose is the
controller's own estimate (an independent ServoLoop fed the same geometry agrees).
"""
import math
import time

import numpy as np
import pytest

from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image
from std_msgs.msg import Header

from test_nodes_inprocess import CAM, Probe, plane_pair, spin_until
from twoview_servo_ros.core import params
from twoview_servo_ros.core.camera import PinholeCamera
from twoview_servo_ros.core.debug_view import COLOURS, draw_debug_image
from twoview_servo_ros.core.estimation import TwoViewEstimator
from twoview_servo_ros.core.servo import ServoLoop
from twoview_servo_ros.nodes import conversions as conv
from twoview_servo_ros.nodes.common import transient_local_qos
from twoview_servo_ros.nodes.controller_node import ControllerNode
from twoview_servo_ros.nodes.estimator_node import EstimatorNode
from twoview_servo_ros.nodes.matcher_node import MatcherNode

DOMAIN_ID = 226


@pytest.fixture
def ctx(ros_context):
    return ros_context(DOMAIN_ID)


def pipeline(ctx, debug_hz=2.0):
    cam = [Parameter(f'camera.{k}', value=getattr(CAM, k))
           for k in ('alpha_x', 'alpha_y', 'cx', 'cy', 'width', 'height')]
    nodes = [MatcherNode(context=ctx),
             EstimatorNode(context=ctx, parameter_overrides=cam + [
                 Parameter('debug_image_max_hz', value=debug_hz)]),
             ControllerNode(context=ctx, parameter_overrides=[
                 Parameter('autostart', value=True),
                 Parameter('watchdog_timeout_s', value=60.0),  # no halts between frames
                 Parameter('camera.alpha_x', value=CAM.alpha_x)])]
    probe = Probe(ctx)
    ex = SingleThreadedExecutor(context=ctx)
    for n in nodes + [probe.node]:
        ex.add_node(n)
    return ex, nodes, probe


def close(ex, nodes):
    for n in nodes:
        ex.remove_node(n)
        n.destroy_node()
    ex.shutdown()


def frame(probe, ex, img, t):
    """Publish one image stamped ``t`` and wait for its geometry."""
    n = len(probe.got['geometry'])
    h = Header(frame_id='cam', stamp=conv.sec_to_stamp(t))
    probe.image_pub.publish(conv.array_to_image_msg(img, 'rgb8', h))
    return spin_until(ex, lambda: len(probe.got['geometry']) > n, 3.0)


def test_draw_debug_image_pure():
    tgt, cur = plane_pair()
    est = TwoViewEstimator(CAM)
    from twoview_servo_ros.core.features import FeatureMatcher
    fm = FeatureMatcher()
    fm.set_target(tgt, True)
    m = fm.match(cur, True)
    g = est(m.current_px, m.target_px, 1.0)
    assert g.h_valid and g.h_inlier_mask is not None and g.h_inlier_mask.sum() == g.h_inliers
    out = draw_debug_image(cur, tgt, m.current_px, m.target_px, g, CAM, 1, 'final')
    assert out.shape == (480, 1280, 3) and out.dtype == np.uint8
    # H inliers are drawn in their colour (both F and H when F also holds them)
    cols = {tuple(c) for c in out.reshape(-1, 3)[::7]}
    assert COLOURS['h'] in cols or COLOURS['both'] in cols
    # a smaller target is scaled to the current image's size; grey input works
    small = draw_debug_image(cur[..., 0], tgt[::2, ::2], m.current_px, m.target_px / 2, None,
                             PinholeCamera.from_fov(60.0, 640, 480))
    assert small.shape == (480, 1280, 3)


@pytest.mark.ros
def test_debug_image_only_while_subscribed_at_size_and_rate(ctx):
    ex, nodes, probe = pipeline(ctx, debug_hz=2.0)
    matcher, estimator, _ = nodes
    try:
        tgt, cur = plane_pair()
        probe.target_pub.publish(probe.image(tgt))
        assert spin_until(ex, lambda: matcher.matcher.has_target, 5.0)
        for k in range(3):
            assert frame(probe, ex, cur, 10.0 + 0.1 * k)
        assert estimator.debug.drawn == 0 and not estimator.debug.subs  # nobody listens
        got = []
        sub = probe.node.create_subscription(Image, 'two_view/debug_image', got.append, 10)
        t = 20.0
        end = time.monotonic() + 10.0
        while not got and time.monotonic() < end:  # discovery, then the inputs' subscription
            frame(probe, ex, cur, t)
            spin_until(ex, lambda: bool(got), 0.2)
            t += 1.0
        assert got, 'no debug image while subscribed'
        img = got[-1]
        assert (img.height, img.width, img.encoding) == (480, 1280, 'rgb8')
        # rate: frames 0.1 s apart of image time, at most 2 a second of it
        n0 = estimator.debug.drawn
        for k in range(1, 11):
            assert frame(probe, ex, cur, t + 0.1 * k)
        assert 1 <= estimator.debug.drawn - n0 <= 2
        # nobody listens again: the inputs are unsubscribed and nothing is drawn
        probe.node.destroy_subscription(sub)
        t += 5.0
        end = time.monotonic() + 10.0
        while estimator.debug.subs and time.monotonic() < end:
            frame(probe, ex, cur, t)
            t += 1.0
        assert not estimator.debug.subs
        n1 = estimator.debug.drawn
        for k in range(3):
            assert frame(probe, ex, cur, t + k)
        assert estimator.debug.drawn == n1
    finally:
        close(ex, nodes + [probe.node])


@pytest.mark.ros
def test_pose_topic_is_the_controllers_estimate(ctx):
    ex, nodes, probe = pipeline(ctx)
    matcher, _, controller = nodes
    poses, goals = [], []
    probe.node.create_subscription(PoseStamped, 'servo/pose', poses.append, 100)
    probe.node.create_subscription(PoseStamped, 'servo/goal', goals.append,
                                   transient_local_qos())
    try:
        tgt, cur = plane_pair()
        matcher.matcher.set_target(tgt, True)
        for k in range(12):
            assert frame(probe, ex, cur, 5.0 + 0.1 * k)
        n = -1
        while n != len(poses):  # until every frame in flight is answered
            n = len(poses)
            spin_until(ex, lambda: False, 0.5)
        assert len(poses) == controller.diag.counters['geometry']  # one per frame
        assert len(poses) >= 10 and goals
        assert goals[-1].header.frame_id == 'target'
        assert conv.pose_from_msg(goals[-1]) == pytest.approx((0.0, 0.0, 0.0))
        # the controller's estimate now is its newest pose message
        last = conv.pose_from_msg(poses[-1])
        assert poses[-1].header.frame_id == 'target'
        assert last == pytest.approx(controller.loop.pose_estimate(), abs=1e-9)
        # an independent ServoLoop on the same geometry gives the same pose per stamp
        flat = params.all_defaults(['controller', 'policy'])
        cfg = params.configs_from_flat(flat)
        loop = ServoLoop(cfg['controller'], cfg['policy'], CAM.alpha_x)
        loop.start()
        expect = {}
        for msg in probe.got['geometry']:
            g = conv.geometry_from_msg(msg)
            loop.step(g)
            if loop.pose_estimate() is not None:
                expect[round(g.stamp, 6)] = loop.pose_estimate()
        for p in poses:
            x, z, phi = conv.pose_from_msg(p)
            ex_pose = expect[round(conv.stamp_to_sec(p.header.stamp), 6)]
            assert (x, z) == pytest.approx(ex_pose[:2], abs=1e-6)
            assert math.isclose(phi, ex_pose[2], abs_tol=1e-6)
        # the plane 8 m ahead seen from 1 m back, 0.3 m aside: the estimate is near that
        # (scaled by the configured d_over_nz, so only its sign and rough size are checked)
        assert last[1] < 0
    finally:
        close(ex, nodes + [probe.node])
