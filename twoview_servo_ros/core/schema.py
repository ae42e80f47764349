"""Every parameter of every node: one declaration each, with its default, range or
choices, unit and description. The one table of that fact; no rclpy here.

Two kinds of parameter:

- the pipeline's (``controller.*``, ``policy.*``, ``estimator.*``, ``matcher.*``,
  ``mount.*``), the fields of the core's config dataclasses, which the non-ROS tools use
  too. Their schema lives where it is enforced, each part once: the default is the
  dataclass field's (``core.sections.SECTIONS``), the closed range is ``core.ranges.RANGES``,
  the choices of a string field are the constants its dataclass checks, and :data:`DOCS`
  here gives the unit and the meaning. :func:`pipeline_params` joins them.
- the nodes' own (``camera.*``, ``limits.*``, ``image_transport``, the simulator's and the
  bag nodes'): :data:`NODE_PARAMS`, a :class:`Param` each, with every part written there.
  A parameter several nodes declare (``image_transport``, ``camera.width``) is declared
  once and names each of its nodes; two different parameters of the same name
  (``bag_record``'s and ``bag_play``'s ``topics``) are two declarations.

:data:`NODES` says which config sections each node declares; the nodes declare everything
from here (``nodes.common``), and the strict loader of ``core.params`` checks files against
it. From the same declarations come:

- :func:`describe` / :func:`description`: the ROS ParameterDescriptor's description
  (``ros2 param describe``);
- :func:`params_page`: ``docs/parameters.md``, the parameter table;
- :func:`params_yaml`: the whole package params file, ``config/twoview_servo.yaml``.

``python -m twoview_servo_ros.devtools.docs`` (``make docs``) writes both files from here,
and ``test/test_schema.py`` checks that the committed files, the dataclasses, the ranges and
the nodes' declarations agree with this module.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

import yaml

from .estimation import F_METHODS, H_METHODS
from .p3dx import VelocityLimits
from .ranges import RANGES
from .sections import all_defaults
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


# ----------------------------------------------------------------------------------------------
# The nodes

SIM, MATCHER, ESTIMATOR, CONTROLLER = 'p3dx_sim', 'feature_matcher', 'model_estimator', \
    'switching_controller'
RECORD, PLAY = 'bag_record', 'bag_play'

#: node name -> the config sections it declares (every field of each), in the order of the
#: params file's node sections (the data flow, then the bag tools)
NODES: dict[str, tuple[str, ...]] = {
    SIM: ('mount',),  # the true camera's pose on the simulated base
    MATCHER: ('matcher',),
    ESTIMATOR: ('estimator', 'mount'),
    CONTROLLER: ('controller', 'policy', 'mount'),
    RECORD: (),
    PLAY: (),
}

#: section -> the node whose view of a params file builds that section's config for the
#: non-ROS tools (``core.params.node_configs``). ``mount``: the simulator's, as it has been.
SECTION_NODE: dict[str, str] = {'matcher': MATCHER, 'estimator': ESTIMATOR,
                                'controller': CONTROLLER, 'policy': CONTROLLER, 'mount': SIM}


@dataclass(frozen=True)
class Param:
    """One parameter as its nodes declare it.

    ``name``: dotted, as a params file nests it. ``default``: its ROS type is the default's
    (an array as a tuple here; nodes get a list, :attr:`value`). ``unit``: '' for a pure
    number, a flag or a name. ``text``: one line, what and why. ``range``: closed
    ``(lo, hi)``, the descriptor's range, so rclpy refuses a value outside it (None: none).
    ``choices``: the values a string takes, refused otherwise at declaration (None: not
    fixed). ``nodes``: the nodes that declare it. ``wildcard``: the package params file
    holds it in its ``/**`` block, not in the section of each of its nodes (below).
    """

    name: str
    default: Any
    unit: str
    text: str
    nodes: tuple[str, ...]
    range: Optional[tuple[float, float]] = None
    choices: Optional[tuple[str, ...]] = None
    wildcard: bool = False

    @property
    def value(self) -> Any:
        """The default as a node declares it: a new list for an array."""
        return list(self.default) if isinstance(self.default, tuple) else self.default


# The simulator's default camera: 60 deg over 640 x 480 px (sim.world.CameraSpec). Its
# renderer, TinyRenderer, samples pixel (i, r) at x = i, y = H - 1 - r: the principal point
# of the delivered image is (W / 2, H / 2 - 1) = (320, 239) (sim.world._tiny_renderer_model;
# 239.5 with use_egl). The focal length is the params file's value, which has been the
# nodes' since the file was written.
_FOCAL_PX = 554.2562584220407
_SIM_ESTIMATOR = (SIM, ESTIMATOR)
_LIM = VelocityLimits()
_LIMIT_UNITS = {'v_max': 'm/s', 'w_max': 'rad/s', 'a_max': 'm/s^2', 'alpha_max': 'rad/s^2'}
_LIMIT_TEXT = {'v_max': 'speed', 'w_max': 'turn rate', 'a_max': 'acceleration',
               'alpha_max': 'angular acceleration'}
_LENS_CHOICES = "'' (none), plumb_bob, rational_polynomial or equidistant"

#: every node-level parameter, once, in the order the params file lists them (a dotted
#: group, ``camera.*``, together where its first member is).
#:
#: Where the package params file holds each: ROS 2 lets a node's own section beat every
#: ``/**`` value, also a later file's ``/**`` and a plain ``-p name:=value``. The parameters
#: the file has always held in node sections stay there (the simulator's world, the
#: estimator's and the controller's fallback camera: override them with ``-p
#: <node>:name:=value`` or a node section); those it did not hold are ``wildcard``, in its
#: ``/**`` block, so that a plain ``-p image_transport:=compressed`` or an overlay's ``/**``
#: ``limits`` still takes effect as it did. The bag tools' are in their sections: their
#: ``topics`` are two parameters.
NODE_PARAMS: tuple[Param, ...] = (
    # -- the simulator (p3dx_sim)
    Param('scene', 'mixed', '', 'the simulated world: planar, general, mixed (procedural '
          'textures) or photo (the mixed layout textured with photographs)', (SIM,),
          choices=('planar', 'general', 'mixed', 'photo')),
    Param('seed', 0, '', 'seed of the scene (textures and layout), of the wheel slip and of '
          'the image noise', (SIM,), range=(0, 2**31 - 1)),
    Param('camera_rate_hz', 10.0, 'Hz', 'frames per simulated second', (SIM,),
          range=(0.1, 1000.0)),
    Param('physics_hz', 240.0, 'Hz', 'physics substeps per simulated second', (SIM,),
          range=(10.0, 10000.0)),
    # -- the camera: the estimator's fallback until camera/camera_info arrives, the
    #    controller's focal length until then, the simulator's true camera
    Param('camera.alpha_x', _FOCAL_PX, 'px', "focal length until camera/camera_info "
          "arrives: the estimator's fallback intrinsics, the controller's gains (default: "
          "the simulator's camera)", (ESTIMATOR, CONTROLLER), range=(1.0, 1e5)),
    Param('camera.alpha_y', _FOCAL_PX, 'px', "vertical focal length, the estimator's "
          'fallback until camera/camera_info arrives', (ESTIMATOR,), range=(1.0, 1e5)),
    Param('camera.cx', 320.0, 'px', "principal point x, the estimator's fallback until "
          "camera/camera_info arrives (the simulator's: W / 2)", (ESTIMATOR,),
          range=(0.0, 1e5)),
    Param('camera.cy', 239.0, 'px', "principal point y, the estimator's fallback until "
          "camera/camera_info arrives (the simulator's rendered image: H / 2 - 1)",
          (ESTIMATOR,), range=(0.0, 1e5)),
    Param('camera.width', 640, 'px', "image width: the simulator's images; the estimator's "
          'fallback until camera/camera_info arrives', _SIM_ESTIMATOR, range=(16, 4096)),
    Param('camera.height', 480, 'px', "image height: the simulator's images; the "
          "estimator's fallback until camera/camera_info arrives", _SIM_ESTIMATOR,
          range=(16, 4096)),
    Param('camera.hfov_deg', 60.0, 'deg', 'horizontal field of view of the simulated image '
          'as delivered (distorted, with a lens)', (SIM,), range=(1.0, 179.0)),
    Param('camera.distortion_model', '', '', f'lens model, as camera_info names it: '
          f"{_LENS_CHOICES}; the simulator's lens, the estimator's fallback until "
          'camera/camera_info arrives (a lens it cannot use: no geometry, named in the '
          'diagnostics)', _SIM_ESTIMATOR),
    Param('camera.d', (0.0,), '', 'lens coefficients (5 plumb_bob, 8 rational_polynomial, '
          "4 equidistant; all zero: none): the simulator's lens, the estimator's fallback",
          _SIM_ESTIMATOR),
    Param('camera_latency_s', 0.0, 's', "from a frame's exposure (its stamp) to its "
          "publication, the world moving on meanwhile: a real camera's delay", (SIM,),
          range=(0.0, 10.0)),
    Param('base.time_constant_s', 0.0, 's', 'first-order lag of the wheel speeds behind '
          'the commanded ones (0: none)', (SIM,), range=(0.0, 10.0)),
    Param('base.slip_sigma', 0.0, '', 'wheel slip: each wheel speed scaled by 1 + N(0, '
          'sigma), redrawn every 0.5 s, seeded by seed (0: none)', (SIM,), range=(0.0, 0.5)),
    Param('start_x', 1.0, 'm', "start pose x, paper frame (the paper's real-robot start)",
          (SIM,)),
    Param('start_z', -3.0, 'm', 'start pose z, paper frame (the target at 0)', (SIM,)),
    Param('start_phi_deg', 0.0, 'deg', 'start heading, paper frame', (SIM,)),
    Param('lockstep', False, '', 'step only after a cmd_vel answered the last frame '
          '(repeatable runs); false: real time', (SIM,)),
    Param('lockstep_timeout_s', 2.0, 's', 'wall time to wait for cmd_vel in lockstep '
          'before stepping with the last command', (SIM,), range=(0.001, 3600.0)),
    Param('use_egl', False, '', 'render with the EGL plugin (GPU) if available', (SIM,),
          wildcard=True),
    Param('image_profile', 'clean', '', 'camera realism of the rendered frames '
          '(sim.image_profiles: noise, blur, JPEG, a lighting change between the target '
          'capture and homing; noise seeded by seed and frame)', (SIM,),
          choices=('clean', 'realistic', 'harsh'), wildcard=True),
    # -- the matcher (feature_matcher)
    Param('target_image_path', '', '', 'target image file (cv2.imread), read once at start; '
          'empty: the target/image topic or the capture_target service', (MATCHER,)),
    Param('best_effort_input', False, '', 'subscribe camera/image_raw best-effort (to match '
          'a best-effort camera driver)', (MATCHER,), wildcard=True),
    Param('image_transport', 'raw', '', 'raw: sensor_msgs/Image on camera/image_raw; '
          'compressed: sensor_msgs/CompressedImage (JPEG, PNG) on camera/image_raw/'
          "compressed (the matcher's target too, on target/image/compressed); the "
          "estimator's debug view takes the matcher's", (MATCHER, ESTIMATOR),
          choices=('raw', 'compressed'), wildcard=True),
    # -- the estimator (model_estimator)
    Param('debug_image_max_hz', 5.0, 'Hz', 'most two_view/debug_image frames per second of '
          'image time, drawn only while subscribed (0: never)', (ESTIMATOR,),
          range=(0.0, 1000.0), wildcard=True),
    # -- the controller (switching_controller)
    Param('use_stamped', False, '', 'publish cmd_vel as TwistStamped instead of Twist',
          (CONTROLLER,)),
    Param('autostart', False, '', 'start servoing without waiting for the start service',
          (CONTROLLER,)),
    Param('watchdog_timeout_s', 0.5, 's', 'node clock without geometry before the robot is '
          'stopped (three frame periods where the camera is slower)', (CONTROLLER,),
          range=(0.01, 60.0)),
    Param('control_rate_hz', 0.0, 'Hz', 'between the frames of a camera slower than this, '
          'commands at this rate (node clock) from the pose predicted with the commands sent '
          '(0: answer frames only; not with the lockstep simulator, whose clock stands still '
          'between frames)', (CONTROLLER,), range=(0.0, 100.0)),
    *(Param(f'limits.{k}', float(getattr(_LIM, k)), _LIMIT_UNITS[k],
            f'most commanded {_LIMIT_TEXT[k]} (core.p3dx.VelocityLimits, applied by '
            'p3dx.saturate)', (CONTROLLER,), range=(1e-3, 100.0), wildcard=True)
      for k in ('v_max', 'w_max', 'a_max', 'alpha_max')),
    # -- the recorder (bag_record)
    Param('topics', ('camera/image_raw', 'camera/camera_info', 'cmd_vel', 'servo/state',
                     'two_view/geometry', 'odom', 'clock'), '',
          'topics to record: name (type from the graph) or name:pkg/msg/Type (subscribed at '
          'once)', (RECORD,)),
    Param('output', '', '', 'bag directory to create, never overwritten (empty: '
          'rosbag2_<UTC time>)', (RECORD,)),
    Param('storage', 'mcap', '', 'storage plugin of the bag', (RECORD,),
          choices=('mcap', 'sqlite3')),
    Param('max_bytes', 0, 'bytes', 'split the bag past this size per file (0: never)',
          (RECORD,)),
    Param('max_duration_s', 0.0, 's', 'split the bag past this duration per file (0: never)',
          (RECORD,)),
    Param('discovery_period_s', 0.5, 's', 'between searches of the graph for topics not yet '
          'subscribed', (RECORD,)),
    # -- the player (bag_play)
    Param('bag', '', '', 'the rosbag2 directory (or one .mcap / .db3 file) to play; '
          'required', (PLAY,)),
    Param('rate', 1.0, '', 'playback speed factor (2: twice as fast)', (PLAY,)),
    Param('start_offset_s', 0.0, 's', 'skip this much at the start of the bag', (PLAY,)),
    Param('delay_s', 0.0, 's', 'wall time to wait before the first message', (PLAY,)),
    Param('wait_for_subscribers_s', 0.0, 's', 'wait up to this long for every played topic '
          'to have a subscriber', (PLAY,)),
    Param('loop', False, '', 'play again at the end', (PLAY,)),
    Param('clock', False, '', "publish /clock from the bag's time (the bag's own /clock is "
          'then not played)', (PLAY,)),
    Param('clock_rate_hz', 40.0, 'Hz', '/clock publication rate while waiting', (PLAY,)),
    Param('remap', ('',), '', 'topic renames "from:=to" (empty strings are ignored)',
          (PLAY,)),
    Param('topics', ('',), '', 'topics to play (empty: all)', (PLAY,)),
    Param('exit_when_done', True, '', 'shut down after the last message (as ros2 bag play)',
          (PLAY,)),
)

#: what rclpy declares on every node by itself: known to the strict loader, not written in
#: the params file (launch files and ``twoview-servo`` set use_sim_time per node)
ROS_AUTOMATIC: tuple[Param, ...] = (
    Param('use_sim_time', False, '', 'the node clock follows /clock (rclpy)', tuple(NODES)),
    Param('start_type_description_service', True, '', "serve the node's message type "
          'descriptions (rclpy)', tuple(NODES)),
)


def node_params(node: str) -> tuple[Param, ...]:
    """The parameters ``node`` declares besides its config sections, in declaration order."""
    if node not in NODES:
        raise KeyError(f'unknown node {node!r}')
    return tuple(p for p in NODE_PARAMS if node in p.nodes)


def param(node: str, name: str) -> Param:
    """``node``'s own parameter ``name`` (KeyError where it declares none by that name)."""
    for p in node_params(node):
        if p.name == name:
            return p
    raise KeyError(f'{node} declares no parameter {name!r} of its own')


def pipeline_params() -> list[Param]:
    """The fields of the config sections as :class:`Param` s: default from the dataclass,
    range from ``core.ranges``, unit, text and choices from :data:`DOCS`."""
    out = []
    for name, default in all_defaults().items():
        section = name.split('.', 1)[0]
        d = DOCS[name]
        out.append(Param(name, tuple(default) if isinstance(default, list) else default,
                         d.unit, d.text, tuple(n for n, s in NODES.items() if section in s),
                         RANGES.get(name), d.choices, wildcard=True))
    return out


def all_params() -> list[Param]:
    """Every declaration: the pipeline's, then the nodes' own."""
    return pipeline_params() + list(NODE_PARAMS)


# ----------------------------------------------------------------------------------------------
# Descriptions


def _fmt_num(v: float) -> str:
    return str(v) if isinstance(v, int) else f'{v:g}'


def _range_of(rng: Optional[tuple]) -> str:
    return f'[{_fmt_num(rng[0])}, {_fmt_num(rng[1])}]' if rng else ''


def range_text(name: str) -> str:
    """``[lo, hi]`` of a pipeline parameter from ``core.ranges.RANGES``, '' where none."""
    return _range_of(RANGES.get(name))


def description(p: Param) -> str:
    """The ROS ParameterDescriptor description: the text, unit, choices, range, default."""
    parts = [p.text]
    if p.unit:
        parts.append(f'unit {p.unit}')
    if p.choices:
        parts.append('one of ' + ', '.join(c if c else "''" for c in p.choices))
    if p.range:
        parts.append(f'range {_range_of(p.range)}')
    parts.append(f'default {p.value!r}')
    return '; '.join(parts)


def describe(name: str, default: Any) -> str:
    """The ROS ParameterDescriptor description of one pipeline parameter."""
    d = DOCS[name]
    return description(Param(name, default, d.unit, d.text, (), RANGES.get(name), d.choices))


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
    text = str(v)
    try:
        plain = yaml.safe_load(f'[{text}]') == [v]  # a flow item too (a list's element)
    except yaml.YAMLError:
        plain = False
    return text if plain and text else "'" + text.replace("'", "''") + "'"


# ----------------------------------------------------------------------------------------------
# The parameter table (docs/parameters.md)

PAGE_HEADER = """\
# Parameters

Every parameter of every node of the package: its default, unit, range or choices and
meaning. Written from `core/schema.py` by `make docs` (`python -m
twoview_servo_ros.devtools.docs`), as are `config/twoview_servo.yaml` (the package's
params file, every value below) and the descriptions `ros2 param describe` shows: edit the
schema, a config dataclass's default or `core/ranges.py`, not this page.

The column *params file* says where `config/twoview_servo.yaml` holds each value: `/**`,
the block every node reads (each takes what it declares: the pipeline's sections
`controller`, `policy`, `estimator`, `matcher`, `mount`, and some of the nodes' own), or
`node`, the section of each node that declares it (`/p3dx_sim`, ...; a parameter of two
nodes in both, with the same value). ROS 2 lets a node's section beat every `/**` value,
a plain `-p name:=value` on the command line included: override those with `-p
<node>:name:=value` or a node section of your own file. rclpy's `use_sim_time` and
`start_type_description_service` are on every node and not in the file. Bounds are
closed; a value outside them, of the wrong type or under a misspelled name is refused,
naming it.
"""


def _cell(text: str) -> str:
    return text.replace('|', '\\|')


def params_table() -> str:
    """The parameter table (markdown), one row per declaration: the pipeline's, then the
    nodes' own."""
    rows = ['| parameter | nodes | params file | default | unit | range or choices | meaning |',
            '|---|---|---|---|---|---|---|']
    for p in all_params():
        span = _range_of(p.range) or (', '.join(f'`{c}`' if c else "`''`"
                                                for c in p.choices) if p.choices else '')
        nodes = ', '.join(f'`{n}`' for n in p.nodes)
        where = '`/**`' if p.wildcard else 'node'
        rows.append(f'| `{p.name}` | {nodes} | {where} | `{_cell(yaml_value(p.default))}` | '
                    f'{p.unit} | {span} | {_cell(p.text)} |')
    return '\n'.join(rows) + '\n'


def params_page() -> str:
    """``docs/parameters.md``: a heading, where each parameter lives, and the table."""
    return PAGE_HEADER + '\n' + params_table()


# ----------------------------------------------------------------------------------------------
# The package params file (config/twoview_servo.yaml)

YAML_HEADER = """\
# Parameters of the whole pipeline (ROS 2 params file).
# Load with: ros2 run twoview_servo_ros <node> --ros-args --params-file config/twoview_servo.yaml
# The non-ROS tools read the same file: twoview-servo synth --params config/twoview_servo.yaml
# This file is written from core/schema.py (python -m twoview_servo_ros.devtools.docs): edit
# core/schema.py, the dataclass default or core/ranges.py, not these lines.
"""

NODE_SECTIONS_HEADER = """\
# Per-node settings (the nodes of twoview_servo_ros.nodes). A node section beats a plain
# `-p name:=value` on the command line (that is a /** value); override these with
# `-p p3dx_sim:name:=value`, as `twoview-servo sim` does.
"""


def _comment(p: Param, name_nodes: bool = False) -> str:
    """A value's comment: its unit and meaning; ``name_nodes``: its nodes first (a node's
    own parameter in the ``/**`` block)."""
    note = f'{p.unit}: {p.text}' if p.unit else p.text
    return f"({', '.join(p.nodes)}) {note}" if name_nodes else note


def _yaml_block(params: list[Param], indent: int, name_nodes: bool = False) -> list[str]:
    """``params`` nested by their dotted names, a group where its first member is, each
    value with its unit and meaning as a comment (see :func:`_comment`)."""
    tree: dict[str, Any] = {}
    for p in params:
        *heads, last = p.name.split('.')
        d = tree
        for h in heads:
            d = d.setdefault(h, {})
        d[last] = p

    def walk(d: dict, depth: int) -> list[str]:
        pad = ' ' * (indent + 2 * depth)
        out = []
        for key, v in d.items():
            if isinstance(v, dict):
                out.append(f'{pad}{key}:')
                out.extend(walk(v, depth + 1))
            else:
                out.append(f'{pad}{key}: {yaml_value(v.default)}  # '
                           f'{_comment(v, name_nodes)}')
        return out

    return walk(tree, 0)


def wildcard_yaml() -> str:
    """The header and the ``/**`` block of the package's params file: every pipeline
    parameter, then the nodes' own that are :attr:`Param.wildcard`, each with its unit and
    meaning as a comment."""
    out = [YAML_HEADER.rstrip('\n'), '/**:', '  ros__parameters:']
    out.extend(_yaml_block(pipeline_params(), 4))
    out.extend(_yaml_block([p for p in NODE_PARAMS if p.wildcard], 4, name_nodes=True))
    return '\n'.join(out) + '\n'


def node_yaml(node: str) -> str:
    """``node``'s section of the package's params file: its own parameters that are not
    :attr:`Param.wildcard` (one of several nodes is in the section of each)."""
    return '\n'.join([f'/{node}:', '  ros__parameters:']
                     + _yaml_block([p for p in node_params(node) if not p.wildcard], 4)
                     ) + '\n'


def params_yaml() -> str:
    """The whole package params file: the ``/**`` block, then each node's section."""
    return (wildcard_yaml() + '\n' + NODE_SECTIONS_HEADER
            + ''.join(node_yaml(n) for n in NODES
                      if any(not p.wildcard for p in node_params(n))))
