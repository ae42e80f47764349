"""A camera_info the nodes cannot use: refused by name, the robot stopped, nothing crashes.

The estimator and the controller in one process on a private Context, fed by a probe: a
camera_info with an unknown distortion model (or a wrong coefficient count) must give the
estimator's diagnostics ERROR and invalid geometry naming it, and the controller must
command zero, end ``bad_camera`` on servo/state and refuse the start service until a usable
camera_info arrives. A good lens in camera_info, changing mid-run, applies from the next
frame.
"""
import time

import numpy as np
import pytest

import rclpy
from geometry_msgs.msg import Twist
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, PointCloud2
from std_msgs.msg import Float64MultiArray, Header
from std_srvs.srv import Trigger

from twoview_servo_ros.core.camera import PinholeCamera
from twoview_servo_ros.core.frames import Pose2D
from twoview_servo_ros.core.lens import Lens
from twoview_servo_ros.core.synthetic import make_scene
from twoview_servo_ros.nodes import conversions as conv
from twoview_servo_ros.nodes.common import latest_only_qos
from twoview_servo_ros.nodes.controller_node import ControllerNode
from twoview_servo_ros.nodes.estimator_node import EstimatorNode

pytestmark = pytest.mark.ros

DOMAIN_ID = 228
CAM = PinholeCamera.from_fov(60.0, 640, 480)


@pytest.fixture
def ctx(ros_context):
    return ros_context(DOMAIN_ID)


def _spin(ex, cond, timeout_s):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.02)
        if cond():
            return True
    return False


def _matches():
    pts = make_scene('mixed', 0)
    cur, vc = CAM.project(pts, Pose2D(-0.5, -4.0, 0.05))
    tgt, vt = CAM.project(pts, Pose2D(0.0, 0.0, 0.0))
    ok = vc & vt
    return cur[ok].astype(np.float32), tgt[ok].astype(np.float32)


class Graph:
    def __init__(self, ctx):
        cam = [Parameter(f'camera.{k}', value=getattr(CAM, k))
               for k in ('alpha_x', 'alpha_y', 'cx', 'cy', 'width', 'height')]
        self.est = EstimatorNode(context=ctx, parameter_overrides=cam)
        self.ctl = ControllerNode(context=ctx, parameter_overrides=[
            Parameter('autostart', value=True), Parameter('camera.alpha_x', value=CAM.alpha_x)])
        self.probe = rclpy.create_node('camera_info_probe', context=ctx)
        self.got = {'geometry': [], 'cmd': [], 'state': []}
        p = self.probe
        p.create_subscription(Float64MultiArray, 'two_view/geometry',
                              lambda m: self.got['geometry'].append(m), 10)
        p.create_subscription(Twist, 'cmd_vel', lambda m: self.got['cmd'].append(m), 10)
        p.create_subscription(Float64MultiArray, 'servo/state',
                              lambda m: self.got['state'].append(m), 10)
        self.matches_pub = p.create_publisher(PointCloud2, 'two_view/matches',
                                              latest_only_qos())
        self.info_pub = p.create_publisher(CameraInfo, 'camera/camera_info', latest_only_qos())
        self.start = p.create_client(Trigger, 'start')
        self.ex = SingleThreadedExecutor(context=ctx)
        for n in (self.est, self.ctl, self.probe):
            self.ex.add_node(n)
        self.cur, self.tgt = _matches()
        self.k = 0

    def frame(self):
        h = Header(frame_id='cam')
        h.stamp = self.probe.get_clock().now().to_msg()
        self.k += 1
        n = len(self.got['geometry'])
        self.matches_pub.publish(conv.matches_to_msg(h, self.cur, self.tgt))
        assert _spin(self.ex, lambda: len(self.got['geometry']) > n, 5.0), 'no geometry'
        return conv.geometry_from_msg(self.got['geometry'][-1])

    def info(self, model, d):
        msg = conv.camera_to_camera_info(CAM, Header(frame_id='cam'))
        msg.distortion_model = model
        msg.d = [float(v) for v in d]
        self.info_pub.publish(msg)
        _spin(self.ex, lambda: False, 0.3)

    def close(self):
        for n in (self.est, self.ctl, self.probe):
            self.ex.remove_node(n)
            n.destroy_node()
        self.ex.shutdown()


@pytest.mark.parametrize('model,d,words', [
    ('fisheye', [0.1, 0.0, 0.0, 0.0], "unknown distortion_model 'fisheye'"),
    ('plumb_bob', [-0.2, 0.05, 0.0], 'takes 5 coefficients'),
])
def test_a_bad_camera_info_is_refused_and_the_robot_stops(ctx, model, d, words):
    g = Graph(ctx)
    try:
        for _ in range(5):
            assert g.frame().h_valid  # servoing on the parameters' pinhole
        assert _spin(g.ex, lambda: any(m.linear.x != 0.0 for m in g.got['cmd']), 3.0)
        g.info(model, d)
        geo = g.frame()
        assert not (geo.f_valid or geo.h_valid) and words in geo.reason
        st = g.est.diag.status()
        assert st.level == st.ERROR and words in st.message
        # the controller: zero at once, the run ended bad_camera, said on servo/state
        assert g.ctl.loop.end_reason == 'bad_camera'
        last = g.got['cmd'][-1]
        assert last.linear.x == 0.0 and last.angular.z == 0.0
        states = [conv.state_from_msg(m) for m in g.got['state']]
        assert states[-1]['end_reason'] == 'bad_camera'
        assert g.ctl.diag.status().level == st.ERROR
        # and it stays stopped: later frames are answered with zero, start is refused
        g.frame()
        assert _spin(g.ex, lambda: False, 0.3) is False
        assert g.got['cmd'][-1].linear.x == 0.0
        fut = g.start.call_async(Trigger.Request())
        assert _spin(g.ex, fut.done, 3.0)
        assert not fut.result().success and words in fut.result().message
        # a usable camera_info again: the estimator answers, the start service starts
        g.info('plumb_bob', [0.0] * 5)
        assert g.frame().h_valid
        fut = g.start.call_async(Trigger.Request())
        assert _spin(g.ex, fut.done, 3.0) and fut.result().success
    finally:
        g.close()


def test_a_lens_in_camera_info_applies_from_the_next_frame(ctx):
    """The same raw points read through a barrel lens give another geometry: the lens of
    the newest camera_info is the one in force."""
    g = Graph(ctx)
    try:
        before = g.frame()
        g.info('plumb_bob', [-0.25, 0.07, 0.0, 0.0, 0.0])
        assert g.est.lens == Lens('plumb_bob', (-0.25, 0.07, 0.0, 0.0, 0.0))
        after = g.frame()
        assert before.h_valid and after.h_valid
        assert abs(after.H[0, 2] - before.H[0, 2]) > 1.0
        assert g.est.diag.status().level == g.est.diag.status().OK
    finally:
        g.close()
