"""Round trips and rejections of the versioned layouts in ``twoview_servo_ros.wire.layouts``."""
from __future__ import annotations

import dataclasses
import math
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from twoview_servo_ros.wire import layouts as L
from twoview_servo_ros.core.camera import PinholeCamera
from twoview_servo_ros.core.geometry_types import TwoViewGeometry
from twoview_servo_ros.core.outcome import END_REASONS

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True)
finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
maybe_nan = st.one_of(finite, st.just(float('nan')))


def same(a: object, b: object) -> bool:
    return bool(np.array_equal(np.asarray(a, float), np.asarray(b, float), equal_nan=True))


def assert_same_geometry(a: TwoViewGeometry, b: TwoViewGeometry) -> None:
    for f in dataclasses.fields(TwoViewGeometry):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if isinstance(va, str):
            assert va == vb, f.name
        else:
            assert same(va, vb), (f.name, va, vb)


# -- geometry ---------------------------------------------------------------------------------


@st.composite
def geometries(draw: st.DrawFn) -> TwoViewGeometry:
    n = draw(st.integers(0, 100000))
    f_valid, h_valid = draw(st.booleans()), draw(st.booleans())
    mat = st.lists(finite, min_size=9, max_size=9)
    F = np.array(draw(mat)).reshape(3, 3) if f_valid or draw(st.booleans()) \
        else np.full((3, 3), np.nan)
    H = np.array(draw(mat)).reshape(3, 3) if h_valid or draw(st.booleans()) \
        else np.full((3, 3), np.nan)
    if h_valid:
        H[1, 1] = 1.0
    fv = finite if f_valid else maybe_nan
    hv = finite if h_valid else maybe_nan
    return TwoViewGeometry(
        stamp=draw(st.floats(0, 2e9, allow_nan=False)), n_matches=n, F=F, H=H,
        e_cx=draw(fv), e_tx=draw(fv),
        f_inliers=draw(st.integers(0, n)), h_inliers=draw(st.integers(0, n)),
        f_residual_px=draw(fv), h_residual_px=draw(hv),
        parallax_px=draw(maybe_nan), epipole_jump_px=draw(maybe_nan),
        f_valid=f_valid, h_valid=h_valid,
        reason=draw(st.text(max_size=20)))


@SETTINGS
@given(geometries())
def test_geometry_round_trip(g: TwoViewGeometry) -> None:
    a = L.geometry_to_array(g)
    assert a.shape == (L.GEOMETRY_LEN,) == (31,) and a.dtype == np.float64
    assert a[0] == L.GEOMETRY_LAYOUT_VERSION
    back = L.geometry_from_array(a, reason=g.reason)
    assert_same_geometry(g, back)
    assert isinstance(back.n_matches, int) and isinstance(back.f_valid, bool)


def test_geometry_layout_is_the_documented_one() -> None:
    F = np.arange(9.0).reshape(3, 3)
    H = np.arange(10.0, 19.0).reshape(3, 3)
    H[1, 1] = 1.0
    g = TwoViewGeometry(stamp=12.5, n_matches=40, F=F, H=H, e_cx=-3.0, e_tx=4.0, f_inliers=30,
                        h_inliers=20, f_residual_px=0.5, h_residual_px=0.7, parallax_px=2.0,
                        epipole_jump_px=1.5, f_valid=True, h_valid=True)
    a = L.geometry_to_array(g)
    assert a[:3].tolist() == [1.0, 12.5, 40.0]
    assert a[3:12].tolist() == F.reshape(9).tolist()
    assert a[12:21].tolist() == H.reshape(9).tolist()
    assert a[21:].tolist() == [-3.0, 4.0, 30, 20, 0.5, 0.7, 2.0, 1.5, 1.0, 1.0]
    labels = [d[0] for d in L.GEOMETRY_DIMS]
    assert labels == ['version', 'stamp_sec', 'n_matches', 'F', 'H', 'e_cx', 'e_tx',
                      'f_inliers', 'h_inliers', 'f_residual_px', 'h_residual_px',
                      'parallax_px', 'epipole_jump_px', 'f_valid', 'h_valid']
    assert sum(d[1] for d in L.GEOMETRY_DIMS) == 31


def test_not_estimated_travels_as_nan() -> None:
    g = TwoViewGeometry(stamp=3.0, n_matches=5, reason='too few matches')
    a = L.geometry_to_array(g)
    assert np.isnan(a[3:23]).all()
    back = L.geometry_from_array(a, L.reason_from_labels([d[0] for d in L.geometry_dims(
        g.reason)]))
    assert_same_geometry(g, back)
    assert back.reason == 'too few matches'


def test_reason_labels() -> None:
    dims = L.geometry_dims('H: no dominant plane')
    assert dims[-1] == ('reason:H: no dominant plane', 0, 0)
    assert L.reason_from_labels([d[0] for d in dims]) == 'H: no dominant plane'
    assert L.reason_from_labels(['version', 'F']) == ''


def _valid_array() -> np.ndarray:
    H = np.eye(3)
    return L.geometry_to_array(TwoViewGeometry(
        stamp=1.0, n_matches=10, F=np.ones((3, 3)), H=H, e_cx=1.0, e_tx=2.0, f_inliers=8,
        h_inliers=6, f_residual_px=0.3, h_residual_px=0.4, f_valid=True, h_valid=True))


@pytest.mark.parametrize('index,value,match', [
    (0, 2.0, 'version 2.0'),
    (1, float('nan'), 'stamp_sec'),
    (1, float('inf'), 'stamp_sec'),
    (2, -1.0, 'n_matches'),
    (2, 3.5, 'n_matches'),
    (2, float('nan'), 'n_matches'),
    (23, 11.0, 'f_inliers = 11 exceeds n_matches = 10'),
    (24, float('nan'), 'h_inliers'),
    (29, 0.5, 'f_valid'),
    (30, float('nan'), 'h_valid'),
    (3, float('nan'), 'f_valid = 1 but F'),
    (21, float('inf'), 'f_valid = 1 but e_cx'),
    (25, float('nan'), 'f_residual_px'),
    (12, float('nan'), 'h_valid = 1 but H'),
    (16, 2.0, 'h22'),
    (26, float('nan'), 'h_residual_px'),
])
def test_geometry_rejections(index: int, value: float, match: str) -> None:
    a = _valid_array()
    L.geometry_from_array(a)
    a[index] = value
    with pytest.raises(ValueError, match=match):
        L.geometry_from_array(a)


def test_geometry_wrong_length_and_empty() -> None:
    a = _valid_array()
    with pytest.raises(ValueError, match='31 values, got 30'):
        L.geometry_from_array(a[:-1])
    with pytest.raises(ValueError, match='31 values, got 32'):
        L.geometry_from_array(np.r_[a, 0.0])
    with pytest.raises(ValueError, match='version nothing'):
        L.geometry_from_array([])


def test_geometry_encoder_validates_too() -> None:
    with pytest.raises(ValueError, match='f_valid = 1 but F'):
        L.geometry_to_array(TwoViewGeometry(stamp=0.0, n_matches=10, f_valid=True))
    with pytest.raises(ValueError, match='h22'):
        L.geometry_to_array(TwoViewGeometry(stamp=0.0, n_matches=10, H=2 * np.eye(3),
                                            h_residual_px=0.1, h_valid=True))
    with pytest.raises(ValueError, match=r'\(3, 3\)'):
        L.geometry_to_array(TwoViewGeometry(stamp=0.0, n_matches=1, F=np.zeros(9)))


# -- servo state ------------------------------------------------------------------------------


@SETTINGS
@given(st.fixed_dictionaries({
    'stamp': finite, 't_servo': finite, 'v': finite, 'w': finite,
    'delta': st.sampled_from([1, 0, -1]), 'phase': st.sampled_from(L.SERVO_PHASES),
    'e_cx': maybe_nan, 'e_tx': maybe_nan, 'e_cx_d': maybe_nan, 'e_tx_d': maybe_nan,
    'h13': maybe_nan, 'h33': maybe_nan, 'h13_d': maybe_nan, 'h33_d': maybe_nan,
    'converged': st.booleans(), 'end_reason': st.sampled_from(('',) + END_REASONS),
    'd_over_nz_est': maybe_nan, 'alpha_x_est': maybe_nan}))
def test_state_round_trip(state: dict) -> None:
    a = L.state_to_array(state)
    assert a.shape == (19,) and a[0] == L.SERVO_STATE_LAYOUT_VERSION == 3
    back = L.state_from_array(a)
    assert back['phase'] == state['phase']
    assert back['phase_code'] == L.SERVO_PHASES.index(state['phase'])
    for k, v in state.items():
        if k not in ('phase', 'end_reason'):
            assert same(back[k], v), k
    assert back['end_reason'] == state['end_reason']
    assert isinstance(back['delta'], int) and isinstance(back['converged'], bool)
    assert back['end_code'] == (END_REASONS.index(state['end_reason'])
                                if state['end_reason'] else -1)


def _older(version: int, n: int) -> tuple[dict, np.ndarray]:
    """A state and the payload layout ``version`` wrote for it, its first ``n`` values, as
    v1 and v2 bags hold them (written out by position here, not taken from the tables)."""
    state = {'stamp': 2.0, 't_servo': 1.0, 'v': 0.1, 'w': 0.0, 'delta': 0, 'phase': 'final',
             'e_cx': 3.5, 'h13': -1.25, 'h33_d': 1.0, 'converged': True,
             'end_reason': 'converged', 'd_over_nz_est': -7.5, 'alpha_x_est': 560.0}
    nan = math.nan
    payload = [version, 2.0, 1.0, 3, 0, 3.5, nan, nan, nan, -1.25, nan, nan, 1.0, 0.1, 0.0,
               1.0, END_REASONS.index('converged'), -7.5, 560.0]
    return state, np.array(payload[:n], float)


def test_state_version_1_still_decodes() -> None:
    """Bags recorded before the end state (16 values, version 1) replay: end_code -1, and
    no estimates (NaN)."""
    state, v1 = _older(1, 16)
    back = L.state_from_array(v1)
    assert back['end_code'] == -1 and back['end_reason'] == '' and back['converged'] is True
    assert back['e_cx'] == 3.5 and back['h13'] == -1.25 and back['h33_d'] == 1.0
    assert math.isnan(back['d_over_nz_est']) and math.isnan(back['alpha_x_est'])
    assert set(back) == set(L.state_from_array(L.state_to_array(state)))
    with pytest.raises(ValueError, match='version 1 has 16 values, got 17'):
        L.state_from_array(np.append(v1, -1.0))


def test_state_version_2_still_decodes() -> None:
    """Bags recorded before the estimates (17 values, version 2) replay: their end_code
    as it was, the plane distance and the focal length NaN."""
    state, v2 = _older(2, 17)
    back = L.state_from_array(v2)
    assert back['end_code'] == END_REASONS.index('converged')
    assert back['end_reason'] == 'converged' and back['v'] == 0.1 and back['h13'] == -1.25
    assert math.isnan(back['d_over_nz_est']) and math.isnan(back['alpha_x_est'])
    assert set(back) == set(L.state_from_array(L.state_to_array(state)))
    with pytest.raises(ValueError, match='version 2 has 17 values, got 19'):
        L.state_from_array(np.append(v2, [-7.5, 560.0]))
    for bad in (len(END_REASONS), 0.5):
        v2[16] = bad
        with pytest.raises(ValueError, match='end_code'):
            L.state_from_array(v2)


def test_state_version_3_carries_the_estimates() -> None:
    state, v3 = _older(3, 19)
    back = L.state_from_array(v3)
    assert back['d_over_nz_est'] == -7.5 and back['alpha_x_est'] == 560.0
    assert list(L.SERVO_STATE_FIELDS[-2:]) == ['d_over_nz_est', 'alpha_x_est']
    assert L.SERVO_STATE_LENS == {1: 16, 2: 17, 3: 19}


def test_state_from_dataclass_and_defaults() -> None:
    @dataclasses.dataclass
    class S:
        stamp: float = 1.0
        t_servo: float = 0.5
        phase_code: int = 2
        delta: int = 0
        v: float = 0.1
        w: float = -0.2
        h13: float = 3.0

    back = L.state_from_array(L.state_to_array(S()))
    assert back['phase'] == 'tracking' and back['delta'] == 0 and back['h13'] == 3.0
    assert math.isnan(back['e_cx']) and back['converged'] is False
    dims = [d[0] for d in L.SERVO_STATE_DIMS]
    assert dims == list(L.SERVO_STATE_FIELDS) and dims[4] == 'delta' and len(dims) == 19
    assert back['end_reason'] == '' and back['end_code'] == -1
    assert math.isnan(back['d_over_nz_est']) and math.isnan(back['alpha_x_est'])


@pytest.mark.parametrize('change,match', [
    ({'delta': 2}, 'delta'),
    ({'phase': 'flying'}, 'unknown servo phase'),
    ({'v': float('nan')}, 'v must be finite'),
    ({'stamp': None}, 'missing'),
    ({'phase': None}, 'missing'),
    ({'end_reason': 'finished'}, 'unknown end reason'),
])
def test_state_rejections(change: dict, match: str) -> None:
    state = {'stamp': 1.0, 't_servo': 0.0, 'v': 0.0, 'w': 0.0, 'delta': -1, 'phase': 'idle'}
    state.update(change)
    with pytest.raises(ValueError, match=match):
        L.state_to_array(state)


def test_state_decoder_rejections() -> None:
    a = L.state_to_array({'stamp': 1.0, 't_servo': 0.0, 'v': 0.0, 'w': 0.0, 'delta': 1,
                          'phase': 'pre'})
    with pytest.raises(ValueError, match='version 3 has 19 values, got 18'):
        L.state_from_array(a[:-1])
    b = a.copy()
    b[0] = 7
    with pytest.raises(ValueError, match='version 7'):
        L.state_from_array(b)
    b = a.copy()
    b[3] = 99
    with pytest.raises(ValueError, match='phase_code'):
        L.state_from_array(b)
    b = a.copy()
    b[15] = 2
    with pytest.raises(ValueError, match='converged'):
        L.state_from_array(b)
    for bad in (len(END_REASONS), -2, 0.5, np.nan):
        b = a.copy()
        b[16] = bad
        with pytest.raises(ValueError, match='end_code'):
            L.state_from_array(b)


# -- matches ----------------------------------------------------------------------------------

f32 = st.floats(-1e4, 1e4, allow_nan=False, width=32)


@st.composite
def match_sets(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = draw(st.integers(0, 40))
    vals = draw(st.lists(f32, min_size=5 * n, max_size=5 * n))
    a = np.array(vals, np.float32).reshape(n, 5)
    return a[:, 0:2], a[:, 2:4], a[:, 4]


@SETTINGS
@given(match_sets())
def test_matches_round_trip(m: tuple) -> None:
    cur, tgt, score = m
    data, fields = L.matches_to_cloud_bytes(cur, tgt, score)
    assert len(data) == 20 * len(score)
    assert [f.name for f in fields] == ['u_cur', 'v_cur', 'u_tgt', 'v_tgt', 'score']
    assert [f.offset for f in fields] == [0, 4, 8, 12, 16]
    c2, t2, s2 = L.matches_from_cloud(fields, 20, len(score), 1, data, False)
    assert c2.dtype == t2.dtype == s2.dtype == np.float32
    assert c2.shape == (len(score), 2) and s2.shape == (len(score),)
    assert np.array_equal(c2, cur) and np.array_equal(t2, tgt) and np.array_equal(s2, score)


@SETTINGS
@given(match_sets(), st.permutations(range(5)), st.integers(0, 12), st.booleans())
def test_matches_foreign_layouts(m: tuple, order: list, pad: int, big: bool) -> None:
    """Another writer's cloud: fields in another order, padding, extra field, big-endian."""
    cur, tgt, score = m
    n = len(score)
    names = ['u_cur', 'v_cur', 'u_tgt', 'v_tgt', 'score']
    cols = {'u_cur': cur[:, 0], 'v_cur': cur[:, 1], 'u_tgt': tgt[:, 0], 'v_tgt': tgt[:, 1],
            'score': score}
    step = 4 + 20 + pad  # an extra uint32 field "id" first
    dt = np.dtype({'names': ['id'] + [names[i] for i in order],
                   'formats': [('>' if big else '<') + 'u4'] + [('>' if big else '<') + 'f4'] * 5,
                   'offsets': [0] + [4 + 4 * k for k in range(5)], 'itemsize': step})
    rec = np.zeros(n, dt)
    rec['id'] = np.arange(n)
    for k in names:
        rec[k] = cols[k]
    fields = [('id', 0, 6, 1)] + [(names[i], 4 + 4 * k, 7, 1) for k, i in enumerate(order)]
    c2, t2, s2 = L.matches_from_cloud(fields, step, n, 1, rec.tobytes(), big)
    assert np.array_equal(c2, cur) and np.array_equal(t2, tgt) and np.array_equal(s2, score)


def test_matches_rejections() -> None:
    cur = np.array([[1.0, 2.0], [3.0, 4.0]])
    tgt = cur + 1
    data, fields = L.matches_to_cloud_bytes(cur, tgt, [0.1, 0.2])
    with pytest.raises(ValueError, match=r"missing fields \['score'\]"):
        L.matches_from_cloud(fields[:4], 20, 2, 1, data)
    bad = [f._replace(datatype=8) if f.name == 'v_tgt' else f for f in fields]
    with pytest.raises(ValueError, match="'v_tgt' has datatype 8"):
        L.matches_from_cloud(bad, 20, 2, 1, data)
    bad = [f._replace(count=2) if f.name == 'u_cur' else f for f in fields]
    with pytest.raises(ValueError, match='count 2'):
        L.matches_from_cloud(bad, 20, 2, 1, data)
    with pytest.raises(ValueError, match='does not fit in point_step 16'):
        L.matches_from_cloud(fields, 16, 2, 1, data)
    with pytest.raises(ValueError, match='data has 40 bytes, expected .* = 60'):
        L.matches_from_cloud(fields, 20, 3, 1, data)
    with pytest.raises(ValueError, match='data has 39 bytes'):
        L.matches_from_cloud(fields, 20, 2, 1, data[:-1])
    nan_row = np.frombuffer(data, np.float32).copy()
    nan_row[7] = np.nan
    with pytest.raises(ValueError, match=r'1 of 2 points are not finite \(first at index 1\)'):
        L.matches_from_cloud(fields, 20, 2, 1, nan_row.tobytes())
    with pytest.raises(ValueError, match='they must agree'):
        L.matches_to_cloud_bytes(cur, tgt[:1], [0.1, 0.2])
    with pytest.raises(ValueError, match='not finite'):
        L.matches_to_cloud_bytes(cur, [[np.nan, 0], [0, 0]], None)


def test_matches_empty_and_default_score() -> None:
    data, fields = L.matches_to_cloud_bytes(np.zeros((0, 2)), np.zeros((0, 2)))
    assert data == b''
    c, t, s = L.matches_from_cloud(fields, 20, 0, 1, data)
    assert c.shape == (0, 2) and s.shape == (0,)
    data, _ = L.matches_to_cloud_bytes([[1, 2]], [[3, 4]])
    assert L.matches_from_cloud(fields, 20, 1, 1, data)[2].tolist() == [0.0]


# -- images -----------------------------------------------------------------------------------


@st.composite
def padded_images(draw: st.DrawFn) -> tuple:
    enc = draw(st.sampled_from(sorted(L.ENCODINGS)))
    info = L.ENCODINGS[enc]
    h, w, pad = draw(st.integers(1, 9)), draw(st.integers(1, 9)), draw(st.integers(0, 7))
    big = draw(st.booleans()) if info.dtype == 'u2' else False
    dtype = np.dtype(('>' if big else '<') + info.dtype)
    shape = (h, w) if info.channels == 1 else (h, w, info.channels)
    seed = draw(st.integers(0, 2**32 - 1))
    arr = np.random.default_rng(seed).integers(0, np.iinfo(dtype).max, shape,
                                               endpoint=True).astype(dtype)
    row = w * info.channels * dtype.itemsize
    step = row + pad
    buf = bytearray(step * h)
    for r in range(h):
        buf[r * step:r * step + row] = arr[r].tobytes()
        buf[r * step + row:(r + 1) * step] = b'\xab' * pad
    return enc, arr, step, bytes(buf), big


@SETTINGS
@given(padded_images())
def test_image_padded_rows_round_trip(case: tuple) -> None:
    enc, arr, step, data, big = case
    h, w = arr.shape[:2]
    view = L.image_to_array(h, w, enc, step, data, big)
    assert view.shape == arr.shape and np.array_equal(view, arr)
    f = L.array_to_image_fields(view, enc)
    assert (f['height'], f['width'], f['encoding']) == (h, w, enc)
    assert f['step'] == arr.strides[0] and len(f['data']) == f['step'] * h
    assert f['is_bigendian'] == int(sys.byteorder == 'big' and arr.dtype.itemsize > 1)
    back = L.image_to_array(f['height'], f['width'], enc, f['step'], f['data'],
                            f['is_bigendian'])
    assert np.array_equal(back, arr)


def test_image_view_is_zero_copy() -> None:
    buf = bytearray(range(2 * 8))  # 2 rows, 2 rgb8 pixels (6 bytes) + 2 bytes of padding
    view = L.image_to_array(2, 2, 'rgb8', 8, buf)
    assert view.shape == (2, 2, 3) and view[1, 0].tolist() == [8, 9, 10]
    buf[8] = 200
    assert view[1, 0, 0] == 200
    ro = L.image_to_array(2, 2, 'rgb8', 8, bytes(buf))
    assert not ro.flags.writeable


def test_mono8_and_colour_shapes() -> None:
    img = np.arange(12, dtype=np.uint8).reshape(3, 4)
    f = L.array_to_image_fields(img[:, :, None], 'mono8')
    assert f['step'] == 4 and f['data'] == img.tobytes()
    with pytest.raises(ValueError, match=r'rgb8 needs an array of shape \(H, W, 3\)'):
        L.array_to_image_fields(img, 'rgb8')
    with pytest.raises(ValueError, match='needs dtype uint8'):
        L.array_to_image_fields(img.astype(np.uint16), 'mono8')
    with pytest.raises(ValueError, match='unsupported image encoding'):
        L.array_to_image_fields(img, 'yuv422')


@pytest.mark.parametrize('args,match', [
    ((2, 2, 'bayer_rggb8', 2, bytes(4)), 'unsupported image encoding'),
    ((0, 2, 'mono8', 2, b''), 'must be positive'),
    ((2, 0, 'mono8', 0, b''), 'must be positive'),
    ((2, 2, 'rgb8', 5, bytes(10)), 'step 5 is less than width 2 x 3'),
    ((2, 2, 'rgb8', 6, bytes(11)), 'data has 11 bytes, expected step 6 x height 2 = 12'),
    ((2, 2, 'mono16', 4, bytes(9)), 'data has 9 bytes'),
])
def test_image_rejections(args: tuple, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        L.image_to_array(*args)


def test_image_size_limit() -> None:
    with pytest.raises(ValueError, match='exceeds the limit of 16777216'):
        L.image_to_array(5000, 5000, 'mono8', 5000, b'')
    with pytest.raises(ValueError, match='exceeds the limit of 100'):
        L.image_to_array(11, 10, 'mono8', 10, bytes(110), max_pixels=100)
    assert L.image_to_array(10, 10, 'mono8', 10, bytes(100), max_pixels=100).shape == (10, 10)


# -- camera -----------------------------------------------------------------------------------


def test_camera_from_k() -> None:
    cam = PinholeCamera(520.0, 510.0, 321.5, 239.5, 640, 480)
    k, r, p = L.camera_to_k_p(cam)
    assert r.tolist() == np.eye(3).reshape(9).tolist()
    assert p.reshape(3, 4)[:, :3].tolist() == cam.K.tolist() and not p.reshape(3, 4)[:, 3].any()
    assert L.camera_from_k(k, 640, 480) == cam
    assert L.camera_from_k(list(2 * k), 640, 480) == cam  # a scaled K is normalised


@pytest.mark.parametrize('k,size,match', [
    ([0.0] * 9, (640, 480), 'all zeros'),
    ([500, 0, 320, 0, float('nan'), 240, 0, 0, 1], (640, 480), 'non-finite'),
    ([-500, 0, 320, 0, 500, 240, 0, 0, 1], (640, 480), 'focal lengths must be positive'),
    ([500, 0, 320, 0, 0, 240, 0, 0, 1], (640, 480), 'focal lengths must be positive'),
    ([500, 3, 320, 0, 500, 240, 0, 0, 1], (640, 480), r'\[\[fx, 0, cx\]'),
    ([500, 0, 320, 0, 500, 240, 0, 0, 0], (640, 480), r'\[\[fx, 0, cx\]'),
    ([500, 0, 320, 0, 500, 240, 0, 0], (640, 480), 'must have 9 values, got 8'),
    ([500, 0, 320, 0, 500, 240, 0, 0, 1], (0, 480), 'size must be positive'),
])
def test_camera_rejections(k: list, size: tuple, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        L.camera_from_k(k, *size)


# -- stamps -----------------------------------------------------------------------------------


@SETTINGS
@given(st.integers(0, 2**62))
def test_stamp_ns_round_trip(ns: int) -> None:
    sec, nsec = L.ns_to_stamp(ns)
    assert 0 <= nsec < 10**9 and L.stamp_to_ns(sec, nsec) == ns


def test_stamp_seconds() -> None:
    assert L.sec_to_stamp(12.25) == (12, 250_000_000)
    assert L.stamp_to_sec(12, 250_000_000) == 12.25
    with pytest.raises(ValueError, match='finite'):
        L.sec_to_stamp(float('nan'))


def test_multiarray_payload() -> None:
    import array
    a = array.array('d', [1.0, 2.0, 3.0])
    p = L.multiarray_payload(a, 1)
    assert p.tolist() == [2.0, 3.0] and np.shares_memory(p, np.frombuffer(a))
    assert L.multiarray_payload([1, 2], 0).tolist() == [1.0, 2.0]
    with pytest.raises(ValueError, match='data_offset 4'):
        L.multiarray_payload(a, 4)
