"""Fuzzing of every node message handler (hypothesis, 1000 cases each).

Each handler is called directly with hand-built, mostly malformed messages: wrong or unknown
encodings, step and size mismatches, zero and huge dimensions, zeros and NaN in CameraInfo,
matches with wrong fields or counts, geometry with NaN, inf or a wrong length. No handler may
raise; every input is either processed or rejected and counted in the node's diagnostics.
"""
import math
import os

import numpy as np
import pytest

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

import rclpy  # noqa: E402
from geometry_msgs.msg import Twist  # noqa: E402
from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402
from rclpy.context import Context  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image, PointCloud2, PointField  # noqa: E402
from std_msgs.msg import Float64MultiArray, MultiArrayDimension  # noqa: E402

from twoview_servo_ros.wire import layouts  # noqa: E402
from twoview_servo_ros.nodes.controller_node import ControllerNode  # noqa: E402
from twoview_servo_ros.nodes.estimator_node import EstimatorNode  # noqa: E402
from twoview_servo_ros.nodes.matcher_node import MatcherNode  # noqa: E402

pytestmark = pytest.mark.ros

DOMAIN_ID = 121
N = 1000
FUZZ = settings(max_examples=N, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.function_scoped_fixture])
ENCODINGS = ['rgb8', 'bgr8', 'mono8', 'rgba8', 'bgra8', 'mono16', 'yuv422', '', 'RGB8',
             '32FC1', 'bayer_rggb8', '\x00', 'rgb8 ']
floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


@pytest.fixture(scope='module')
def ctx():
    c = Context()
    rclpy.init(context=c, domain_id=DOMAIN_ID)
    yield c
    rclpy.shutdown(context=c)


def _counted(node, before: dict) -> int:
    return sum(node.diag.counters.values()) - sum(before.values())


@st.composite
def images(draw):
    enc = draw(st.sampled_from(ENCODINGS))
    h = draw(st.one_of(st.integers(0, 64), st.sampled_from([2 ** 31 - 1, 100000, 2 ** 32 - 1])))
    w = draw(st.one_of(st.integers(0, 64), st.sampled_from([2 ** 31 - 1, 100000])))
    step = draw(st.one_of(st.integers(0, 300), st.sampled_from([2 ** 32 - 1])))
    n = draw(st.integers(0, 4096))
    msg = Image(height=h, width=w, encoding=enc, step=step, is_bigendian=draw(st.integers(0, 1)))
    msg.data = bytes(draw(st.binary(min_size=min(n, 64), max_size=min(n, 64)))) * (n // 64 + 1)
    return msg


def test_image_handler_fuzz(ctx):
    node = MatcherNode(context=ctx)
    try:
        import cv2
        rng = np.random.default_rng(0)
        target = np.full((120, 160, 3), 128, np.uint8)
        for _ in range(60):  # textured target so the match path runs on decodable images
            c = tuple(int(x) for x in rng.integers(0, 160, 2))
            cv2.circle(target, c, int(rng.integers(2, 12)), tuple(int(x) for x in
                       rng.integers(0, 255, 3)), -1)
        node.matcher.set_target(target, True)

        @FUZZ
        @given(msg=images())
        def run(msg):
            before = dict(node.diag.counters)
            node._on_image(msg)  # must not raise
            assert _counted(node, before) >= 1  # processed or rejected: always counted

        run()
        assert node.diag.counters.get('rejected_images', 0) > 0.5 * N
    finally:
        node.destroy_node()


@st.composite
def infos(draw):
    k = draw(st.lists(st.one_of(floats, st.just(0.0)), min_size=9, max_size=9))
    if draw(st.booleans()):
        k = [draw(st.floats(-1e4, 1e4)), 0.0, draw(st.floats(-1e4, 1e4)), 0.0,
             draw(st.floats(-1e4, 1e4)), draw(st.floats(-1e4, 1e4)), 0.0, 0.0, 1.0]
    return CameraInfo(width=draw(st.integers(0, 10000)), height=draw(st.integers(0, 10000)),
                      k=k)


@st.composite
def clouds(draw):
    names = draw(st.lists(st.sampled_from(['u_cur', 'v_cur', 'u_tgt', 'v_tgt', 'score', 'x',
                                           '']), min_size=0, max_size=6))
    fields = [PointField(name=nm, offset=draw(st.integers(0, 40)),
                         datatype=draw(st.sampled_from([1, 2, 4, 7, 8, 9])), count=1)
              for nm in names]
    width = draw(st.integers(0, 200))
    step = draw(st.sampled_from([0, 4, 16, 20, 24, 1000]))
    n = draw(st.integers(0, 5000))
    data = np.frombuffer(np.random.default_rng(n).standard_normal(n // 4 + 1).astype(
        np.float32).tobytes()[:n], np.uint8).tobytes()
    if draw(st.booleans()) and width:  # a well-formed cloud, possibly with NaN rows
        cur = np.random.default_rng(width).uniform(0, 640, (width, 2)).astype(np.float32)
        data, specs = layouts.matches_to_cloud_bytes(cur, cur + 1.0, np.ones(width, np.float32))
        if draw(st.booleans()):  # a NaN row the encoder would refuse: patch the bytes
            data = np.float32(np.nan).tobytes() + bytes(data)[4:]
        fields = [PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
                  for f in specs]
        step = layouts.MATCHES_POINT_STEP
    return PointCloud2(height=draw(st.integers(0, 2)), width=width, fields=fields,
                       point_step=step, row_step=step * width, data=data,
                       is_bigendian=draw(st.booleans()), is_dense=True)


def test_estimator_handlers_fuzz(ctx):
    node = EstimatorNode(context=ctx)
    try:
        @FUZZ
        @given(msg=clouds())
        def run_matches(msg):
            before = dict(node.diag.counters)
            node._on_matches(msg)
            assert _counted(node, before) >= 1

        @FUZZ
        @given(msg=infos())
        def run_info(msg):
            node._on_info(msg)
            cam = node.camera
            assert math.isfinite(cam.alpha_x) and cam.alpha_x > 0

        run_matches()
        run_info()
        assert node.diag.counters.get('rejected_matches', 0) > 0
        assert node.diag.counters.get('rejected_camera_info', 0) > 0
    finally:
        node.destroy_node()


@st.composite
def geometries(draw):
    n = draw(st.sampled_from([0, 1, 10, len(layouts.GEOMETRY_FIELDS) - 1,
                              len(layouts.GEOMETRY_FIELDS), len(layouts.GEOMETRY_FIELDS) + 1]))
    if n == len(layouts.GEOMETRY_FIELDS) and draw(st.booleans()):
        a = np.zeros(n)
        a[0] = layouts.GEOMETRY_LAYOUT_VERSION
        a[1:] = draw(st.lists(floats, min_size=n - 1, max_size=n - 1))
    else:
        a = np.array(draw(st.lists(floats, min_size=n, max_size=n)), float)
    msg = Float64MultiArray()
    msg.data = a.tolist()
    if draw(st.booleans()):
        msg.layout.dim = [MultiArrayDimension(label='x', size=n, stride=n)]
    return msg


def test_controller_handlers_fuzz(ctx):
    node = ControllerNode(context=ctx, parameter_overrides=[
        rclpy.parameter.Parameter('autostart', value=True)])
    sent = []
    node.cmd_pub.publish = lambda m: sent.append(m)  # observe every command
    try:
        @FUZZ
        @given(msg=geometries())
        def run(msg):
            before = dict(node.diag.counters)
            node._on_geometry(msg)
            assert _counted(node, before) >= 1

        @FUZZ
        @given(msg=infos())
        def run_info(msg):
            node._on_info(msg)
            assert math.isfinite(node.alpha_x) and node.alpha_x > 0

        run()
        run_info()
        assert node.diag.counters.get('rejected_geometry', 0) > 0
        lim = node.limits
        for m in sent:  # never a non-finite or out-of-limits command
            assert isinstance(m, Twist)
            assert math.isfinite(m.linear.x) and abs(m.linear.x) <= lim.v_max
            assert math.isfinite(m.angular.z) and abs(m.angular.z) <= lim.w_max
    finally:
        node.destroy_node()
