"""A Pioneer P3-DX in a textured PyBullet world, with an off-screen camera on top.

The world frame is the ROS world frame with the TARGET pose at the origin facing +X (X forward,
Y left, Z up, ground at Z = 0). Poses go in and out as :class:`core.frames.Pose2D` in the paper
frame, converted only by ``paper_to_ros`` / ``ros_to_paper``. The camera sits over the drive
axle's midpoint (the robot's rotation centre) and looks along the heading with its optical axis
horizontal when ``pitch_deg`` is 0, so the paper's planar-motion model holds exactly and the
target image is the render at pose (0, 0, 0).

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

import numpy as np
import pybullet as p

from ..core.camera import PinholeCamera
from ..core.frames import Pose2D, paper_to_ros, ros_to_paper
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


@dataclass(frozen=True)
class CameraSpec:
    """The robot's camera: image size, horizontal field of view, mounting and clip planes.

    ``height_m`` is the optical centre's height above the ground; ``pitch_deg`` tilts the
    optical axis down when positive (REP 103 pitch). Pixels are square: the vertical field of
    view follows from the horizontal one and the aspect ratio.
    """

    width: int = 640
    height: int = 480
    hfov_deg: float = 60.0
    height_m: float = 0.45
    pitch_deg: float = 0.0
    near: float = 0.05
    far: float = 100.0

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f'invalid image size {self.width}x{self.height}')
        if not 0.0 < self.hfov_deg < 180.0:
            raise ValueError(f'hfov_deg must be in (0, 180), got {self.hfov_deg}')
        if not 0.0 < self.near < self.far:
            raise ValueError(f'need 0 < near < far, got near={self.near}, far={self.far}')
        if not self.height_m > 0.0:
            raise ValueError(f'height_m must be positive, got {self.height_m}')

    @property
    def focal_px(self) -> float:
        """alpha_x = alpha_y in pixels."""
        return (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def vfov_deg(self) -> float:
        return 2.0 * math.degrees(math.atan((self.height / 2.0) / self.focal_px))


def _tiny_renderer_camera(spec: CameraSpec) -> PinholeCamera:
    """Intrinsics of TinyRenderer's images (OpenCV convention: integer pixel = its centre).

    TinyRenderer maps NDC [-1, 1] onto [0, W] and [0, H], fills the pixels whose integer
    coordinates fall inside a triangle, and flips rows (row 0 at the top). So the sample of
    column i is at x = i and that of row r at y = H - 1 - r: cx = W / 2, cy = H / 2 - 1,
    half a pixel off the OpenGL convention ((W - 1) / 2, (H - 1) / 2).
    """
    f = spec.focal_px
    return PinholeCamera(f, f, spec.width / 2.0, spec.height / 2.0 - 1.0, spec.width,
                         spec.height)


def _opengl_camera(spec: CameraSpec) -> PinholeCamera:
    """Intrinsics of OpenGL (EGL) images: pixel centres sample at half-integer NDC offsets."""
    f = spec.focal_px
    return PinholeCamera(f, f, (spec.width - 1) / 2.0, (spec.height - 1) / 2.0, spec.width,
                         spec.height)


def points_ros_to_paper(points: np.ndarray, camera_height: float) -> np.ndarray:
    """World points (N, 3) (ROS frame, ground Z = 0) -> the paper frame (N, 3).

    The paper frame's origin is the target camera's optical centre, ``camera_height`` above the
    ground at the ROS origin; its axes are x = -Y, y = -(Z - h) (down), z = X, matching
    ``paper_to_ros`` for the horizontal components.
    """
    q = np.asarray(points, float).reshape(-1, 3)
    return np.stack([-q[:, 1], camera_height - q[:, 2], q[:, 0]], axis=1)


class P3DXWorld:
    """A P3-DX in a procedural scene: diff-drive control, ground truth and camera renders."""

    def __init__(self, scene: str = 'mixed', seed: int = 0, camera: CameraSpec | None = None,
                 physics_hz: float = 240.0, limits: VelocityLimits | None = None,
                 use_egl: bool = False) -> None:
        if not (physics_hz > 0.0 and math.isfinite(physics_hz)):
            raise ValueError(f'physics_hz must be positive and finite, got {physics_hz}')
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
        self._camera_model = _tiny_renderer_camera(self.camera)
        if use_egl and self._load_egl():
            self._renderer = p.ER_BULLET_HARDWARE_OPENGL
            self._camera_model = _opengl_camera(self.camera)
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
        self._proj = p.computeProjectionMatrixFOV(self.camera.vfov_deg,
                                                  self.camera.width / self.camera.height,
                                                  self.camera.near, self.camera.far,
                                                  physicsClientId=cid)
        self._backdrop = self._make_backdrop()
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
        """The (v, w) sent to the wheels at the last substep, after saturation."""
        return self._v, self._w

    def reset(self, pose: Pose2D) -> None:
        """Teleport the robot to ``pose`` (paper frame) at rest; the command becomes (0, 0)."""
        cid = self.client_id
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
        self._drive(0.0, 0.0)

    def set_command(self, v: float, w: float) -> None:
        """Store the commanded (v [m/s], w [rad/s]); ``step`` applies it through the limits."""
        self._cmd = (float(v), float(w))

    def _drive(self, v: float, w: float) -> None:
        """Diff-drive kinematics: wheel angular velocity targets for body (v, w)."""
        half = TRACK_M / 2.0
        targets = [(v - w * half) / WHEEL_RADIUS_M, (v + w * half) / WHEEL_RADIUS_M]
        p.setJointMotorControlArray(self.robot, list(self.wheel_joints), p.VELOCITY_CONTROL,
                                    targetVelocities=targets,
                                    forces=[WHEEL_MAX_TORQUE_NM] * 2,
                                    physicsClientId=self.client_id)

    def step(self, dt: float) -> None:
        """Advance the physics by ``dt`` seconds in substeps of 1 / physics_hz.

        The substep count is kept on a global grid, so dt that are not multiples of the
        substep still advance ``sim_time`` by dt on average, never drifting. The command is
        saturated (speed and acceleration, ``core.p3dx.saturate``) at every substep.
        """
        if not (dt >= 0.0 and math.isfinite(dt)):
            raise ValueError(f'dt must be finite and non-negative, got {dt}')
        self._t_goal += dt
        n = int(math.floor(self._t_goal * self.physics_hz + 1e-6)) - self._steps
        h = 1.0 / self.physics_hz
        cid = self.client_id
        for _ in range(n):
            v, w = saturate(self._cmd[0], self._cmd[1], self._v, self._w, h, self.limits)
            if (v, w) != (self._v, self._w):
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
        """Ground-truth pose of the axle midpoint (= camera centre) in the paper frame.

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
    def _make_backdrop(self) -> np.ndarray:
        """Sky above the horizon row, ground below it: (H, W, 3) uint8.

        The horizon (directions parallel to the ground) images at row cy - f tan(pitch); the
        flat ground at any distance is below it, so filling the background there with the
        ground colour draws exactly the plain ground (and no far-clip edge).
        """
        cam = self._camera_model
        horizon = cam.cy - cam.alpha_y * math.tan(math.radians(self.camera.pitch_deg))
        below = np.arange(self.camera.height) > horizon
        back = np.empty((self.camera.height, self.camera.width, 3), np.uint8)
        back[below] = self.scene.ground_rgb
        back[~below] = self.scene.sky_rgb
        return back

    def camera_model(self) -> PinholeCamera:
        """Intrinsics that match :meth:`render` exactly (alpha_x = alpha_y)."""
        return self._camera_model

    def render(self, pose: Pose2D | None = None) -> np.ndarray:
        """The camera image, (H, W, 3) uint8 RGB, C-contiguous, row 0 at the top.

        ``pose`` (paper frame) renders from a camera placed there instead of on the robot,
        e.g. the target image at (0, 0, 0), without moving the robot.
        """
        if pose is None:
            X, Y, yaw = self._ros_pose()
        else:
            X, Y, yaw = paper_to_ros(Pose2D(*pose))
        pitch = math.radians(self.camera.pitch_deg)
        cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
        eye = np.array([X, Y, self.camera.height_m])
        forward = np.array([cy * cp, sy * cp, -sp])
        up = np.array([cy * sp, sy * sp, cp])
        cid = self.client_id
        view = p.computeViewMatrix(eye.tolist(), (eye + forward).tolist(), up.tolist(),
                                   physicsClientId=cid)
        w, h = self.camera.width, self.camera.height
        out = p.getCameraImage(w, h, view, self._proj, renderer=self._renderer,
                               flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=cid,
                               **_LIGHT)
        # pybullet built without numpy returns flat tuples: convert in every case
        rgb = np.ascontiguousarray(np.asarray(out[2], dtype=np.uint8).reshape(h, w, 4)[..., :3])
        empty = np.asarray(out[3], dtype=np.float32).reshape(h, w) >= 1.0  # nothing drawn
        np.copyto(rgb, self._backdrop, where=empty[..., None])
        return rgb
