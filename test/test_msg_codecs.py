"""One codec table for rclpy and rosbags: every codec gives the same wire message and the same
decoded values through both message libraries (no rclpy.init, no DDS)."""
from __future__ import annotations

import dataclasses
import inspect
import math
from typing import Any, Callable

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from twoview_servo_ros.wire import layouts, codecs as msg_codecs
from twoview_servo_ros.wire.bag import messages as M
from twoview_servo_ros.wire.bag import typestore
from twoview_servo_ros.core.camera import PinholeCamera
from twoview_servo_ros.core.controllers import EPIPOLAR, HOMOGRAPHY, NO_MODEL
from twoview_servo_ros.core.frames import Pose2D
from twoview_servo_ros.core.geometry_types import TwoViewGeometry
from twoview_servo_ros.core.lens import Lens
from twoview_servo_ros.core.servo import PHASES
from twoview_servo_ros.nodes import conversions as C

RNG = np.random.default_rng(3)
T_NS = 1_700_000_123_456_789_012
H_ = np.eye(3)
H_[0, 2], H_[2, 0] = 4.0, -1e-3
GEOM = TwoViewGeometry(stamp=12.25, n_matches=40, F=RNG.normal(size=(3, 3)), H=H_, e_cx=-5.5,
                       e_tx=6.25, f_inliers=30, h_inliers=25, f_residual_px=0.4,
                       h_residual_px=0.7, parallax_px=3.5, f_valid=True, h_valid=True,
                       reason='F explains more')
GEOM_NONE = TwoViewGeometry(stamp=3.5, n_matches=4, reason='too few matches')
STATE = {'stamp': 101.5, 't_servo': 2.25, 'phase': 'tracking', 'delta': 0, 'v': -0.125,
         'w': 0.0625, 'e_cx': -3.0, 'h13': 0.01, 'h33': 0.98, 'converged': False,
         'd_over_nz_est': -7.75, 'alpha_x_est': 548.5, 'reason': 'policy: homography'}
STATE_END = dict(STATE, phase='stopped', delta=-1, v=0.0, w=0.0, end_reason='target_lost',
                 reason='no valid model: too few matches')
STATE_NO_REASON = {k: v for k, v in STATE.items() if k != 'reason'}
CAM = PinholeCamera(520.0, 515.0, 319.5, 241.0, 640, 480)
LENS = Lens('equidistant', (0.02, -0.005, 0.001, 0.0))
CUR = RNG.uniform(0, 640, (11, 2)).astype(np.float32)
TGT = RNG.uniform(0, 480, (11, 2)).astype(np.float32)
SCORE = RNG.uniform(0, 1, 11).astype(np.float32)
RGB = RNG.integers(0, 256, (5, 7, 3), dtype=np.uint8)
MONO16 = RNG.integers(0, 65535, (4, 6), dtype=np.uint16)


def hdr(codecs: Any) -> Any:
    return codecs.header(T_NS, 'camera_optical_frame')


# (case id, encoder name, encoder arguments given the backend's codecs, decoder name,
#  the values the decoder must give back)
CASES: list[tuple[str, str, Callable[[Any], tuple], str, Any]] = [
    ('image_rgb8', 'array_to_image_msg', lambda c: (RGB, 'rgb8', hdr(c)),
     'image_msg_to_array', RGB),
    ('image_mono16', 'array_to_image_msg', lambda c: (MONO16, 'mono16', hdr(c)),
     'image_msg_to_array', MONO16),
    ('compressed_png', 'array_to_compressed_msg', lambda c: (RGB, True, hdr(c), 'png'),
     'compressed_msg_to_array', (np.ascontiguousarray(RGB[:, :, ::-1]), False)),  # BGR
    ('camera_info', 'camera_to_camera_info', lambda c: (CAM, hdr(c)),
     'camera_info_to_camera', CAM),
    ('camera_info_lens', 'camera_to_camera_info', lambda c: (CAM, hdr(c), LENS),
     'camera_info_to_lens', LENS),
    ('camera_info_pinhole', 'camera_to_camera_info', lambda c: (CAM, hdr(c)),
     'camera_info_to_lens', Lens()),
    ('geometry', 'geometry_to_msg', lambda c: (GEOM,), 'geometry_from_msg', GEOM),
    ('geometry_stamp', 'geometry_to_msg', lambda c: (GEOM, c.sec_to_stamp(99.5)),
     'geometry_from_msg', dataclasses.replace(GEOM, stamp=99.5)),
    ('geometry_none', 'geometry_to_msg', lambda c: (GEOM_NONE,), 'geometry_from_msg',
     GEOM_NONE),
    ('state_reason', 'state_to_msg', lambda c: (STATE,), 'state_from_msg', STATE),
    ('state_end', 'state_to_msg', lambda c: (STATE_END,), 'state_from_msg', STATE_END),
    ('state_no_reason', 'state_to_msg', lambda c: (STATE_NO_REASON,), 'state_from_msg',
     dict(STATE_NO_REASON, reason='')),
    ('matches', 'matches_to_msg', lambda c: (hdr(c), CUR, TGT, SCORE), 'matches_from_msg',
     (CUR, TGT, SCORE)),
    ('matches_empty', 'matches_to_msg', lambda c: (None, CUR[:0], TGT[:0]),
     'matches_from_msg', (CUR[:0], TGT[:0], SCORE[:0])),
    ('twist', 'twist_to_msg', lambda c: (0.375, -0.25), 'twist_from_msg', (0.375, -0.25)),
    ('twist_stamped', 'twist_to_msg', lambda c: (0.375, -0.25, True, c.header(T_NS, 'base')),
     'twist_from_msg', (0.375, -0.25)),
    ('pose', 'pose_to_msg', lambda c: ((0.5, -3.0, 0.4), c.header(T_NS, C.TARGET_FRAME)),
     'pose_from_msg', Pose2D(0.5, -3.0, 0.4)),
    ('odometry', 'odometry_to_msg', lambda c: (Pose2D(-1.25, -6.0, -2.5), 0.3, -0.2,
                                               c.header(T_NS, 'odom')),
     'odometry_from_msg', (Pose2D(-1.25, -6.0, -2.5), 0.3, -0.2)),
]


def assert_same(got: Any, want: Any, where: str = 'value') -> None:
    """Equal values: arrays element-wise (NaN equal to NaN, dtype and shape too), floats to
    1e-12, dataclasses and mappings field by field."""
    if isinstance(want, np.ndarray):
        got = np.asarray(got)
        assert got.shape == want.shape and got.dtype == want.dtype, (where, got, want)
        assert np.array_equal(got, want, equal_nan=want.dtype.kind == 'f'), (where, got, want)
    elif isinstance(want, PinholeCamera):
        assert_same(np.asarray(got.K), np.asarray(want.K), where + '.K')
        assert (got.width, got.height) == (want.width, want.height), where
    elif dataclasses.is_dataclass(want):
        for f in dataclasses.fields(want):
            assert_same(getattr(got, f.name), getattr(want, f.name), f'{where}.{f.name}')
    elif isinstance(want, dict):
        for k, v in want.items():
            assert k in got, f'{where}: {k!r} missing from {got}'
            assert_same(got[k], v, f'{where}[{k!r}]')
    elif isinstance(want, tuple):
        assert len(got) == len(want), (where, got, want)
        for i, (a, b) in enumerate(zip(got, want)):
            assert_same(a, b, f'{where}[{i}]')
    elif isinstance(want, float):
        assert (math.isnan(got) and math.isnan(want)) or got == pytest.approx(want, abs=1e-12), \
            (where, got, want)
    else:
        assert got == want, (where, got, want)


def rosbags_cdr(msg: Any) -> bytes:
    return bytes(typestore().serialize_cdr(msg, msg.__msgtype__))


@pytest.mark.parametrize('case', CASES, ids=[c[0] for c in CASES])
def test_codec_gives_the_same_message_and_values_through_rclpy_and_rosbags(case: tuple) -> None:
    _, enc, args, dec, want = case
    ros = getattr(C, enc)(*args(C))
    bag = getattr(M, enc)(*args(M))
    assert type(ros).__module__.split('.')[0] != 'rosbags' and 'rosbags' in type(bag).__module__
    # the same wire message: rclpy's CDR, read and rewritten by rosbags (which zeroes the
    # alignment padding fastcdr leaves as it was), equals rosbags' own
    ros_cdr = serialize_message(ros)
    assert rosbags_cdr(typestore().deserialize_cdr(ros_cdr, bag.__msgtype__)) == \
        rosbags_cdr(bag)
    # the same values decoded, each message by its own library's codec and across
    assert_same(getattr(C, dec)(ros), want, f'rclpy {dec}')
    assert_same(getattr(M, dec)(bag), want, f'rosbags {dec}')
    assert_same(getattr(C, dec)(deserialize_message(rosbags_cdr(bag), type(ros))), want,
                f'rclpy {dec} of the rosbags message')
    if hasattr(ros, 'header'):
        assert C.header_stamp_ns(ros) == M.header_stamp_ns(bag)


def test_a_state_of_layout_v1_or_v2_decodes_through_both_libraries() -> None:
    """Messages as servo/state v1 and v2 wrote them (16 and 17 values, their labels): the
    fields they carry, the end phase's estimates NaN (and v1's end_code -1)."""
    for mod in (C, M):
        for version, n in ((1, 16), (2, 17)):
            msg = mod.state_to_msg(STATE_END)
            payload = np.array(msg.data, float)[:n]
            payload[0] = version
            msg.data = mod.CODECS.types.float64_seq(payload)
            msg.layout.dim = list(msg.layout.dim[:n]) + [
                d for d in msg.layout.dim if d.label.startswith(layouts.REASON_PREFIX)]
            got = mod.state_from_msg(msg)
            want = {k: v for k, v in STATE_END.items()
                    if k not in ('d_over_nz_est', 'alpha_x_est', 'end_reason')}
            assert_same(got, want, f'{mod.__name__} v{version}')
            assert math.isnan(got['d_over_nz_est']) and math.isnan(got['alpha_x_est'])
            assert got['end_reason'] == ('' if version == 1 else 'target_lost')


def test_both_modules_bind_every_codec_of_the_one_table() -> None:
    public = {n for n, _ in inspect.getmembers(msg_codecs.Codecs, inspect.isfunction)
              if not n.startswith('_')}
    assert public == set(msg_codecs.CODEC_NAMES)
    covered = {c[1] for c in CASES} | {c[3] for c in CASES}
    stamps = {'stamp_to_sec', 'sec_to_stamp', 'stamp_to_ns', 'ns_to_stamp', 'header',
              'header_stamp_ns'}
    assert covered | stamps == public, public - covered - stamps
    for mod in (C, M):
        for name in msg_codecs.CODEC_NAMES:
            fn = getattr(mod, name)
            assert fn.__self__ is mod.CODECS and fn.__func__ is getattr(msg_codecs.Codecs, name)


def test_stamps_and_headers_agree() -> None:
    for mod in (C, M):
        st = mod.sec_to_stamp(2.5)
        assert (st.sec, st.nanosec) == (2, 500_000_000) and mod.stamp_to_sec(st) == 2.5
        h = mod.header(T_NS, 'x')
        assert (h.stamp.sec, h.stamp.nanosec, h.frame_id) == (1_700_000_123, 456_789_012, 'x')
        assert mod.stamp_to_ns(h.stamp) == T_NS and mod.stamp_to_ns(mod.ns_to_stamp(T_NS)) == T_NS
        assert mod.stamp_to_sec(mod.ns_to_stamp(2_500_000_000)) == 2.5
        with pytest.raises(ValueError, match='finite'):
            mod.sec_to_stamp(float('nan'))
    # a header of the other library is rebuilt, not stored as a foreign object
    img = M.array_to_image_msg(RGB, 'rgb8', C.header(T_NS, 'cam'))
    assert isinstance(img.header, type(M.header())) and M.header_stamp_ns(img) == T_NS
    img = C.array_to_image_msg(RGB, 'rgb8', M.header(T_NS, 'cam'))
    assert isinstance(img.header, type(C.header())) and img.header.frame_id == 'cam'


def test_odometry_is_decoded_in_one_place() -> None:
    """The yaw of a hand-built REP 103 quaternion (90 deg about Z) and the frame change."""
    odom = typestore().types[M.ODOMETRY]
    msg = M.odometry_to_msg(Pose2D(0.0, 0.0, 0.0), 0.0, 0.0)
    msg.pose.pose.position.x, msg.pose.pose.position.y = 2.0, -1.0  # X = z, Y = -x
    q = msg.pose.pose.orientation
    q.z, q.w = math.sin(math.pi / 4), math.cos(math.pi / 4)
    assert isinstance(msg, odom)
    pose, v, w = M.odometry_from_msg(msg)
    assert (pose.x, pose.z, v, w) == (1.0, 2.0, 0.0, 0.0)
    assert pose.phi == pytest.approx(math.pi / 2)


def test_nan_velocities_never_become_a_twist() -> None:
    for mod in (C, M):
        with pytest.raises(ValueError, match='finite'):
            mod.twist_to_msg(float('nan'), 0.0)


def test_delta_codes_and_phase_names_are_the_core_ones() -> None:
    assert (layouts.DELTA_EPIPOLAR, layouts.DELTA_HOMOGRAPHY, layouts.DELTA_NONE) == \
        (EPIPOLAR, HOMOGRAPHY, NO_MODEL) == (1, 0, -1)  # the paper's delta
    # the wire codes of servo/state, every version (phase_code = index): pinned, a reorder
    # breaks bags
    assert layouts.SERVO_PHASES == ('idle', 'pre', 'tracking', 'final', 'stopped', 'reapproach')
    assert set(PHASES.values()) == set(layouts.SERVO_PHASES)
