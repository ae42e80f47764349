"""What each pipeline parameter means: its unit, its description and, where there is one, the
paper's equation. The one table of that fact.

The rest of a parameter's schema lives where it is enforced, each once: the default is the
config dataclass's field (``core.params.SECTIONS``), the closed range is ``core.ranges.RANGES``,
the choices of a string field are the constants its dataclass checks. This module joins them:

- :func:`describe` is the ROS ParameterDescriptor's description (``ros2 param describe``);
- :func:`params_table` is the README's parameter table;
- :func:`wildcard_yaml` is the ``/**`` block of ``config/twoview_servo.yaml``.

``python -m twoview_servo_ros.devtools.docs`` writes the README table and the YAML block
from here, and ``test/test_schema.py`` checks that the committed files, the dataclasses, the
ranges and the nodes' descriptors agree with this table.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

from .estimation import F_METHODS, H_METHODS
from .ranges import RANGES
from .switching import POLICIES


@dataclass(frozen=True)
class Doc:
    """``unit`` ('' for a pure number, a flag or a name), ``text`` (one line, what and why),
    ``choices`` (the values a string field takes; None where not fixed here)."""

    unit: str
    text: str
    choices: Optional[tuple[str, ...]] = None


_C, _P, _E, _M, _T = 'controller.', 'policy.', 'estimator.', 'matcher.', 'mount.'

#: dotted parameter name -> its documentation. Every field of every section has one entry.
DOCS: dict[str, Doc] = {
    # -- controller: timing and the gains of Table 1
    _C + 'T1': Doc('s', 'end of the pre-phase (eq. 6, 12); 0 skips it'),
    _C + 'T2': Doc('s', 'time at which the outputs reach their goal (eq. 4, 5, 10, 11)'),
    _C + 'k_c': Doc('1/s', 'gain on e_cx, epipolar law (Table 1)'),
    _C + 'k_t': Doc('1/s', 'gain on e_tx, epipolar law (Table 1)'),
    _C + 'k_13': Doc('1/s', 'gain on h13, homography law (Table 1)'),
    _C + 'k_33': Doc('1/s', 'gain on h33, homography law (Table 1)'),
    _C + 'rho': Doc('m', 'magnitude of the constant that replaces the unknown distance '
                         '(Table 1)'),
    _C + 'rho_mode': Doc('', 'constant: rho as set; homography: the distance measured from H '
                             '(eq. 9), at least rho_min', ('constant', 'homography')),
    _C + 'rho_min': Doc('m', 'least distance taken from H with rho_mode homography'),
    _C + 'd_over_nz': Doc('m', 'd_pi / n_z of the scene plane (eq. 9), negative for a plane '
                               'ahead; the prior of scale_online'),
    _C + 'epipolar_increment': Doc('', 'pre-phase rise of e_tx: e_tx^d(T1/2) = (1 + increment) '
                                       'e_tx(0) (eq. 6; the paper: 10 %)'),
    _C + 'h13_T1_ratio': Doc('', "h13^d(T1) / h13(0) with h13_goal 'paper' (eq. 12: -2/3)"),
    _C + 'h13_goal': Doc('', "paper: h13^d(T1) = h13_T1_ratio h13(0); psi: h13^d(T1) = "
                             "h13_psi_gain alpha_x psi(0), whatever the plane distance",
                         ('paper', 'psi')),
    _C + 'h13_psi_gain': Doc('', 'c = h13 / (alpha_x psi) aimed at by h13_goal psi; above 1 '
                                 'the robot closes on the target axis (eq. 10)'),
    _C + 'h13_taper': Doc('', 'fade eq. 10 out over the last horizon_min_s before T2'),
    _C + 'pre_phase': Doc('', 'run the pre-phase of section 3.3 / eq. 12 when it is needed'),
    _C + 'psi_min_deg': Doc('deg', 'a line-of-sight angle psi below this counts as zero '
                                   '(no pre-phase for h13_goal psi)'),
    _C + 'psi_filter': Doc('', 'smoothing of psi and its rate (1: none)'),
    _C + 'blend_s': Doc('s', 'fade-out of the continuity offset after a switch (section 5)'),
    _C + 'horizon_min_s': Doc('s', 'least time left to the homography law when it starts '
                                   'late'),
    _C + 'e_singular_px': Doc('px', '|e_cx| under which L_F counts as singular: homography '
                                    'law (Prop. 6.1)'),
    _C + 'output_filter': Doc('', 'alpha-beta tracking gain of the measured outputs (1: none)'),
    # -- controller: the end phase (posture law on the pose from H)
    _C + 'homography_law': Doc('', 'pose: posture law on the pose from H (eq. 9); paper: '
                                   'Table 1 with eq. 10-12', ('pose', 'paper')),
    _C + 'pose_gamma': Doc('1/s', 'posture law, v = gamma e cos(a) (Aicardi et al. 1995)'),
    _C + 'pose_k': Doc('1/s', 'posture law, w = k a + gamma cos(a) sin(a) / a (a + h theta)'),
    _C + 'pose_h': Doc('', 'posture law, weight of the heading theta in w'),
    _C + 'pose_e0': Doc('', "the goal's bearing fades out within about e0, this fraction of "
                            'the plane distance (-d_over_nz: 7 cm at 8 m, or the learnt one '
                            'in use where farther)'),
    _C + 'pose_fade': Doc('', 'quartic: the bearing fades as (e / e0)^4; hold: none within '
                              'e0, all beyond 2 e0', ('quartic', 'hold')),
    _C + 'pose_blend_s': Doc('s', 'fade-out of the continuity offset of the posture law'),
    _C + 'pose_filter_xz': Doc('', 'pose observer: correction gain of x, z by H (prediction: '
                                   'the command)'),
    _C + 'pose_filter_phi': Doc('', 'pose observer: correction gain of phi'),
    _C + 'pose_phi_epipoles_m': Doc('m', 'the observer takes the heading from the epipoles '
                                         'beyond this distance (0: never)'),
    _C + 'pose_phi_h13': Doc('', 'the observer takes the heading from h13 near the goal '
                                 '(within about e0, pose_e0)'),
    _C + 'focal_online': Doc('', 'posture law: estimate the focal length from H where its '
                                 'plane faces the target camera (a bad calibration)'),
    _C + 'focal_prior': Doc('', 'weight of the configured focal length in that estimate'),
    _C + 'focal_band': Doc('', 'use the estimate once it is more than this fraction off the '
                               'configured one (noise reads 3-7 %)'),
    _C + 'focal_margin': Doc('', 'posture law: shorten an estimated focal length in use by '
                                 'its distance from the configured one, at most this fraction'),
    _C + 'scale_online': Doc('', 'estimate d_pi / n_z from the commanded motion '
                                 '(core/scale.py) and use it from the start; d_over_nz is '
                                 'its prior'),
    _C + 'scale_band': Doc('', 'without scale_online, use that estimate once it puts the plane '
                               'more than this fraction farther than d_over_nz (a prior too '
                               'short slows the end phase); 3: never'),
    _C + 'converge_pose_m': Doc('m', 'verdict, posture law: the farthest it accepts (observed '
                                     'pose), once parked there for 5 converge_hold_s; half of '
                                     'it for 5 converge_hold_s, a quarter for one'),
    _C + 'converge_phi_deg': Doc('deg', 'verdict, posture law: and inside this heading (the '
                                        'same three tiers)'),
    _C + 'converge_h13_px': Doc('px', "verdict, homography_law 'paper': |h13| inside this"),
    _C + 'converge_h33': Doc('', "verdict, homography_law 'paper': |h33 - 1| inside this"),
    _C + 'converge_hold_s': Doc('s', 'how long the verdict waits inside the inner tier'),
    _C + 'reapproach_e0': Doc('', 'parked beside the goal, back off to a point this many '
                                  'fade distances (pose_e0) behind it and re-approach (0: '
                                  'never)'),
    _C + 'reapproach_after_s': Doc('s', 'parked beside the goal (outside the tolerances) this '
                                        'long before backing off'),
    _C + 'reapproach_max': Doc('', 'back-offs at most per run'),
    _C + 'give_up_s': Doc('s', 'no valid model for this long: the run ends (no_model or '
                               'target_lost) and the robot stops'),
    # -- policy: which model drives (section 5)
    _P + 'name': Doc('', 'how the model is selected: inlier support, parallax, epipole '
                         'jumps, a fixed schedule, or one law alone', tuple(POLICIES)),
    _P + 'inlier_margin': Doc('', 'inliers: epipolar from (1 + margin) x H support on, '
                                  'homography again below (1 + margin / 2) x'),
    _P + 'parallax_px': Doc('px', 'parallax: epipolar while the off-plane parallax is at '
                                  'least this'),
    _P + 'epipole_jump_px': Doc('px', 'epipole_jump: latch the homography once the epipoles '
                                      'jump more than this'),
    _P + 'schedule_s': Doc('s', 'schedule: the switch times (Fig. 8), increasing'),
    _P + 'schedule_start': Doc('', 'schedule: the first model (1 epipolar, 0 homography)'),
    _P + 'min_dwell_s': Doc('s', 'least time between two switches of the policy'),
    _P + 'final_homography_s': Doc('s', 'latch the homography law from this time (< 0: '
                                        'final_fraction T2)'),
    _P + 'final_fraction': Doc('', 'latch the homography law from this fraction of T2 '
                                   '(Prop. 6.3)'),
    _P + 'force_degeneracies': Doc('', 'switch away from a degenerate model (e_cx near 0, '
                                       'the end of the motion) whatever the policy says'),
    # -- estimator: F and H by RANSAC
    _E + 'f_method': Doc('', 'planar: the planar-motion F by 3-point RANSAC; the others: '
                             "OpenCV's general F", tuple(F_METHODS)),
    _E + 'f_threshold_px': Doc('px', 'RANSAC inlier threshold of F (distance to the '
                                     'epipolar line)'),
    _E + 'h_method': Doc('', "planar: the 4-unknown H of a vertical plane by 2-point RANSAC "
                             "(eq. 9); the others: OpenCV's general H", tuple(H_METHODS)),
    _E + 'h_threshold_px': Doc('px', 'RANSAC inlier threshold of H (transfer error)'),
    _E + 'confidence': Doc('', 'RANSAC confidence: the iterations stop once it is reached'),
    _E + 'max_iters': Doc('', 'RANSAC iterations at most'),
    _E + 'min_matches': Doc('', 'fewer matches than this: no model this frame'),
    _E + 'min_inliers': Doc('', 'a model with fewer inliers is invalid'),
    _E + 'planar_ratio': Doc('', 'F is degenerate when H explains this fraction of its '
                                 'inliers (planar scene or short baseline)'),
    _E + 'h_prior_keep': Doc('', "keep the last frame's plane while it has this fraction of "
                                 "the best plane's support"),
    _E + 'seed': Doc('', 'RANSAC seed: a seed and a config give the same run'),
    # -- matcher: features and matching
    _M + 'detector': Doc('', 'feature detector (those of the installed OpenCV); SIFT holds '
                             'matches across the scale change of far starts'),
    _M + 'n_features': Doc('', 'strongest keypoints kept per image'),
    _M + 'ratio': Doc('', "Lowe's ratio test: keep a match when d1 / d2 < ratio"),
    _M + 'cross_check': Doc('', "also require the target keypoint's best match to be the "
                                'current one'),
    _M + 'max_matches': Doc('', 'keep the best this many (lowest ratio); 0 keeps all'),
    _M + 'grid_rows': Doc('', 'spread keypoints over a grid of this many rows (1 x 1: off)'),
    _M + 'grid_cols': Doc('', 'and this many columns'),
    _M + 'min_target_features': Doc('', 'fewer target keypoints than this is an error'),
    _M + 'mono': Doc('', 'colour to grey: luma (ITU-R 601), green or mean',
                     ('luma', 'green', 'mean')),
    _M + 'orb_scale_factor': Doc('', 'ORB pyramid scale step'),
    _M + 'orb_n_levels': Doc('', 'ORB pyramid levels (3: better near epipoles, the bench)'),
    _M + 'orb_fast_threshold': Doc('', "ORB's FAST threshold"),
    _M + 'sift_contrast_threshold': Doc('', "SIFT's contrast threshold"),
    _M + 'track_frames': Doc('', "frames a detection's matches are carried by optical flow "
                                 'before the next detection (0: detect in every frame)'),
    _M + 'track_min_fraction': Doc('', "detect sooner when fewer than this fraction of the "
                                       "detection's matches are still tracked"),
    # -- mount: the camera on the base (core/mount.py; REP 103 base_link, URDF rpy)
    _T + 'forward_m': Doc('m', "the optical centre's offset ahead of the wheel axle "
                               '(base_link x): the controller\'s kinematics'),
    _T + 'left_m': Doc('m', "the optical centre's offset to the left of the axle midpoint "
                            '(base_link y)'),
    _T + 'height_m': Doc('m', 'the optical centre above the floor (the simulator; planar '
                              'motion does not need it)'),
    _T + 'roll_deg': Doc('deg', "camera_link's roll about base_link x (URDF rpy): matched "
                                'points are rotated into a level camera'),
    _T + 'pitch_deg': Doc('deg', "camera_link's pitch about y, positive looking down (URDF "
                                 'rpy)'),
    _T + 'yaw_deg': Doc('deg', "camera_link's yaw about z, positive looking left (URDF rpy)"),
}


def _fmt_num(v: float) -> str:
    return str(v) if isinstance(v, int) else f'{v:g}'


def range_text(name: str) -> str:
    """``[lo, hi]`` from ``core.ranges.RANGES``, '' where the parameter has none."""
    rng = RANGES.get(name)
    return f'[{_fmt_num(rng[0])}, {_fmt_num(rng[1])}]' if rng else ''


def describe(name: str, default: Any) -> str:
    """The ROS ParameterDescriptor description of one pipeline parameter."""
    d = DOCS[name]
    parts = [d.text]
    if d.unit:
        parts.append(f'unit {d.unit}')
    if d.choices:
        parts.append('one of ' + ', '.join(d.choices))
    rng = range_text(name)
    if rng:
        parts.append(f'range {rng}')
    parts.append(f'default {default!r}')
    return '; '.join(parts)


def yaml_value(v: Any) -> str:
    """A default as the params YAML writes it, so that rcl reads back the same type."""
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        text = repr(v)
        if 'e' in text and '.' not in text.split('e')[0]:
            text = text.replace('e', '.0e', 1)  # 1e-06 is a YAML string; 1.0e-06 a float
        return text
    if isinstance(v, (list, tuple)):
        return '[' + ', '.join(yaml_value(x) for x in v) + ']'
    return str(v) if v != '' else "''"


def _defaults() -> dict[str, Any]:
    from .params import all_defaults  # params imports this module's neighbours, not this
    return all_defaults()


def params_table() -> str:
    """The README's parameter table (markdown), one row per pipeline parameter."""
    rows = ['| parameter | default | unit | range or choices | meaning |',
            '|---|---|---|---|---|']
    for name, default in _defaults().items():
        d = DOCS[name]
        span = range_text(name) or (', '.join(f'`{c}`' for c in d.choices) if d.choices
                                    else '')
        rows.append(f'| `{name}` | `{yaml_value(default)}` | {d.unit} | {span} | '
                    f'{d.text} |')
    return '\n'.join(rows) + '\n'


YAML_HEADER = """\
# Parameters of the whole pipeline (ROS 2 params file).
# Load with: ros2 run twoview_servo_ros <node> --ros-args --params-file config/twoview_servo.yaml
# The non-ROS tools read the same file: twoview-servo synth --params config/twoview_servo.yaml
# The /** block is written from core/schema.py (python -m twoview_servo_ros.devtools.docs):
# edit the dataclass default, core/ranges.py or core/schema.py, not these lines.
"""


def wildcard_yaml() -> str:
    """The header and the ``/**`` block of the package's params file, every parameter with
    its unit and meaning as a comment."""
    out = [YAML_HEADER.rstrip('\n'), '/**:', '  ros__parameters:']
    section = ''
    for name, default in _defaults().items():
        sec, key = name.split('.', 1)
        if sec != section:
            out.append(f'    {sec}:')
            section = sec
        d = DOCS[name]
        note = f'{d.unit}: {d.text}' if d.unit else d.text
        out.append(f'      {key}: {yaml_value(default)}  # {note}')
    return '\n'.join(out) + '\n'
