"""Versioned layouts over standard ROS messages: the one place for each layout fact.

Pure numpy (no rclpy): ``codecs`` moves the fields of any message classes (rclpy's through
``nodes.conversions``, rosbags' through ``bag.messages``) to and from these functions, so a
layout is defined and validated once.

Layouts
-------
two_view/geometry, std_msgs/Float64MultiArray, ``GEOMETRY_LAYOUT_VERSION`` = 1, 31 float64::

    [0] version  [1] stamp_sec  [2] n_matches  [3:12] F (row-major)  [12:21] H (row-major)
    [21] e_cx  [22] e_tx  [23] f_inliers  [24] h_inliers  [25] f_residual_px
    [26] h_residual_px  [27] parallax_px  [28] epipole_jump_px  [29] f_valid  [30] h_valid

  ``stamp_sec`` is the source image's header stamp in seconds. F, H and the epipoles are of
  the VIRTUAL camera: level, looking along base_link's x, without distortion, with the
  camera's own K (the estimator undistorts and rotates the matched points first, from
  camera_info's lens and the ``mount.*`` parameters). NaN means "not estimated": it is
  allowed in F, e_cx, e_tx and f_residual_px only when f_valid = 0, in H and h_residual_px only
  when h_valid = 0, and always in parallax_px and epipole_jump_px. Counts are non-negative
  integers (inliers <= n_matches) and flags 0 or 1. A valid H has h22 = H[1, 1] = 1.
  ``layout.dim`` names the fields (label, size = stride = field length), then one extra
  dimension of size 0 whose label is ``'reason:<text>'`` carries ``TwoViewGeometry.reason``.

two_view/matches, sensor_msgs/PointCloud2: one point per match, float32 fields ``u_cur,
  v_cur, u_tgt, v_tgt, score`` at offsets 0, 4, 8, 12, 16 (point_step 20), height 1, width N,
  little-endian, is_dense (no NaN rows). Decoding honours any field order, extra fields and a
  larger point_step. The pixels are RAW: as the camera delivered the image (distorted, in the
  tilted camera), so a bag replays through any lens and mount the replay is told.

servo/state, std_msgs/Float64MultiArray, ``SERVO_STATE_LAYOUT_VERSION`` = 3, 19 float64::

    [0] version  [1] stamp  [2] t_servo  [3] phase_code  [4] delta  [5] e_cx  [6] e_tx
    [7] e_cx_d  [8] e_tx_d  [9] h13  [10] h33  [11] h13_d  [12] h33_d  [13] v  [14] w
    [15] converged  [16] end_code  [17] d_over_nz_est  [18] alpha_x_est

  ``end_code``: -1 while the servo runs (or has not started), else the index in
  ``core.outcome.END_REASONS`` of how it ended (converged, target_lost, no_model, ...).
  ``d_over_nz_est``: the plane distance ``d_pi / n_z`` (m; negative for a plane ahead
  facing the target camera) that the pose-based end phase learns from the commanded motion
  (``core.endphase.plane``), whether it is in use yet or not, to compare with the
  configured ``controller.d_over_nz``; ``alpha_x_est``: the end phase's estimate of the
  focal length (pixels, ``core.endphase.focal``), to compare with ``camera.alpha_x``. Both
  are NaN where unknown: before the robot has moved between frames that are evidence,
  before the focal estimate has evidence enough to be used (or with ``focal_online`` off),
  with Table 1's homography law (``homography_law: paper``: no end phase), before the start.
  Older versions still decode, the fields they lack as NaN (``end_code`` -1): version 2
  (17 float64, without the two estimates) and version 1 (16, without ``end_code`` too).

  ``delta``: 1 epipolar, 0 homography, -1 none (the paper's switching variable);
  ``phase_code`` indexes ``SERVO_PHASES``; measured and desired outputs may be NaN.
  ``layout.dim`` names the fields; when the controller gives a reason for its command (why
  the model was selected, or why the robot is stopped: "no valid model: too few matches"),
  one extra dimension of size 0 labelled ``'reason:<text>'`` carries it, as in the geometry.

sensor_msgs/Image: rgb8, bgr8, rgba8, bgra8, mono8, mono16 (and the 8UC1/8UC3/8UC4/16UC1
aliases) <-> numpy (H, W) or (H, W, C), row padding (step > width * bpp) honoured.

sensor_msgs/CameraInfo: ``k`` (9, row-major) -> ``core.camera.PinholeCamera``.

std_srvs/Trigger responses: ``message`` is a JSON object (``trigger_message``,
  ``parse_trigger_message``) with a human-readable ``text`` and, by service:

  - ``reset_to_start``, ``go_to_target`` (p3dx_sim): ``sim_time_s``, the simulated time of the
    teleport (frames stamped after it show the new pose);
  - ``capture_target`` (feature_matcher), on success: ``image_stamp_s``, the header stamp of the
    image taught as the target, and ``features``, its feature count;
  - ``start``, ``stop`` (switching_controller): ``text`` only.

  A failure (``success`` false) carries ``text`` only. Times are float seconds, written in
  full precision (JSON numbers, never NaN).
"""
from __future__ import annotations

import dataclasses
import json
import math
import sys
from typing import Any, Mapping, NamedTuple, Sequence

import numpy as np

from ..core.camera import PinholeCamera
from ..core.controllers import EPIPOLAR, HOMOGRAPHY, NO_MODEL
from ..core.geometry_types import TwoViewGeometry
from ..core.outcome import END_REASONS, check_reason
from ..core.servo import PHASES as _SERVO_PHASE_OF

# ----------------------------------------------------------------------------------------------
# Time


def stamp_to_sec(sec: int, nanosec: int) -> float:
    """builtin_interfaces/Time (sec, nanosec) -> float seconds."""
    return float(sec) + float(nanosec) * 1e-9


def sec_to_stamp(t: float) -> tuple[int, int]:
    """Float seconds -> (sec, nanosec) with 0 <= nanosec < 1e9 (rounded to the nanosecond)."""
    if not math.isfinite(t):
        raise ValueError(f'stamp must be finite, got {t!r}')
    return ns_to_stamp(int(round(t * 1e9)))


def ns_to_stamp(ns: int) -> tuple[int, int]:
    """Integer nanoseconds -> (sec, nanosec)."""
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return sec, nsec


def stamp_to_ns(sec: int, nanosec: int) -> int:
    """(sec, nanosec) -> integer nanoseconds."""
    return int(sec) * 1_000_000_000 + int(nanosec)


# ----------------------------------------------------------------------------------------------
# Float64MultiArray helpers

Dim = tuple[str, int, int]  # MultiArrayDimension (label, size, stride)


def _dims(fields: Sequence[tuple[str, int]]) -> tuple[Dim, ...]:
    return tuple((name, n, n) for name, n in fields)


def multiarray_payload(data: Any, data_offset: int = 0) -> np.ndarray:
    """Return a Float64MultiArray's ``data`` after ``layout.data_offset``, float64 (N,).

    Zero-copy for buffers (array.array('d'), ndarray); a list is converted.
    """
    if isinstance(data, np.ndarray):
        arr = data.astype(np.float64, copy=False).reshape(-1)
    else:
        try:
            view = memoryview(data).cast('B')
        except TypeError:  # a list, as a hand-built message may hold
            arr = np.asarray(data, np.float64).reshape(-1)
        else:
            if view.nbytes % 8:
                raise ValueError(f'float64 data of {view.nbytes} bytes is not a multiple of 8')
            arr = np.frombuffer(view, np.float64)
    off = int(data_offset)
    if off < 0 or off > arr.shape[0]:
        raise ValueError(f'layout.data_offset {off} is outside the {arr.shape[0]} values')
    return arr[off:]


def _check_len(arr: np.ndarray, n: int, version: int, what: str) -> None:
    if arr.shape[0] != n:
        raise ValueError(f'{what}: layout version {version} has {n} values, '
                         f'got {arr.shape[0]}')


def _bytes_view(data: Any) -> np.ndarray:
    """Return a flat uint8 view of ``data`` (bytes, array.array, memoryview, ndarray)."""
    if isinstance(data, np.ndarray):
        return np.ascontiguousarray(data).reshape(-1).view(np.uint8)
    try:
        return np.frombuffer(memoryview(data).cast('B'), np.uint8)
    except TypeError:  # a list of ints, as a hand-built message may hold
        return np.asarray(data, dtype=np.uint8).reshape(-1)


def _check_version(arr: np.ndarray, expected: int, what: str) -> None:
    if arr.shape[0] == 0 or arr[0] != expected:
        got = arr[0] if arr.shape[0] else 'nothing'
        raise ValueError(f'{what}: layout version {got} not supported, expected {expected}')


def _count(x: float, name: str) -> int:
    if not math.isfinite(x) or x < 0 or x != int(x):
        raise ValueError(f'{name} must be a non-negative integer, got {x!r}')
    return int(x)


def _flag(x: float, name: str) -> bool:
    if x not in (0.0, 1.0):
        raise ValueError(f'{name} must be 0 or 1, got {x!r}')
    return bool(x)


# ----------------------------------------------------------------------------------------------
# Geometry (two_view/geometry)

GEOMETRY_LAYOUT_VERSION = 1
GEOMETRY_FIELDS: tuple[tuple[str, int], ...] = (
    ('version', 1), ('stamp_sec', 1), ('n_matches', 1), ('F', 9), ('H', 9),
    ('e_cx', 1), ('e_tx', 1), ('f_inliers', 1), ('h_inliers', 1),
    ('f_residual_px', 1), ('h_residual_px', 1), ('parallax_px', 1), ('epipole_jump_px', 1),
    ('f_valid', 1), ('h_valid', 1),
)
GEOMETRY_LEN = sum(n for _, n in GEOMETRY_FIELDS)  # 31
GEOMETRY_DIMS: tuple[Dim, ...] = _dims(GEOMETRY_FIELDS)
REASON_PREFIX = 'reason:'
H22_TOL = 1e-6

# Offsets of each geometry field in the flat array (one place, derived from the table).
_GO: dict[str, int] = {}
_off = 0
for _name, _n in GEOMETRY_FIELDS:
    _GO[_name] = _off
    _off += _n
del _off, _name, _n
_GN: dict[str, int] = dict(GEOMETRY_FIELDS)


def geometry_dims(reason: str = '') -> list[Dim]:
    """``layout.dim`` for a geometry message: the field labels plus the reason (size 0)."""
    return list(GEOMETRY_DIMS) + [(REASON_PREFIX + str(reason), 0, 0)]


def reason_from_labels(labels: Sequence[str]) -> str:
    """Return the ``reason`` carried in the dim labels ('' when absent)."""
    for lab in labels:
        if lab.startswith(REASON_PREFIX):
            return lab[len(REASON_PREFIX):]
    return ''


def _check_geometry(a: np.ndarray, what: str) -> None:
    """Validate a flat geometry array (31,) against the layout rules; raise ValueError."""
    if not math.isfinite(a[_GO['stamp_sec']]):
        raise ValueError(f'{what}: stamp_sec must be finite, got {a[_GO["stamp_sec"]]!r}')
    n = _count(a[_GO['n_matches']], 'n_matches')
    for name in ('f_inliers', 'h_inliers'):
        k = _count(a[_GO[name]], name)
        if k > n:
            raise ValueError(f'{what}: {name} = {k} exceeds n_matches = {n}')
    f_valid = _flag(a[_GO['f_valid']], 'f_valid')
    h_valid = _flag(a[_GO['h_valid']], 'h_valid')
    if f_valid:
        for name in ('F', 'e_cx', 'e_tx', 'f_residual_px'):
            vals = a[_GO[name]:_GO[name] + _GN[name]]
            if not np.all(np.isfinite(vals)):
                raise ValueError(f'{what}: f_valid = 1 but {name} is not finite: {vals}')
    if h_valid:
        for name in ('H', 'h_residual_px'):
            vals = a[_GO[name]:_GO[name] + _GN[name]]
            if not np.all(np.isfinite(vals)):
                raise ValueError(f'{what}: h_valid = 1 but {name} is not finite: {vals}')
        h22 = a[_GO['H'] + 4]
        if abs(h22 - 1.0) > H22_TOL:
            raise ValueError(f'{what}: h_valid = 1 but H is not normalised to h22 = 1 '
                             f'(h22 = {h22!r})')


def geometry_to_array(g: TwoViewGeometry) -> np.ndarray:
    """Encode a TwoViewGeometry as a flat float64 array (31,) of layout version 1 (validated)."""
    a = np.empty(GEOMETRY_LEN, np.float64)
    a[0] = GEOMETRY_LAYOUT_VERSION
    a[_GO['stamp_sec']] = g.stamp
    a[_GO['n_matches']] = g.n_matches
    F = np.asarray(g.F, np.float64)
    H = np.asarray(g.H, np.float64)
    if F.shape != (3, 3) or H.shape != (3, 3):
        raise ValueError(f'F and H must be (3, 3), got {F.shape} and {H.shape}')
    a[_GO['F']:_GO['F'] + 9] = F.reshape(9)
    a[_GO['H']:_GO['H'] + 9] = H.reshape(9)
    for name in ('e_cx', 'e_tx', 'f_inliers', 'h_inliers', 'f_residual_px', 'h_residual_px',
                 'parallax_px', 'epipole_jump_px'):
        a[_GO[name]] = getattr(g, name)
    a[_GO['f_valid']] = 1.0 if g.f_valid else 0.0
    a[_GO['h_valid']] = 1.0 if g.h_valid else 0.0
    _check_geometry(a, 'geometry')
    return a


def geometry_from_array(a: Any, reason: str = '') -> TwoViewGeometry:
    """Flat array (31,) of layout version 1 -> TwoViewGeometry; ``ValueError`` if malformed."""
    arr = np.asarray(a, dtype=np.float64).reshape(-1)
    _check_version(arr, GEOMETRY_LAYOUT_VERSION, 'geometry')
    _check_len(arr, GEOMETRY_LEN, GEOMETRY_LAYOUT_VERSION, 'geometry')
    _check_geometry(arr, 'geometry')
    return TwoViewGeometry(
        stamp=float(arr[_GO['stamp_sec']]),
        n_matches=int(arr[_GO['n_matches']]),
        F=arr[_GO['F']:_GO['F'] + 9].reshape(3, 3).copy(),
        H=arr[_GO['H']:_GO['H'] + 9].reshape(3, 3).copy(),
        e_cx=float(arr[_GO['e_cx']]),
        e_tx=float(arr[_GO['e_tx']]),
        f_inliers=int(arr[_GO['f_inliers']]),
        h_inliers=int(arr[_GO['h_inliers']]),
        f_residual_px=float(arr[_GO['f_residual_px']]),
        h_residual_px=float(arr[_GO['h_residual_px']]),
        parallax_px=float(arr[_GO['parallax_px']]),
        epipole_jump_px=float(arr[_GO['epipole_jump_px']]),
        f_valid=bool(arr[_GO['f_valid']]),
        h_valid=bool(arr[_GO['h_valid']]),
        reason=str(reason),
    )


# ----------------------------------------------------------------------------------------------
# Servo state (servo/state)

SERVO_STATE_LAYOUT_VERSION = 3
SERVO_STATE_FIELDS: tuple[str, ...] = (
    'version', 'stamp', 't_servo', 'phase_code', 'delta', 'e_cx', 'e_tx', 'e_cx_d', 'e_tx_d',
    'h13', 'h33', 'h13_d', 'h33_d', 'v', 'w', 'converged', 'end_code',
    'd_over_nz_est', 'alpha_x_est',
)
SERVO_STATE_LEN = len(SERVO_STATE_FIELDS)  # 19
# Every version's fields are the first ones of SERVO_STATE_FIELDS: version -> their number
SERVO_STATE_LENS: dict[int, int] = {1: 16, 2: 17, SERVO_STATE_LAYOUT_VERSION: SERVO_STATE_LEN}
SERVO_STATE_V1_LEN = SERVO_STATE_LENS[1]  # version 1: no end_code
SERVO_STATE_V2_LEN = SERVO_STATE_LENS[2]  # version 2: no d_over_nz_est, alpha_x_est
# what an older version's missing fields decode as: not ended, not estimated
_STATE_ADDED = {'end_code': -1.0, 'd_over_nz_est': math.nan, 'alpha_x_est': math.nan}
assert tuple(_STATE_ADDED) == SERVO_STATE_FIELDS[SERVO_STATE_V1_LEN:]
SERVO_STATE_DIMS: tuple[Dim, ...] = _dims([(f, 1) for f in SERVO_STATE_FIELDS])


def state_reason(state: Mapping[str, Any] | Any) -> str:
    """The ``reason`` of a servo state (mapping or object) that travels in a dim label."""
    return str(_state_get(state, 'reason', '') or '')


def state_dims(reason: str = '') -> list[Dim]:
    """``layout.dim`` for a servo-state message: the field labels, then the reason if any."""
    dims = list(SERVO_STATE_DIMS)
    if reason:
        dims.append((REASON_PREFIX + str(reason), 0, 0))
    return dims


# phase_code -> name, the names ``core.servo`` gives its phases in first-use order (a test
# pins the codes). 'pre' is the orientation pre-phase 0 <= t <= T1 (eq. 6 / eq. 12),
# 'tracking' T1 < t <= T2 (eq. 4-5 / eq. 10-11), 'final' t > T2 (desired outputs at 0).
SERVO_PHASES: tuple[str, ...] = tuple(dict.fromkeys(_SERVO_PHASE_OF.values()))
# ``delta``, the paper's switching variable, as the controller defines it
DELTA_EPIPOLAR, DELTA_HOMOGRAPHY, DELTA_NONE = EPIPOLAR, HOMOGRAPHY, NO_MODEL
_REQUIRED_FINITE = ('stamp', 't_servo', 'v', 'w')
_OPTIONAL_NAN = ('e_cx', 'e_tx', 'e_cx_d', 'e_tx_d', 'h13', 'h33', 'h13_d', 'h33_d',
                 'd_over_nz_est', 'alpha_x_est')


def phase_code(phase: str | int) -> int:
    """Return the integer code of a phase name of ``SERVO_PHASES`` (or of its code)."""
    if isinstance(phase, str):
        if phase not in SERVO_PHASES:
            raise ValueError(f'unknown servo phase {phase!r}; known: {SERVO_PHASES}')
        return SERVO_PHASES.index(phase)
    if not (math.isfinite(phase) and int(phase) == phase and 0 <= phase < len(SERVO_PHASES)):
        raise ValueError(f'phase_code must be an integer in [0, {len(SERVO_PHASES)}), '
                         f'got {phase!r}')
    return int(phase)


def _state_get(state: Any, name: str, default: Any) -> Any:
    if isinstance(state, Mapping):
        return state.get(name, default)
    return getattr(state, name, default)


def state_to_array(state: Mapping[str, Any] | Any) -> np.ndarray:
    """Servo state (a mapping or an object with the field attributes) -> float64 (19,) of
    the current layout version.

    Required: ``stamp``, ``t_servo``, ``v``, ``w``, ``delta`` and ``phase`` (a name of
    ``SERVO_PHASES``) or ``phase_code``. The outputs and the estimates default to NaN,
    ``converged`` to False, ``end_reason`` (a name of ``core.outcome.END_REASONS``, or ''
    while running) to ''.
    """
    if dataclasses.is_dataclass(state) and not isinstance(state, type):
        state = dataclasses.asdict(state)
    missing = [k for k in ('stamp', 't_servo', 'v', 'w', 'delta')
               if _state_get(state, k, None) is None]
    phase = _state_get(state, 'phase_code', None)
    if phase is None:
        phase = _state_get(state, 'phase', None)
    if phase is None:
        missing.append('phase')
    if missing:
        raise ValueError(f'servo state is missing {missing}')
    a = np.full(SERVO_STATE_LEN, np.nan)
    a[0] = SERVO_STATE_LAYOUT_VERSION
    a[SERVO_STATE_FIELDS.index('phase_code')] = phase_code(phase)
    for name in _REQUIRED_FINITE + ('delta',) + _OPTIONAL_NAN:
        val = _state_get(state, name, float('nan'))
        a[SERVO_STATE_FIELDS.index(name)] = float('nan') if val is None else float(val)
    converged = _state_get(state, 'converged', False)
    a[SERVO_STATE_FIELDS.index('converged')] = 1.0 if converged else 0.0
    a[SERVO_STATE_FIELDS.index('end_code')] = end_code(_state_get(state, 'end_reason', '') or '')
    _check_state(a)
    return a


def end_code(reason: str) -> int:
    """``end_code`` of a servo-state message: -1 for '' (running), else the reason's index."""
    if not reason:
        return -1
    return END_REASONS.index(check_reason(reason))


def _check_state(a: np.ndarray) -> None:
    """The rules of a full-length state array (an older version's padded first)."""
    for name in _REQUIRED_FINITE:
        val = a[SERVO_STATE_FIELDS.index(name)]
        if not math.isfinite(val):
            raise ValueError(f'servo state: {name} must be finite, got {val!r}')
    delta = a[SERVO_STATE_FIELDS.index('delta')]
    if delta not in (DELTA_EPIPOLAR, DELTA_HOMOGRAPHY, DELTA_NONE):
        raise ValueError(f'servo state: delta must be 1 (epipolar), 0 (homography) or -1 '
                         f'(none), got {delta!r}')
    phase_code(a[SERVO_STATE_FIELDS.index('phase_code')])
    _flag(a[SERVO_STATE_FIELDS.index('converged')], 'converged')
    code = a[SERVO_STATE_FIELDS.index('end_code')]
    if not (math.isfinite(code) and int(code) == code and -1 <= code < len(END_REASONS)):
        raise ValueError(f'servo state: end_code must be -1 or an index of {END_REASONS}, '
                         f'got {code!r}')


def state_from_array(a: Any) -> dict[str, Any]:
    """Float64 (19,) of layout version 3, or (17,) of version 2 or (16,) of version 1 ->
    dict of all the current version's fields (without ``version``), those an older version
    lacks as ``_STATE_ADDED`` says (NaN, ``end_code`` -1).

    Adds ``phase`` (the name) and ``end_reason`` ('' while running); ``phase_code``, ``delta``
    and ``end_code`` are ints, ``converged`` a bool.
    """
    arr = np.asarray(a, dtype=np.float64).reshape(-1)
    version = next((v for v in SERVO_STATE_LENS if arr.size and arr[0] == v), None)
    if version is None:
        _check_version(arr, SERVO_STATE_LAYOUT_VERSION, 'servo state')
    n = SERVO_STATE_LENS[version]
    _check_len(arr, n, version, 'servo state')
    if n < SERVO_STATE_LEN:  # an older version: the fields it lacks, as not known
        arr = np.concatenate([arr, [_STATE_ADDED[f] for f in SERVO_STATE_FIELDS[n:]]])
    _check_state(arr)
    out: dict[str, Any] = {name: float(arr[i]) for i, name in enumerate(SERVO_STATE_FIELDS)}
    del out['version']
    out['phase_code'] = int(out['phase_code'])
    out['phase'] = SERVO_PHASES[out['phase_code']]
    out['delta'] = int(out['delta'])
    out['converged'] = bool(out['converged'])
    out['end_code'] = int(out['end_code'])
    out['end_reason'] = END_REASONS[out['end_code']] if out['end_code'] >= 0 else ''
    return out


# ----------------------------------------------------------------------------------------------
# Matches (two_view/matches, PointCloud2)

POINTFIELD_FLOAT32 = 7  # sensor_msgs/PointField.FLOAT32
MATCH_FIELD_NAMES: tuple[str, ...] = ('u_cur', 'v_cur', 'u_tgt', 'v_tgt', 'score')
MATCHES_POINT_STEP = 20


class FieldSpec(NamedTuple):
    """A sensor_msgs/PointField: name, byte offset, datatype code, count."""

    name: str
    offset: int
    datatype: int
    count: int


MATCH_FIELDS: tuple[FieldSpec, ...] = tuple(
    FieldSpec(n, 4 * i, POINTFIELD_FLOAT32, 1) for i, n in enumerate(MATCH_FIELD_NAMES))


def matches_to_cloud_bytes(cur: Any, tgt: Any, score: Any | None = None
                           ) -> tuple[bytes, tuple[FieldSpec, ...]]:
    """Pixel matches -> (PointCloud2 data, fields): ``cur``, ``tgt`` (N, 2), ``score`` (N,).

    The cloud is height 1, width N, point_step 20, row_step 20 N, little-endian, dense.
    ``score`` defaults to zeros. Non-finite values raise ``ValueError``.
    """
    c = np.asarray(cur, np.float32).reshape(-1, 2)
    t = np.asarray(tgt, np.float32).reshape(-1, 2)
    n = c.shape[0]
    s = np.zeros(n, np.float32) if score is None else np.asarray(score, np.float32).reshape(-1)
    if t.shape[0] != n or s.shape[0] != n:
        raise ValueError(f'matches: {n} current, {t.shape[0]} target points and '
                         f'{s.shape[0]} scores; they must agree')
    # The fields are contiguous float32 at 0, 4, ... 16: a point is a row of this (N, 5).
    rows = np.empty((n, 5), '<f4')
    rows[:, 0:2], rows[:, 2:4], rows[:, 4] = c, t, s
    bad = ~np.isfinite(rows).all(axis=1)
    if bad.any():
        raise ValueError(f'matches: {int(bad.sum())} of {n} rows are not finite '
                         '(the cloud must be dense)')
    return rows.tobytes(), MATCH_FIELDS


def _field(f: Any) -> FieldSpec:
    if hasattr(f, 'name'):
        return FieldSpec(str(f.name), int(f.offset), int(f.datatype), int(f.count))
    name, offset, datatype, count = f
    return FieldSpec(str(name), int(offset), int(datatype), int(count))


def matches_from_cloud(fields: Sequence[Any], point_step: int, width: int, height: int,
                       data: Any, is_bigendian: bool = False
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """PointCloud2 parts -> (cur (N, 2) float32, tgt (N, 2) float32, score (N,) float32).

    ``fields`` are PointField-like objects or (name, offset, datatype, count) tuples.
    Raises ``ValueError`` on missing fields, a datatype other than FLOAT32, fields outside
    the point, a data size other than point_step * width * height, or non-finite rows.
    """
    specs = {}
    for f in fields:
        fs = _field(f)
        specs[fs.name] = fs
    missing = [n for n in MATCH_FIELD_NAMES if n not in specs]
    if missing:
        raise ValueError(f'matches cloud: missing fields {missing}; has {sorted(specs)}')
    point_step, width, height = int(point_step), int(width), int(height)
    if point_step <= 0 or width < 0 or height < 0:
        raise ValueError(f'matches cloud: invalid point_step {point_step}, '
                         f'width {width}, height {height}')
    for name in MATCH_FIELD_NAMES:
        fs = specs[name]
        if fs.datatype != POINTFIELD_FLOAT32:
            raise ValueError(f'matches cloud: field {name!r} has datatype {fs.datatype}, '
                             f'expected FLOAT32 ({POINTFIELD_FLOAT32})')
        if fs.count != 1:
            raise ValueError(f'matches cloud: field {name!r} has count {fs.count}, expected 1')
        if fs.offset < 0 or fs.offset + 4 > point_step:
            raise ValueError(f'matches cloud: field {name!r} at offset {fs.offset} does not '
                             f'fit in point_step {point_step}')
    buf = _bytes_view(data)
    nbytes = buf.nbytes
    n = width * height
    if nbytes != n * point_step:
        raise ValueError(f'matches cloud: data has {nbytes} bytes, expected point_step '
                         f'{point_step} x {width} x {height} = {n * point_step}')
    end = '>' if is_bigendian else '<'
    dt = np.dtype({'names': list(MATCH_FIELD_NAMES), 'formats': [end + 'f4'] * 5,
                   'offsets': [specs[k].offset for k in MATCH_FIELD_NAMES],
                   'itemsize': point_step})
    rec = np.frombuffer(buf, dtype=dt, count=n)
    cur = np.stack([rec['u_cur'], rec['v_cur']], axis=1).astype(np.float32)
    tgt = np.stack([rec['u_tgt'], rec['v_tgt']], axis=1).astype(np.float32)
    score = rec['score'].astype(np.float32)
    bad = ~(np.isfinite(cur).all(1) & np.isfinite(tgt).all(1) & np.isfinite(score))
    if bad.any():
        raise ValueError(f'matches cloud: {int(bad.sum())} of {n} points are not finite '
                         f'(first at index {int(np.argmax(bad))})')
    return cur, tgt, score


# ----------------------------------------------------------------------------------------------
# Images

DEFAULT_MAX_PIXELS = 4096 * 4096


class Encoding(NamedTuple):
    channels: int
    dtype: str  # numpy base type, byte order applied from is_bigendian


ENCODINGS: dict[str, Encoding] = {
    'rgb8': Encoding(3, 'u1'), 'bgr8': Encoding(3, 'u1'),
    'rgba8': Encoding(4, 'u1'), 'bgra8': Encoding(4, 'u1'),
    'mono8': Encoding(1, 'u1'), 'mono16': Encoding(1, 'u2'),
    '8UC1': Encoding(1, 'u1'), '8UC3': Encoding(3, 'u1'), '8UC4': Encoding(4, 'u1'),
    '16UC1': Encoding(1, 'u2'),
}


def encoding_info(encoding: str) -> Encoding:
    try:
        return ENCODINGS[encoding]
    except KeyError:
        raise ValueError(f'unsupported image encoding {encoding!r}; supported: '
                         f'{sorted(ENCODINGS)}') from None


def image_to_array(height: int, width: int, encoding: str, step: int, data: Any,
                   is_bigendian: bool = False, *, max_pixels: int = DEFAULT_MAX_PIXELS
                   ) -> np.ndarray:
    """sensor_msgs/Image parts -> a zero-copy numpy view, (H, W) mono or (H, W, C) colour.

    Row padding (``step > width * bpp``) is skipped by the strides, so the view may be
    non-contiguous; it is read-only when ``data`` is immutable (bytes). Channel order is
    the encoding's (rgb8 stays RGB). Raises ``ValueError`` on an unknown encoding, a zero
    size or more than ``max_pixels`` pixels, ``step < width * bpp`` or
    ``len(data) != step * height``.
    """
    enc = encoding_info(encoding)
    height, width, step = int(height), int(width), int(step)
    if height <= 0 or width <= 0:
        raise ValueError(f'image size must be positive, got {width}x{height}')
    if height * width > max_pixels:
        raise ValueError(f'image {width}x{height} = {width * height} pixels exceeds the '
                         f'limit of {max_pixels}')
    dtype = np.dtype(('>' if is_bigendian else '<') + enc.dtype)
    bpp = enc.channels * dtype.itemsize
    if step < width * bpp:
        raise ValueError(f'image step {step} is less than width {width} x {bpp} bytes per '
                         f'pixel ({encoding})')
    buf = _bytes_view(data)
    nbytes = buf.nbytes
    if nbytes != step * height:
        raise ValueError(f'image data has {nbytes} bytes, expected step {step} x height '
                         f'{height} = {step * height} ({encoding} {width}x{height})')
    if enc.channels == 1:
        shape: tuple[int, ...] = (height, width)
        strides: tuple[int, ...] = (step, dtype.itemsize)
    else:
        shape = (height, width, enc.channels)
        strides = (step, bpp, dtype.itemsize)
    return np.ndarray(shape, dtype=dtype, buffer=buf, offset=0, strides=strides)


def array_to_image_fields(arr: np.ndarray, encoding: str) -> dict[str, Any]:
    """Numpy image -> dict(height, width, encoding, step, data (bytes), is_bigendian).

    ``arr``: (H, W) or (H, W, 1) for mono encodings, (H, W, C) for colour, with the
    encoding's dtype (uint8, or uint16 for mono16). Rows are packed (no padding); data is in
    this machine's byte order, which ``is_bigendian`` states.
    """
    enc = encoding_info(encoding)
    a = np.asarray(arr)
    if a.ndim == 3 and a.shape[2] == 1 and enc.channels == 1:
        a = a[:, :, 0]
    want = (2,) if enc.channels == 1 else (3,)
    if a.ndim not in want or (enc.channels > 1 and a.shape[2] != enc.channels):
        raise ValueError(f'{encoding} needs an array of shape '
                         f'{"(H, W)" if enc.channels == 1 else f"(H, W, {enc.channels})"}, '
                         f'got {a.shape}')
    if a.dtype.newbyteorder('=') != np.dtype(enc.dtype):
        raise ValueError(f'{encoding} needs dtype {np.dtype(enc.dtype)}, got {a.dtype}')
    h, w = a.shape[:2]
    if h == 0 or w == 0:
        raise ValueError(f'image size must be positive, got {w}x{h}')
    native = a.astype(a.dtype.newbyteorder('='), copy=False)
    big = sys.byteorder == 'big' and native.dtype.itemsize > 1
    return {'height': int(h), 'width': int(w), 'encoding': encoding,
            'step': int(w * enc.channels * a.dtype.itemsize),
            'data': np.ascontiguousarray(native).tobytes(), 'is_bigendian': int(big)}


# ----------------------------------------------------------------------------------------------
# CameraInfo


def camera_from_k(k: Sequence[float], width: int, height: int) -> PinholeCamera:
    """Build a PinholeCamera from CameraInfo ``k`` (9, row-major 3x3), width, height.

    Raises ``ValueError`` for an uncalibrated (all-zero) K, non-finite entries, a
    non-positive focal length, skew or a last row other than (0, 0, 1), or a zero size.
    """
    K = np.asarray(k, np.float64).reshape(-1)
    if K.shape[0] != 9:
        raise ValueError(f'camera_info k must have 9 values, got {K.shape[0]}')
    if not np.all(np.isfinite(K)):
        raise ValueError(f'camera_info k has non-finite values: {K.tolist()}')
    if not np.any(K):
        raise ValueError('camera_info k is all zeros (uncalibrated camera)')
    K = K.reshape(3, 3)
    if K[2, 2] != 0 and K[2, 2] != 1.0:
        K = K / K[2, 2]
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f'camera_info focal lengths must be positive, got fx={K[0, 0]}, '
                         f'fy={K[1, 1]}')
    if abs(K[0, 1]) > 1e-9 * K[0, 0] or K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 \
            or K[2, 2] != 1.0:
        raise ValueError(f'camera_info k must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], '
                         f'got {K.tolist()}')
    if int(width) <= 0 or int(height) <= 0:
        raise ValueError(f'camera_info size must be positive, got {width}x{height}')
    return PinholeCamera.from_K(K, int(width), int(height))


def camera_to_k_p(cam: PinholeCamera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the CameraInfo (k (9,), r (9,) identity, p (12,) = [K | 0]) of a camera."""
    K = cam.K
    P = np.zeros((3, 4))
    P[:, :3] = K
    return K.reshape(9).copy(), np.eye(3).reshape(9), P.reshape(12)


RGB_ENCODINGS = ('rgb8', 'rgba8')  # colour encodings in RGB order (the others are BGR or mono)


def matcher_input(arr: np.ndarray, encoding: str) -> tuple[np.ndarray, bool]:
    """An image array of ``encoding`` -> ((H, W[, 3]) uint8 without alpha, is_rgb).

    uint16 images are scaled to 8 bits; ``is_rgb`` tells ``FeatureMatcher`` the channel order.
    """
    a = np.asarray(arr)
    if a.ndim == 3 and a.shape[2] == 4:
        a = a[:, :, :3]
    if a.dtype != np.uint8:
        a = (a.astype(np.float64) / 257.0).round().astype(np.uint8)
    return np.ascontiguousarray(a), encoding in RGB_ENCODINGS


# ----------------------------------------------------------------------------------------------
# std_srvs/Trigger responses

TRIGGER_TEXT = 'text'


def trigger_message(text: str, /, **fields: Any) -> str:
    """A Trigger response ``message``: JSON ``{"text": text, **fields}``.

    ``fields`` are JSON values (numbers, strings, booleans); a non-finite number raises
    ``ValueError``, as does a field named ``text``.
    """
    if TRIGGER_TEXT in fields:
        raise ValueError(f'{TRIGGER_TEXT!r} is the human-readable field, not a data field')
    return json.dumps({TRIGGER_TEXT: str(text), **fields}, allow_nan=False)


def parse_trigger_message(message: str) -> dict[str, Any]:
    """Decode a Trigger response ``message`` of ``trigger_message``; ``ValueError`` unless it is
    a JSON object with a string ``text``."""
    try:
        out = json.loads(message)
    except json.JSONDecodeError as exc:
        raise ValueError(f'trigger response is not JSON ({exc}): {message!r}') from None
    if not isinstance(out, dict) or not isinstance(out.get(TRIGGER_TEXT), str):
        raise ValueError(f'trigger response must be a JSON object with a string '
                         f'{TRIGGER_TEXT!r}, got {message!r}')
    return out
