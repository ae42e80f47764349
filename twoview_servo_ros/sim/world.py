"""A Pioneer P3-DX in a textured PyBullet world, with an off-screen camera on top.

The world frame is the ROS world frame with the TARGET (goal) pose of the BASE at the origin
facing +X (X forward, Y left, Z up, ground at Z = 0). Poses go in and out as
:class:`core.frames.Pose2D` in the paper frame, converted only by ``paper_to_ros`` /
``ros_to_paper``; they are poses of ``base_link`` (the drive axle's midpoint, the robot's
rotation centre). The target image is the render with the base at pose (0, 0, 0).

The camera is mounted as a real robot's is (:class:`CameraSpec`, ``core.mount``): its optical
centre at (forward, left, height) in base_link and its rotation as URDF rpy. With all of them
zero but the height (the defaults) it sits over the axle looking level along the heading, so
the paper's planar-motion model holds exactly. A lens (``core.lens``) distorts the image:
a wider pinhole view is rendered and remapped once per frame. The base can lag its commands
(a first-order wheel response) and its wheels can slip (seeded random scale factors).

Everything is deterministic: the same scene, seed, camera and sequence of calls give the same
images and trajectories. Each world owns its pybullet DIRECT client (never the global one).
"""
from __future__ import annotations

import importlib.util
import math
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pybullet as p

from ..core.camera import PinholeCamera
from ..core.frames import Pose2D, paper_to_ros, ros_to_paper
from ..core.lens import Lens, LensError, focal_for_hfov, undistort_points
from ..core.mount import MountConfig, R_base_optical
from ..core.p3dx import TRACK_M, WHEEL_RADIUS_M, VelocityLimits, saturate
from .scenes import Scene, build_scene, load_scene

URDF_PATH = Path(__file__).resolve().parent / 'assets' / 'p3dx.urdf'
LEFT_WHEEL_JOINT = 'left_wheel_joint'
RIGHT_WHEEL_JOINT = 'right_wheel_joint'
# Simulator settings, not P3-DX facts: a motor torque far above what 9 kg at the acceleration
# limit needs (~0.15 N m a wheel), so the wheels track their targets; rubber-like wheel grip.
WHEEL_MAX_TORQUE_NM = 8.0
WHEEL_FRICTION = 1.0
GRAVITY = 9.81
URDF_FLAGS = p.URDF_USE_INERTIA_FROM_FILE
# TinyRenderer lighting: Lambertian only (no specular), so a surface looks the same from every
# viewpoint, as the feature matcher assumes; faces facing different ways differ in shade.
_LIGHT = dict(lightDirection=[-0.5, 0.35, 1.0], lightColor=[1.0, 1.0, 1.0],
              lightAmbientCoeff=0.55, lightDiffuseCoeff=0.45, lightSpecularCoeff=0.0,
              shadow=0)


# A distorted image is remapped from a wider pinhole render. Its focal length is the distorted
# image's central one (no loss of detail at the centre; more than enough towards the border for
# barrel distortion) unless that render would exceed RENDER_PIXELS_MAX times the delivered
# image's pixels: then the focal length shrinks until it fits, so a frame costs at most about
# that many times an undistorted one (TinyRenderer's time is roughly per pixel).
RENDER_PIXELS_MAX = 2.5
RENDER_MARGIN_PX = 2  # beyond the outermost sample: the bilinear kernel's neighbours
# a pinhole render cannot hold rays near 90 deg off its axis (a 180 deg field of view)
MAX_RAY_DEG = 80.0


@dataclass(frozen=True)
class CameraSpec:
    """The TRUE camera of the simulated robot: image, field of view, mount, lens, clip planes.

    ``hfov_deg`` is the horizontal field of view of the image as delivered (of the distorted
    image when there is a lens). Pixels are square: the vertical field of view follows from the
    horizontal one, the aspect ratio and the lens.

    Mount (``core.mount.MountConfig``, REP 103 base_link: x forward, y left, z up, on the axle
    midpoint at the floor): the optical centre at ``forward_m``, ``left_m``, ``height_m`` and
    camera_link's URDF rpy ``roll_deg``, ``pitch_deg`` (positive: looking down), ``yaw_deg``
    (positive: looking left). Lens (``core.lens.Lens``, as camera_info states it):
    ``distortion_model`` ('', plumb_bob, rational_polynomial, equidistant) and its
    coefficients ``d``; all zero or empty is no distortion. The defaults are the paper's
    camera: on the axle, level, ideal.
    """

    width: int = 640
    height: int = 480
    hfov_deg: float = 60.0
    height_m: float = 0.45
    pitch_deg: float = 0.0
    near: float = 0.05
    far: float = 100.0
    forward_m: float = 0.0
    left_m: float = 0.0
    roll_deg: float = 0.0
    yaw_deg: float = 0.0
    distortion_model: str = ''
    d: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f'invalid image size {self.width}x{self.height}')
        if not 0.0 < self.hfov_deg < 180.0:
            raise ValueError(f'hfov_deg must be in (0, 180), got {self.hfov_deg}')
        if not 0.0 < self.near < self.far:
            raise ValueError(f'need 0 < near < far, got near={self.near}, far={self.far}')
        if not self.height_m > 0.0:
            raise ValueError(f'height_m must be positive, got {self.height_m}')
        try:
            object.__setattr__(self, 'd', tuple(float(v) for v in self.d))
        except (TypeError, ValueError):
            raise ValueError(f'camera d must be a sequence of numbers, got {self.d!r}') from None
        try:
            self.mount  # the mount's ranges (core.ranges 'mount.*'), each named
        except ValueError as exc:
            raise ValueError(f'camera mount: {exc}') from None
        try:
            focal_for_hfov(self.hfov_deg, self.width, self.lens)
        except LensError as exc:  # unknown model, wrong count, or a border folded back
            raise ValueError(f'camera distortion_model/d: {exc}') from None

    @classmethod
    def with_rig(cls, mount: MountConfig, lens: Lens = Lens(), **kwargs) -> 'CameraSpec':
        """A spec from a mount and a lens (e.g. a rig's YAML) and the other fields."""
        return cls(forward_m=mount.forward_m, left_m=mount.left_m, height_m=mount.height_m,
                   roll_deg=mount.roll_deg, pitch_deg=mount.pitch_deg, yaw_deg=mount.yaw_deg,
                   distortion_model=lens.model, d=tuple(lens.d), **kwargs)

    @property
    def mount(self) -> MountConfig:
        """The camera's pose on the base (raises ValueError naming a field out of range)."""
        return MountConfig(forward_m=self.forward_m, left_m=self.left_m,
                           height_m=self.height_m, roll_deg=self.roll_deg,
                           pitch_deg=self.pitch_deg, yaw_deg=self.yaw_deg)

    @property
    def lens(self) -> Lens:
        """The lens (``core.lens.LensError``, a ValueError, for a bad model or count)."""
        return Lens(self.distortion_model, self.d)

    @property
    def focal_px(self) -> float:
        """alpha_x = alpha_y in pixels of the delivered image.

        Without a lens, (W / 2) / tan(hfov / 2); with one, the focal length that images the
        ray at hfov / 2 on the horizontal axis at the border pixel (``core.lens.focal_for_hfov``).
        """
        lens = self.lens
        if lens.identity:
            return (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)
        return focal_for_hfov(self.hfov_deg, self.width, lens)

    @property
    def vfov_deg(self) -> float:
        """The vertical field of view of a pinhole with :attr:`focal_px` (no lens)."""
        return 2.0 * math.degrees(math.atan((self.height / 2.0) / self.focal_px))


def _tiny_renderer_model(f: float, width: int, height: int) -> PinholeCamera:
    """Intrinsics of TinyRenderer's images (OpenCV convention: integer pixel = its centre).

    TinyRenderer maps NDC [-1, 1] onto [0, W] and [0, H], fills the pixels whose integer
    coordinates fall inside a triangle, and flips rows (row 0 at the top). So the sample of
    column i is at x = i and that of row r at y = H - 1 - r: cx = W / 2, cy = H / 2 - 1,
    half a pixel off the OpenGL convention ((W - 1) / 2, (H - 1) / 2).
    """
    return PinholeCamera(f, f, width / 2.0, height / 2.0 - 1.0, width, height)


def _opengl_model(f: float, width: int, height: int) -> PinholeCamera:
    """Intrinsics of OpenGL (EGL) images: pixel centres sample at half-integer NDC offsets."""
    return PinholeCamera(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width, height)


def _tiny_renderer_camera(spec: CameraSpec) -> PinholeCamera:
    """TinyRenderer intrinsics of the delivered image (``_tiny_renderer_model``)."""
    return _tiny_renderer_model(spec.focal_px, spec.width, spec.height)


def _opengl_camera(spec: CameraSpec) -> PinholeCamera:
    """OpenGL (EGL) intrinsics of the delivered image (``_opengl_model``)."""
    return _opengl_model(spec.focal_px, spec.width, spec.height)


@dataclass(frozen=True)
class RenderPlan:
    """How a frame is made: the pinhole render's intrinsics and, with a lens, the remap.

    ``render``: the camera pybullet renders (the delivered one without a lens); ``map_x``,
    ``map_y``: (H, W) float32 source coordinates in the render of each delivered pixel (None
    without a lens), for ``cv2.remap``.
    """

    render: PinholeCamera
    map_x: np.ndarray | None = None
    map_y: np.ndarray | None = None


def render_plan(spec: CameraSpec, delivered: PinholeCamera, opengl: bool) -> RenderPlan:
    """The pinhole render and remap maps that make the delivered (distorted) image.

    Every delivered pixel's ray (``core.lens.undistort_points`` of the pixel grid) must fall
    inside the render, with :data:`RENDER_MARGIN_PX` to spare; the render's focal length is
    the delivered one, shrunk until the render has at most :data:`RENDER_PIXELS_MAX` times the
    delivered pixels. A ray more than :data:`MAX_RAY_DEG` off the axis, which no pinhole
    render can hold, is a ValueError naming hfov_deg and the lens.
    """
    lens = spec.lens
    if lens.identity:
        return RenderPlan(delivered)
    w, h = spec.width, spec.height
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    grid = np.stack([u.ravel(), v.ravel()], axis=1)
    n = undistort_points(grid, delivered.K, lens, P=np.eye(3))  # normalised pinhole rays
    radius = np.hypot(n[:, 0], n[:, 1])
    if not np.all(np.isfinite(n)) or math.degrees(math.atan(radius.max())) > MAX_RAY_DEG:
        raise ValueError(f'camera hfov_deg={spec.hfov_deg:g} with {lens} sees rays more than '
                         f'{MAX_RAY_DEG:g} deg off its axis: too wide to render')
    ex, ey = float(np.max(np.abs(n[:, 0]))), float(np.max(np.abs(n[:, 1])))
    make = _opengl_model if opengl else _tiny_renderer_model
    f = delivered.alpha_x
    for _ in range(20):
        # even sizes: the principal point sits at the middle (TinyRenderer: one row up)
        wr = 2 * math.ceil(ex * f + RENDER_MARGIN_PX + 1)
        hr = 2 * math.ceil(ey * f + RENDER_MARGIN_PX + 1)
        if wr * hr <= RENDER_PIXELS_MAX * w * h:
            break
        f *= 0.98 * math.sqrt(RENDER_PIXELS_MAX * w * h / (wr * hr))
    cam = make(f, wr, hr)
    map_x = (f * n[:, 0] + cam.cx).reshape(h, w).astype(np.float32)
    map_y = (f * n[:, 1] + cam.cy).reshape(h, w).astype(np.float32)
    return RenderPlan(cam, map_x, map_y)


def points_ros_to_paper(points: np.ndarray, camera_height: float) -> np.ndarray:
    """World points (N, 3) (ROS frame, ground Z = 0) -> the paper frame (N, 3).

    The paper frame's origin is the target camera's optical centre, ``camera_height`` above the
    ground at the ROS origin; its axes are x = -Y, y = -(Z - h) (down), z = X, matching
    ``paper_to_ros`` for the horizontal components.
    """
    q = np.asarray(points, float).reshape(-1, 3)
    return np.stack([-q[:, 1], camera_height - q[:, 2], q[:, 0]], axis=1)


class P3DXWorld:
    """A P3-DX in a procedural scene: diff-drive control, ground truth and camera renders.

    The base's response (a real robot's, not the paper's ideal unicycle): ``time_constant_s``
    is the first-order lag of each wheel's speed behind its commanded one (after the P3-DX
    limits, ``core.p3dx.saturate``), applied at the physics rate; ``slip_sigma`` scales each
    wheel's speed by ``1 + e``, ``e ~ N(0, slip_sigma)`` redrawn every ``slip_hold_s`` of
    simulated time from ``slip_seed`` (deterministic: the draw of hold interval k depends
    only on the seed and k). Both 0 (the defaults): the wheels get the saturated command at
    once, as before.
    """

    def __init__(self, scene: str = 'mixed', seed: int = 0, camera: CameraSpec | None = None,
                 physics_hz: float = 240.0, limits: VelocityLimits | None = None,
                 use_egl: bool = False, time_constant_s: float = 0.0,
                 slip_sigma: float = 0.0, slip_hold_s: float = 0.5, slip_seed: int = 0
                 ) -> None:
        if not (physics_hz > 0.0 and math.isfinite(physics_hz)):
            raise ValueError(f'physics_hz must be positive and finite, got {physics_hz}')
        if not (time_constant_s >= 0.0 and math.isfinite(time_constant_s)):
            raise ValueError(f'time_constant_s must be finite and >= 0, got {time_constant_s}')
        if not (0.0 <= slip_sigma <= 1.0):
            raise ValueError(f'slip_sigma must be in [0, 1], got {slip_sigma}')
        if not (slip_hold_s > 0.0 and math.isfinite(slip_hold_s)):
            raise ValueError(f'slip_hold_s must be positive and finite, got {slip_hold_s}')
        if isinstance(slip_seed, bool) or not isinstance(slip_seed, (int, np.integer)) \
                or slip_seed < 0:
            raise ValueError(f'slip_seed must be a non-negative integer, got {slip_seed!r}')
        self.time_constant_s = float(time_constant_s)
        self.slip_sigma = float(slip_sigma)
        self.slip_hold_s = float(slip_hold_s)
        self.slip_seed = int(slip_seed)
        self.camera = camera if camera is not None else CameraSpec()
        self.limits = limits if limits is not None else VelocityLimits()
        self.physics_hz = float(physics_hz)
        self.scene: Scene = build_scene(scene, seed)  # numpy only: fails before connecting
        cid = p.connect(p.DIRECT)
        if cid < 0:
            raise RuntimeError('could not start a pybullet DIRECT client')
        self._cid: int | None = cid
        try:
            self._setup(use_egl)
        except BaseException:
            self.close()
            raise

    def _setup(self, use_egl: bool) -> None:
        """Physics settings, renderer, scene bodies and the robot, in the client just made."""
        cid = self.client_id
        p.setGravity(0.0, 0.0, -GRAVITY, physicsClientId=cid)
        p.setPhysicsEngineParameter(fixedTimeStep=1.0 / self.physics_hz, numSubSteps=0,
                                    deterministicOverlappingPairs=1, physicsClientId=cid)
        # the EGL plugin must be loaded before any body exists, or it never sees them
        self._renderer = p.ER_TINY_RENDERER
        if use_egl and self._load_egl():
            self._renderer = p.ER_BULLET_HARDWARE_OPENGL
        self._camera_model = (_opengl_camera if self.using_egl
                              else _tiny_renderer_camera)(self.camera)
        self._lens = self.camera.lens
        self._R_base_optical = R_base_optical(self.camera.mount)
        self._plan = render_plan(self.camera, self._camera_model, self.using_egl)
        with tempfile.TemporaryDirectory(prefix='twoview_sim_') as work_dir:
            self.ground_body, self.scene_bodies = load_scene(self.scene, cid, work_dir)
        p.changeDynamics(self.ground_body, -1, lateralFriction=WHEEL_FRICTION,
                         physicsClientId=cid)
        self.robot = p.loadURDF(str(URDF_PATH), [0.0, 0.0, WHEEL_RADIUS_M],
                                flags=URDF_FLAGS, physicsClientId=cid)
        # pybullet's base pose is that of the base's centre of mass, not of base_link: keep
        # the link -> COM transform to place and read the axle midpoint
        info = p.getDynamicsInfo(self.robot, -1, physicsClientId=cid)
        self._com_in_link = (info[3], info[4])
        self._link_in_com = p.invertTransform(*self._com_in_link)
        names = {p.getJointInfo(self.robot, j, physicsClientId=cid)[1].decode(): j
                 for j in range(p.getNumJoints(self.robot, physicsClientId=cid))}
        self.wheel_joints = (names[LEFT_WHEEL_JOINT], names[RIGHT_WHEEL_JOINT])
        for j in self.wheel_joints:
            p.changeDynamics(self.robot, j, lateralFriction=WHEEL_FRICTION,
                             physicsClientId=cid)
        rc = self._plan.render
        if self._plan.map_x is None:  # as before, bit for bit
            self._proj = p.computeProjectionMatrixFOV(self.camera.vfov_deg,
                                                      self.camera.width / self.camera.height,
                                                      self.camera.near, self.camera.far,
                                                      physicsClientId=cid)
        else:
            vfov = 2.0 * math.degrees(math.atan((rc.height / 2.0) / rc.alpha_y))
            self._proj = p.computeProjectionMatrixFOV(vfov, rc.width / rc.height,
                                                      self.camera.near, self.camera.far,
                                                      physicsClientId=cid)
        self._render_backdrop = self._make_backdrop(rc)
        self._backdrop = self._remap(self._render_backdrop)
        self._wheels = np.zeros(2)  # lagged wheel speeds (rad/s), before slip
        self._sent: tuple[float, float] | None = None  # wheel targets last sent
        self._slip_k = -1
        self._slip_origin = 0  # the substep of the last reset: slip intervals count from it
        self._slip = np.ones(2)
        self._steps = 0
        self._t_goal = 0.0
        self.reset(Pose2D(0.0, 0.0, 0.0))

    # -- lifecycle ---------------------------------------------------------------------------
    def _load_egl(self) -> bool:
        """Load pybullet's EGL renderer plugin; warn and return False when it is unavailable."""
        try:
            spec = importlib.util.find_spec('eglRenderer')
            if spec is not None and spec.origin:
                plugin = p.loadPlugin(spec.origin, '_eglRendererPlugin',
                                      physicsClientId=self._cid)
            else:
                plugin = p.loadPlugin('eglRendererPlugin', physicsClientId=self._cid)
        except Exception as exc:  # pybullet raises a bare error when the plugin is absent
            plugin = -1
            reason = repr(exc)
        else:
            reason = f'loadPlugin returned {plugin}'
        if plugin < 0:
            warnings.warn(f'EGL renderer unavailable ({reason}); using TinyRenderer',
                          RuntimeWarning, stacklevel=4)
            return False
        return True

    def close(self) -> None:
        """Disconnect the physics client (idempotent)."""
        if self._cid is not None:
            try:
                p.disconnect(physicsClientId=self._cid)
            finally:
                self._cid = None

    def __enter__(self) -> 'P3DXWorld':
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def client_id(self) -> int:
        if self._cid is None:
            raise RuntimeError('the world is closed')
        return self._cid

    @property
    def using_egl(self) -> bool:
        return self._renderer == p.ER_BULLET_HARDWARE_OPENGL

    # -- state -------------------------------------------------------------------------------
    @property
    def sim_time(self) -> float:
        """Seconds of simulated time since construction (``reset`` does not rewind it)."""
        return self._steps / self.physics_hz

    @property
    def applied_command(self) -> tuple[float, float]:
        """The commanded (v, w) at the last substep after saturation (before lag and slip)."""
        return self._v, self._w

    @property
    def lags(self) -> bool:
        """Whether the wheels lag or slip (else they get the saturated command at once)."""
        return self.time_constant_s > 0.0 or self.slip_sigma > 0.0

    def reset(self, pose: Pose2D, slip_seed: int | None = None) -> None:
        """Teleport the robot to ``pose`` (paper frame) at rest; the command becomes (0, 0).

        The slip's hold intervals count from here, drawn from ``slip_seed`` (default: the
        world's), so a run's slip depends on its own seed alone, not on what the world ran
        before it."""
        cid = self.client_id
        if slip_seed is not None:
            self.slip_seed = int(slip_seed)
        self._slip_origin = self._steps
        self._slip_k = -1
        X, Y, yaw = paper_to_ros(Pose2D(*pose))
        # base_link (the axle midpoint) one wheel radius up: wheels and caster touch the ground
        com = p.multiplyTransforms([X, Y, WHEEL_RADIUS_M],
                                   p.getQuaternionFromEuler([0.0, 0.0, yaw]),
                                   *self._com_in_link)
        p.resetBasePositionAndOrientation(self.robot, com[0], com[1], physicsClientId=cid)
        p.resetBaseVelocity(self.robot, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=cid)
        for j in self.wheel_joints:
            p.resetJointState(self.robot, j, 0.0, 0.0, physicsClientId=cid)
        self._cmd = (0.0, 0.0)
        self._v, self._w = 0.0, 0.0
        self._wheels = np.zeros(2)
        self._drive(0.0, 0.0)

    def set_command(self, v: float, w: float) -> None:
        """Store the commanded (v [m/s], w [rad/s]); ``step`` applies it through the limits."""
        self._cmd = (float(v), float(w))

    @staticmethod
    def _wheel_targets(v: float, w: float) -> list[float]:
        """Diff-drive kinematics: (left, right) wheel angular velocities (rad/s) for (v, w)."""
        half = TRACK_M / 2.0
        return [(v - w * half) / WHEEL_RADIUS_M, (v + w * half) / WHEEL_RADIUS_M]

    def _drive(self, v: float, w: float) -> None:
        """Wheel angular velocity targets for body (v, w), at once."""
        self._set_wheels(self._wheel_targets(v, w))

    def _set_wheels(self, targets: list[float]) -> None:
        p.setJointMotorControlArray(self.robot, list(self.wheel_joints), p.VELOCITY_CONTROL,
                                    targetVelocities=targets,
                                    forces=[WHEEL_MAX_TORQUE_NM] * 2,
                                    physicsClientId=self.client_id)
        self._sent = (targets[0], targets[1])

    def _slip_factors(self) -> np.ndarray:
        """(1 + e_left, 1 + e_right) of the hold interval the current substep is in."""
        k = int(math.floor((self._steps - self._slip_origin)
                           / (self.slip_hold_s * self.physics_hz) + 1e-9))
        if k != self._slip_k:
            e = np.random.default_rng([self.slip_seed, k]).normal(0.0, self.slip_sigma, 2)
            self._slip = np.maximum(1.0 + e, 0.0)  # slip never turns a wheel backwards
            self._slip_k = k
        return self._slip

    def _lagged_drive(self, v: float, w: float) -> None:
        """The wheels' first-order response to (v, w), then their slip, at one substep."""
        target = np.asarray(self._wheel_targets(v, w))
        tau = self.time_constant_s
        if tau > 0.0:
            self._wheels = self._wheels + (target - self._wheels) * (
                1.0 - math.exp(-1.0 / (tau * self.physics_hz)))
        else:
            self._wheels = target
        speeds = self._wheels * self._slip_factors() if self.slip_sigma > 0.0 else self._wheels
        out = [float(speeds[0]), float(speeds[1])]
        if tuple(out) != self._sent:
            self._set_wheels(out)

    def step(self, dt: float) -> None:
        """Advance the physics by ``dt`` seconds in substeps of 1 / physics_hz.

        The substep count is kept on a global grid, so dt that are not multiples of the
        substep still advance ``sim_time`` by dt on average, never drifting. The command is
        saturated (speed and acceleration, ``core.p3dx.saturate``) at every substep; then the
        wheels lag and slip (``time_constant_s``, ``slip_sigma``) at every substep.
        """
        if not (dt >= 0.0 and math.isfinite(dt)):
            raise ValueError(f'dt must be finite and non-negative, got {dt}')
        self._t_goal += dt
        n = int(math.floor(self._t_goal * self.physics_hz + 1e-6)) - self._steps
        h = 1.0 / self.physics_hz
        cid = self.client_id
        for _ in range(n):
            v, w = saturate(self._cmd[0], self._cmd[1], self._v, self._w, h, self.limits)
            if self.lags:
                self._lagged_drive(v, w)
                self._v, self._w = v, w
            elif (v, w) != (self._v, self._w):
                self._drive(v, w)
                self._v, self._w = v, w
            p.stepSimulation(physicsClientId=cid)
            self._steps += 1

    def _link_pose(self) -> tuple[np.ndarray, tuple[float, ...]]:
        """base_link's world position (3,) and quaternion (x, y, z, w)."""
        com_pos, com_orn = p.getBasePositionAndOrientation(self.robot,
                                                           physicsClientId=self.client_id)
        pos, orn = p.multiplyTransforms(com_pos, com_orn, *self._link_in_com)
        return np.asarray(pos), orn

    def _ros_pose(self) -> tuple[float, float, float]:
        pos, orn = self._link_pose()
        return float(pos[0]), float(pos[1]), p.getEulerFromQuaternion(orn)[2]

    def pose(self) -> Pose2D:
        """Ground-truth pose of the axle midpoint (base_link) in the paper frame.

        For evaluation only: the controller never reads it.
        """
        return ros_to_paper(*self._ros_pose())

    def twist(self) -> tuple[float, float]:
        """Measured (v along the heading [m/s], w about +Z [rad/s]) of the axle midpoint."""
        lin, ang = p.getBaseVelocity(self.robot, physicsClientId=self.client_id)
        com_pos, _ = p.getBasePositionAndOrientation(self.robot, physicsClientId=self.client_id)
        pos, orn = self._link_pose()
        # rigid body: v_link = v_com + omega x (p_link - p_com)
        vel = np.asarray(lin) + np.cross(ang, pos - np.asarray(com_pos))
        yaw = p.getEulerFromQuaternion(orn)[2]
        return float(vel[0] * math.cos(yaw) + vel[1] * math.sin(yaw)), float(ang[2])

    # -- camera ------------------------------------------------------------------------------
    def _make_backdrop(self, cam: PinholeCamera) -> np.ndarray:
        """Sky above the horizon, ground below it, for the pinhole render ``cam``: (H, W, 3).

        The horizon is where a pixel's ray is parallel to the ground; the flat ground at any
        distance is below it, so filling the background there with the ground colour draws
        exactly the plain ground (and no far-clip edge). Without roll the horizon is the row
        cy - f tan(pitch) (the mount's yaw turns about the vertical, leaving it); with roll
        each pixel's ray decides: ground where it points down.
        """
        if self.camera.roll_deg == 0.0:
            horizon = cam.cy - cam.alpha_y * math.tan(math.radians(self.camera.pitch_deg))
            below = np.broadcast_to((np.arange(cam.height) > horizon)[:, None],
                                    (cam.height, cam.width))
        else:
            up = self._R_base_optical[2]  # the rays' vertical component, per optical axis
            x = (np.arange(cam.width) - cam.cx) / cam.alpha_x
            y = (np.arange(cam.height) - cam.cy) / cam.alpha_y
            below = up[0] * x[None, :] + up[1] * y[:, None] + up[2] < 0.0
        back = np.empty((cam.height, cam.width, 3), np.uint8)
        back[below] = self.scene.ground_rgb
        back[~below] = self.scene.sky_rgb
        return back

    def _remap(self, img: np.ndarray) -> np.ndarray:
        """A pinhole render -> the delivered image (through the lens; as it is without one)."""
        if self._plan.map_x is None:
            return img
        return cv2.remap(img, self._plan.map_x, self._plan.map_y, cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE)

    def camera_model(self) -> PinholeCamera:
        """Intrinsics ``K`` of the delivered image (alpha_x = alpha_y); with :meth:`lens` they
        match :meth:`render` exactly, as a calibrated camera_info does."""
        return self._camera_model

    def lens(self) -> Lens:
        """The lens of the delivered image (camera_info's distortion_model and d)."""
        return self._lens

    @property
    def render_camera(self) -> PinholeCamera:
        """The pinhole camera pybullet renders (wider than the delivered one with a lens)."""
        return self._plan.render

    def camera_extrinsics(self, pose: Pose2D | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The optical centre (3,) and the optical axes (3, 3, columns: x right, y down, z
        forward) in the world, for the base at ``pose`` (paper frame; None: the robot's).

        The mount's offset (forward, left, height) and rotation are turned by the base's yaw;
        the base is taken level on the floor (its small contact sag is ignored).
        """
        if pose is None:
            X, Y, yaw = self._ros_pose()
        else:
            X, Y, yaw = paper_to_ros(Pose2D(*pose))
        c, s = math.cos(yaw), math.sin(yaw)
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        mount = self.camera
        offset = Rz @ np.array([mount.forward_m, mount.left_m, mount.height_m])
        eye = np.array([X + offset[0], Y + offset[1], offset[2]])
        return eye, Rz @ self._R_base_optical

    def render(self, pose: Pose2D | None = None) -> np.ndarray:
        """The camera image, (H, W, 3) uint8 RGB, C-contiguous, row 0 at the top.

        ``pose`` (paper frame) renders from the camera mounted on a base placed there instead
        of the robot, e.g. the target image at (0, 0, 0), without moving the robot.
        """
        eye, R = self.camera_extrinsics(pose)
        forward, up = R[:, 2], -R[:, 1]
        cid = self.client_id
        view = p.computeViewMatrix(eye.tolist(), (eye + forward).tolist(), up.tolist(),
                                   physicsClientId=cid)
        w, h = self._plan.render.width, self._plan.render.height
        out = p.getCameraImage(w, h, view, self._proj, renderer=self._renderer,
                               flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=cid,
                               **_LIGHT)
        # pybullet built without numpy returns flat tuples: convert in every case
        rgb = np.ascontiguousarray(np.asarray(out[2], dtype=np.uint8).reshape(h, w, 4)[..., :3])
        empty = np.asarray(out[3], dtype=np.float32).reshape(h, w) >= 1.0  # nothing drawn
        np.copyto(rgb, self._render_backdrop, where=empty[..., None])
        return self._remap(rgb)
