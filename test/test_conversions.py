"""rclpy message conversions with hand-built messages (no rclpy.init, no DDS)."""
from __future__ import annotations

import array

import numpy as np
import pytest


from builtin_interfaces.msg import Time  # noqa: E402
from geometry_msgs.msg import Twist, TwistStamped  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image, PointCloud2, PointField  # noqa: E402
from std_msgs.msg import Float64MultiArray, Header, MultiArrayDimension  # noqa: E402

from twoview_servo_ros.wire import layouts
from twoview_servo_ros.core.camera import PinholeCamera  # noqa: E402
from twoview_servo_ros.core.geometry_types import TwoViewGeometry  # noqa: E402
from twoview_servo_ros.nodes import conversions as C  # noqa: E402


def header(sec: int = 12, nsec: int = 500, frame: str = 'camera_optical') -> Header:
    return Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame)


@pytest.mark.parametrize('encoding,shape,dtype', [
    ('rgb8', (4, 5, 3), np.uint8), ('bgr8', (4, 5, 3), np.uint8), ('mono8', (4, 5), np.uint8),
    ('rgba8', (3, 2, 4), np.uint8), ('mono16', (4, 5), np.uint16),
])
def test_image_round_trip(encoding: str, shape: tuple, dtype: type) -> None:
    arr = np.random.default_rng(1).integers(0, 250, shape).astype(dtype)
    msg = C.array_to_image_msg(arr, encoding, header())
    assert isinstance(msg, Image) and msg.encoding == encoding
    assert msg.header.stamp.sec == 12 and msg.header.frame_id == 'camera_optical'
    assert msg.step == shape[1] * arr.itemsize * (shape[2] if len(shape) == 3 else 1)
    back = C.image_msg_to_array(msg)
    assert back.shape == shape and np.array_equal(back, arr)
    assert np.shares_memory(back, np.frombuffer(msg.data, np.uint8))  # a view, not a copy


def test_hand_built_padded_image() -> None:
    rows = [bytes([r, r, r, 10 + r, 10 + r, 10 + r]) + b'\x00\x00' for r in range(3)]
    msg = Image(height=3, width=2, encoding='rgb8', step=8, is_bigendian=0)
    msg.data = b''.join(rows)
    arr = C.image_msg_to_array(msg)
    assert arr.shape == (3, 2, 3) and arr[2, 1].tolist() == [12, 12, 12]
    msg.step = 5
    with pytest.raises(ValueError, match='step 5 is less than width 2 x 3'):
        C.image_msg_to_array(msg)
    msg.step, msg.encoding = 8, 'yuv422'
    with pytest.raises(ValueError, match='unsupported image encoding'):
        C.image_msg_to_array(msg)


def test_big_endian_mono16_image() -> None:
    msg = Image(height=1, width=2, encoding='mono16', step=4, is_bigendian=1)
    msg.data = bytes([0x01, 0x02, 0x03, 0x04])
    assert C.image_msg_to_array(msg).tolist() == [[0x0102, 0x0304]]


def test_camera_info_round_trip_and_uncalibrated() -> None:
    cam = PinholeCamera(525.0, 520.0, 319.5, 239.5, 640, 480)
    msg = C.camera_to_camera_info(cam, header())
    assert isinstance(msg, CameraInfo) and msg.distortion_model == 'plumb_bob'
    assert list(msg.d) == [0.0] * 5 and msg.p[3] == 0.0 and msg.p[0] == 525.0
    assert C.camera_info_to_camera(msg) == cam
    blank = CameraInfo(width=640, height=480)
    with pytest.raises(ValueError, match='all zeros'):
        C.camera_info_to_camera(blank)


def geometry(valid: bool = True) -> TwoViewGeometry:
    H = np.eye(3)
    H[0, 2] = 12.0
    return TwoViewGeometry(stamp=12.0000005, n_matches=50, F=np.ones((3, 3)) / 3.0, H=H,
                           e_cx=-20.0, e_tx=35.0, f_inliers=40, h_inliers=30,
                           f_residual_px=0.4, h_residual_px=0.6, parallax_px=1.2,
                           epipole_jump_px=0.3, f_valid=valid, h_valid=True,
                           reason='' if valid else 'F: planar scene')


def test_geometry_msg_round_trip() -> None:
    for g in (geometry(True), geometry(False)):
        msg = C.geometry_to_msg(g)
        assert isinstance(msg, Float64MultiArray) and len(msg.data) == 31
        assert isinstance(msg.data, array.array)
        assert [d.label for d in msg.layout.dim][:3] == ['version', 'stamp_sec', 'n_matches']
        back = C.geometry_from_msg(msg)
        assert back.reason == g.reason and back.stamp == g.stamp
        assert np.array_equal(back.F, g.F) and back.f_valid == g.f_valid
    msg = C.geometry_to_msg(geometry(), stamp=Time(sec=3, nanosec=250_000_000))
    assert C.geometry_from_msg(msg).stamp == 3.25


def test_hand_built_geometry_msg() -> None:
    a = layouts.geometry_to_array(geometry())
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label='reason:hand built', size=0, stride=0)]
    msg.layout.data_offset = 2
    msg.data = [7.0, 7.0] + a.tolist()
    back = C.geometry_from_msg(msg)
    assert back.reason == 'hand built' and back.n_matches == 50
    msg.data = [7.0, 7.0] + a.tolist()[:-1]
    with pytest.raises(ValueError, match='31 values, got 30'):
        C.geometry_from_msg(msg)
    msg.layout.data_offset = 0
    with pytest.raises(ValueError, match='version 7.0 not supported'):
        C.geometry_from_msg(msg)


def test_state_msg_round_trip() -> None:
    state = {'stamp': 5.0, 't_servo': 1.5, 'phase': 'tracking', 'delta': 1, 'e_cx': -3.0,
             'e_tx': 4.0, 'e_cx_d': -2.5, 'e_tx_d': 3.5, 'v': 0.2, 'w': -0.05}
    msg = C.state_to_msg(state)
    assert [d.label for d in msg.layout.dim] == list(layouts.SERVO_STATE_FIELDS)
    back = C.state_from_msg(msg)
    assert back['phase'] == 'tracking' and back['delta'] == 1 and back['v'] == 0.2
    assert np.isnan(back['h13']) and back['converged'] is False
    assert back['reason'] == ''
    # the controller's reason for its command travels in a label after the fields
    msg = C.state_to_msg(dict(state, delta=-1, v=0.0, w=0.0, phase='stopped',
                              reason='no valid model: too few matches: 0 < 12'))
    assert [d.label for d in msg.layout.dim][:layouts.SERVO_STATE_LEN] == list(
        layouts.SERVO_STATE_FIELDS)
    back = C.state_from_msg(msg)
    assert back['reason'] == 'no valid model: too few matches: 0 < 12'
    assert back['phase'] == 'stopped' and back['delta'] == -1


def test_matches_msg_round_trip() -> None:
    cur = np.array([[10.5, 20.25], [30.0, 40.0], [1.0, 2.0]], np.float32)
    tgt = cur + 3.0
    score = np.array([0.1, 0.5, 0.7], np.float32)
    msg = C.matches_to_msg(header(), cur, tgt, score)
    assert isinstance(msg, PointCloud2)
    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (1, 3, 20, 60)
    assert msg.is_dense and not msg.is_bigendian and msg.header.frame_id == 'camera_optical'
    assert [f.name for f in msg.fields] == ['u_cur', 'v_cur', 'u_tgt', 'v_tgt', 'score']
    assert all(f.datatype == PointField.FLOAT32 and f.count == 1 for f in msg.fields)
    c, t, s = C.matches_from_msg(msg)
    assert np.array_equal(c, cur) and np.array_equal(t, tgt) and np.array_equal(s, score)


def test_hand_built_cloud_with_extra_field_and_errors() -> None:
    names = ['score', 'u_cur', 'v_cur', 'u_tgt', 'v_tgt']
    msg = PointCloud2(height=1, width=2, point_step=24, row_step=48, is_dense=True)
    msg.fields = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
                  for i, n in enumerate(names)]
    msg.fields.append(PointField(name='id', offset=20, datatype=PointField.UINT32, count=1))
    rows = np.zeros((2, 6), np.float32)
    rows[:, :5] = [[0.3, 1, 2, 3, 4], [0.4, 5, 6, 7, 8]]
    msg.data = rows.tobytes()
    c, t, s = C.matches_from_msg(msg)
    assert c.tolist() == [[1, 2], [5, 6]] and t.tolist() == [[3, 4], [7, 8]]
    assert s.tolist() == pytest.approx([0.3, 0.4])
    msg.fields = msg.fields[1:]
    with pytest.raises(ValueError, match=r"missing fields \['score'\]"):
        C.matches_from_msg(msg)


def test_twist() -> None:
    t = C.twist_to_msg(0.3, -0.1)
    assert isinstance(t, Twist) and t.linear.x == 0.3 and t.angular.z == -0.1
    assert t.linear.y == t.linear.z == t.angular.x == t.angular.y == 0.0
    ts = C.twist_to_msg(0.3, -0.1, stamped=True, header=header(frame='base_link'))
    assert isinstance(ts, TwistStamped) and ts.header.frame_id == 'base_link'
    assert C.twist_from_msg(ts) == C.twist_from_msg(t) == (0.3, -0.1)
    with pytest.raises(ValueError, match='finite'):
        C.twist_to_msg(float('nan'), 0.0)


def test_stamps() -> None:
    assert C.stamp_to_sec(Time(sec=2, nanosec=500_000_000)) == 2.5
    t = C.sec_to_stamp(2.5)
    assert (t.sec, t.nanosec) == (2, 500_000_000)
