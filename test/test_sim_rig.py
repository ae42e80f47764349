"""The simulated robot as a real one: the camera's mount, its lens and a lagging, slipping base.

Each claim is checked against an independent statement of it: a marker's pixel against
``K R^T (X - eye)``, a distorted render against OpenCV's own undistortion of it, the lag
against the first-order step response, and the ideal camera against today's view formulas.
"""
from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

import pybullet as p

from twoview_servo_ros.core.frames import Pose2D
from twoview_servo_ros.core.lens import Lens, distort_points, undistort_points
from twoview_servo_ros.core.mount import MountConfig
from twoview_servo_ros.core.p3dx import VelocityLimits
from twoview_servo_ros.sim import world as world_mod
from twoview_servo_ros.sim.scenes import MeshSpec, write_obj
from twoview_servo_ros.sim.world import CameraSpec, P3DXWorld

pytestmark = pytest.mark.sim

BARREL = dict(hfov_deg=90.0, distortion_model='plumb_bob', d=(-0.25, 0.07, 0.0, 0.0, 0.0))
FAR_AWAY = Pose2D(0.0, -40.0, 0.0)  # the robot parks here when a test renders from a pose


def _hide_scene(w: P3DXWorld) -> None:
    for body in [*w.scene_bodies, w.robot]:
        for link in range(-1, p.getNumJoints(body, physicsClientId=w.client_id)):
            p.changeVisualShape(body, link, rgbaColor=[0, 0, 0, 0],
                                physicsClientId=w.client_id)


def _add_marker(w: P3DXWorld, centre: np.ndarray, half: float, path: Path) -> None:
    """A small red two-sided square facing -X at ``centre`` (ROS world)."""
    v = np.array([[0, -half, -half], [0, half, -half], [0, half, half], [0, -half, half]], float)
    mesh = MeshSpec('marker', v, np.tile([-1.0, 0.0, 0.0], (4, 1)), np.zeros((4, 2)),
                    np.array([[0, 1, 2], [0, 2, 3], [0, 2, 1], [0, 3, 2]]))
    write_obj(path, mesh)
    vs = p.createVisualShape(p.GEOM_MESH, fileName=str(path), rgbaColor=[1, 0, 0, 1],
                             physicsClientId=w.client_id)
    p.createMultiBody(0.0, -1, vs, basePosition=centre.tolist(), physicsClientId=w.client_id)


def _red_centroid(img: np.ndarray, u: float, v: float, win: int = 10) -> tuple[float, float]:
    red = (img[..., 0] > 90) & (img[..., 1] < 40) & (img[..., 2] < 40)
    r0, c0 = max(0, int(round(v)) - win), max(0, int(round(u)) - win)
    rows, cols = np.nonzero(red[r0:r0 + 2 * win + 1, c0:c0 + 2 * win + 1])
    assert len(rows) > 4, (u, v)
    return cols.mean() + c0, rows.mean() + r0


def _todays_render(w: P3DXWorld, pose: Pose2D) -> np.ndarray:
    """The render as the level-or-pitched camera on the axle made it before mounts existed."""
    X, Y, yaw = pose.z, -pose.x, pose.phi
    pitch = math.radians(w.camera.pitch_deg)
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    eye = np.array([X, Y, w.camera.height_m])
    forward = np.array([cy * cp, sy * cp, -sp])
    up = np.array([cy * sp, sy * sp, cp])
    view = p.computeViewMatrix(eye.tolist(), (eye + forward).tolist(), up.tolist(),
                               physicsClientId=w.client_id)
    width, height = w.camera.width, w.camera.height
    proj = p.computeProjectionMatrixFOV(w.camera.vfov_deg, width / height, w.camera.near,
                                        w.camera.far, physicsClientId=w.client_id)
    out = p.getCameraImage(width, height, view, proj, renderer=p.ER_TINY_RENDERER,
                           flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=w.client_id,
                           **world_mod._LIGHT)
    rgb = np.ascontiguousarray(np.asarray(out[2], np.uint8).reshape(height, width, 4)[..., :3])
    cam = w.camera_model()
    horizon = cam.cy - cam.alpha_y * math.tan(pitch)
    below = np.arange(height) > horizon
    back = np.empty_like(rgb)
    back[below] = w.scene.ground_rgb
    back[~below] = w.scene.sky_rgb
    empty = np.asarray(out[3], np.float32).reshape(height, width) >= 1.0
    np.copyto(rgb, back, where=empty[..., None])
    return rgb


@pytest.mark.parametrize('spec', [CameraSpec(), CameraSpec(width=320, height=240, hfov_deg=50.0,
                                                           height_m=0.6, pitch_deg=4.0)])
def test_the_ideal_camera_renders_todays_image_bit_for_bit(spec):
    with P3DXWorld('mixed', seed=0, camera=spec) as w:
        cam = w.camera_model()
        f = (spec.width / 2.0) / math.tan(math.radians(spec.hfov_deg) / 2.0)
        assert (cam.alpha_x, cam.alpha_y, cam.cx, cam.cy) == (f, f, spec.width / 2.0,
                                                              spec.height / 2.0 - 1.0)
        assert w.lens().identity and w.render_camera == cam
        for pose in (Pose2D(0.0, 0.0, 0.0), Pose2D(1.0, -3.0, 0.3)):
            assert w.render(pose).tobytes() == _todays_render(w, pose).tobytes(), pose


def test_a_pitched_rolled_yawed_offset_camera_sees_points_where_K_R_says(tmp_path):
    spec = CameraSpec(width=480, height=360, hfov_deg=70.0, forward_m=0.25, left_m=-0.08,
                      height_m=0.55, roll_deg=6.0, pitch_deg=12.0, yaw_deg=9.0)
    pts = np.array([[4.0, 0.7, 0.3], [3.5, -0.9, 0.1], [5.0, 0.2, 0.9], [3.0, 0.5, -0.2],
                    [4.5, -0.3, 0.5]])
    pose = Pose2D(0.4, -1.5, math.radians(10.0))
    with P3DXWorld('general', seed=0, camera=spec) as w:
        _hide_scene(w)
        w.reset(FAR_AWAY)
        # the points are placed in front of the camera at `pose`, in its ROS frame
        X, Y, yaw = pose.z, -pose.x, pose.phi
        c, s = math.cos(yaw), math.sin(yaw)
        world_pts = np.array([[X + c * a - s * b, Y + s * a + c * b, 0.55 + z]
                              for a, b, z in pts])
        for k, q in enumerate(world_pts):
            _add_marker(w, q, 0.02, tmp_path / f'm{k}.obj')
        img = w.render(pose)
        eye, R = w.camera_extrinsics(pose)
        # the mount as REP 103 states it: the centre at (forward, left, height) turned by yaw
        assert np.allclose(eye, [X + c * 0.25 + s * 0.08, Y + s * 0.25 - c * 0.08, 0.55])
        assert np.allclose(R.T @ R, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
        assert R[2, 2] < 0  # pitched down: the optical axis points below the horizon
        K = w.camera_model().K
        q = (K @ (R.T @ (world_pts - eye).T)).T
        pix = q[:, :2] / q[:, 2:3]
        inside = ((pix[:, 0] > 10) & (pix[:, 0] < spec.width - 10) & (pix[:, 1] > 10)
                  & (pix[:, 1] < spec.height - 10))
        assert inside.all(), pix
        for u, v in pix:
            cu, cv = _red_centroid(img, u, v)
            assert math.hypot(cu - u, cv - v) < 1.0, (u, v, cu, cv)


def test_a_forward_offset_puts_the_target_camera_ahead_of_the_goal():
    ahead = CameraSpec(width=320, height=240, forward_m=0.3, left_m=0.1)
    with P3DXWorld('mixed', seed=0, camera=ahead) as w, \
            P3DXWorld('mixed', seed=0, camera=CameraSpec(width=320, height=240)) as axle:
        eye, _ = w.camera_extrinsics(Pose2D(0.0, 0.0, 0.0))
        assert eye.tolist() == [0.3, 0.1, 0.45]
        # the base at the goal sees what an axle camera sees from (X, Y) = (0.3, 0.1)
        assert (w.render(Pose2D(0.0, 0.0, 0.0)).tobytes()
                == axle.render(Pose2D(-0.1, 0.3, 0.0)).tobytes())
        # turning the base on the spot moves the camera on a circle of radius |offset|
        eye, _ = w.camera_extrinsics(Pose2D(0.0, 0.0, math.pi / 2.0))
        assert np.allclose(eye, [-0.1, 0.3, 0.45])
    with pytest.raises(ValueError, match='forward_m'):
        CameraSpec(forward_m=5.0)


def test_spec_fields_are_validated_by_name():
    for kwargs, word in [(dict(pitch_deg=80.0), 'pitch_deg'), (dict(roll_deg=-60.0), 'roll_deg'),
                         (dict(distortion_model='fisheye', d=(0.1,) * 4), 'distortion_model'),
                         (dict(distortion_model='plumb_bob', d=(0.1, 0.0)), 'coefficients'),
                         (dict(d=('a',)), 'd must')]:
        with pytest.raises(ValueError, match=word):
            CameraSpec(**kwargs)
    spec = CameraSpec.with_rig(MountConfig(forward_m=0.2, pitch_deg=3.0),
                               Lens('plumb_bob', (-0.1, 0.0, 0.0, 0.0, 0.0)), width=320)
    assert spec.mount == MountConfig(forward_m=0.2, pitch_deg=3.0)
    assert spec.lens == Lens('plumb_bob', (-0.1, 0.0, 0.0, 0.0, 0.0)) and spec.width == 320
    with pytest.raises(ValueError, match='hfov_deg'):  # no pinhole render holds these rays
        P3DXWorld('mixed', camera=CameraSpec(width=64, height=48, hfov_deg=175.0,
                                             distortion_model='equidistant',
                                             d=(0.01, 0.0, 0.0, 0.0)))


def test_a_distorted_render_undistorts_to_the_pinhole_render():
    spec = CameraSpec(width=320, height=240, **BARREL)
    pose = Pose2D(0.5, -3.0, math.radians(5.0))
    with P3DXWorld('mixed', seed=0, camera=spec) as w:
        K = w.camera_model().K
        # the border pixel on the horizontal axis images the ray at hfov / 2
        edge = np.array([[K[0, 2] + spec.width / 2.0, K[1, 2]]])
        ray = undistort_points(edge, K, w.lens(), P=np.eye(3))[0]
        assert math.degrees(math.atan(ray[0])) == pytest.approx(45.0, abs=1e-6)
        assert w.lens() == Lens(BARREL['distortion_model'], BARREL['d'])
        rc = w.render_camera
        assert rc.width * rc.height <= world_mod.RENDER_PIXELS_MAX * 320 * 240
        assert rc.alpha_x == pytest.approx(K[0, 0])  # the central resolution kept
        w.reset(pose)
        distorted = w.render()
    # the ideal pinhole with the same K (its hfov from the focal length)
    hfov = 2.0 * math.degrees(math.atan(160.0 / K[0, 0]))
    with P3DXWorld('mixed', seed=0, camera=CameraSpec(width=320, height=240,
                                                      hfov_deg=hfov)) as ideal:
        assert np.allclose(ideal.camera_model().K, K)
        pinhole = ideal.render(pose)
    back = cv2.undistort(distorted, K, np.array(BARREL['d']), None, K)
    inner = (slice(40, 200), slice(50, 270))
    a = cv2.GaussianBlur(back, (0, 0), 1.0)[inner].astype(float)
    b = cv2.GaussianBlur(pinhole, (0, 0), 1.0)[inner].astype(float)
    # measured: 2.3 grey levels and 0.95 (the distorted image itself: 11.8 and 0.73); the
    # rest is the two bilinear resamplings (render -> distorted -> undistorted)
    assert np.mean(np.abs(a - b)) < 4.0
    assert np.corrcoef(a.ravel(), b.ravel())[0, 1] > 0.9
    # and the distorted image itself is not the pinhole one
    raw = cv2.GaussianBlur(distorted, (0, 0), 1.0)[inner].astype(float)
    assert np.mean(np.abs(raw - b)) > 2.0 * np.mean(np.abs(a - b))


def test_barrel_distortion_bows_the_horizon_outward():
    spec = CameraSpec(width=320, height=240, pitch_deg=15.0, **BARREL)
    with P3DXWorld('planar', seed=0, camera=spec) as w:
        _hide_scene(w)
        w.reset(FAR_AWAY)
        img = w.render(Pose2D(0.0, 0.0, 0.0)).astype(float)
        sky, ground = np.asarray(w.scene.sky_rgb, float), np.asarray(w.scene.ground_rgb, float)
        cam = w.camera_model()
    # per column, the sub-pixel row where the image passes from sky to ground
    t = ((img - sky) @ (ground - sky)) / float((ground - sky) @ (ground - sky))
    cols = np.array([5, 80, 160, 240, 314])
    rows = np.array([np.interp(0.5, t[:, c], np.arange(240)) for c in cols])
    # looking down 15 deg, the horizon is above the centre; barrel distortion pulls its ends
    # (farther from the centre) towards the centre more than its middle: it bows outward
    assert rows[2] < cam.cy
    assert rows[0] > rows[1] > rows[2] < rows[3] < rows[4]
    assert rows[0] - rows[2] > 5.0
    # where core.lens puts the pinhole horizon row (y = cy - f tan(pitch)), sampled at the
    # same delivered columns (solved on a dense line of the pinhole horizon)
    f = cam.alpha_x
    xs = np.linspace(-3.0 * f, 3.0 * f, 4001) + cam.cx
    line = np.stack([xs, np.full_like(xs, cam.cy - f * math.tan(math.radians(15.0)))], 1)
    bent = distort_points(line, cam.K, w.lens())
    expected = np.interp(cols + 0.0, bent[:, 0], bent[:, 1])
    # half a pixel: the row where TinyRenderer's sky meets ground is drawn to the pixel
    assert np.max(np.abs(rows + 0.5 - expected)) < 1.0, (rows, expected)


@pytest.mark.parametrize('lens', [{}, BARREL])
def test_the_backdrop_follows_each_rays_direction_for_a_rolled_camera(lens):
    spec = CameraSpec(width=320, height=240, roll_deg=20.0, pitch_deg=10.0, yaw_deg=-15.0,
                      **{'hfov_deg': 70.0, **lens})
    pose = Pose2D(0.3, -2.0, math.radians(30.0))
    with P3DXWorld('mixed', seed=0, camera=spec) as w:
        _hide_scene(w)
        w.reset(FAR_AWAY)
        img = w.render(pose)
        _, R = w.camera_extrinsics(pose)
        K, sky, ground = w.camera_model().K, w.scene.sky_rgb, w.scene.ground_rgb
        u, v = np.meshgrid(np.arange(320.0), np.arange(240.0))
        n = undistort_points(np.stack([u.ravel(), v.ravel()], 1), K, w.lens(), P=np.eye(3))
    up = (R @ np.vstack([n.T, np.ones(len(n))]))[2] / np.linalg.norm(np.c_[n, np.ones(len(n))],
                                                                     axis=1)
    pix = img.reshape(-1, 3)
    down, high = up < -0.01, up > 0.01  # clear of the horizon's bilinear seam
    assert down.sum() > 5000 and high.sum() > 5000
    assert np.all(pix[down] == ground) and np.all(pix[high] == sky)


@pytest.mark.parametrize('tau', [0.2, 0.5])
def test_the_base_lags_a_step_by_its_time_constant(tau):
    fast = VelocityLimits(a_max=100.0, alpha_max=100.0)
    with P3DXWorld('planar', seed=0, limits=fast, time_constant_s=tau) as w:
        w.reset(Pose2D(0.0, -5.0, 0.0))
        w.set_command(0.5, 0.0)
        w.step(tau)
        assert w.twist()[0] / 0.5 == pytest.approx(1.0 - math.exp(-1.0), abs=0.04)
        w.step(2.0 * tau)
        assert w.twist()[0] / 0.5 == pytest.approx(1.0 - math.exp(-3.0), abs=0.04)
        assert w.applied_command == (0.5, 0.0)  # the command itself is not lagged
        w.reset(Pose2D(0.0, -5.0, 0.0))
        w.set_command(0.0, 0.8)
        w.step(tau)
        assert w.twist()[1] / 0.8 == pytest.approx(1.0 - math.exp(-1.0), abs=0.05)
    with P3DXWorld('planar', seed=0, limits=fast) as w:
        # no lag: the wheels' grip alone (about 5 m/s^2) gets there in 0.1 s
        w.reset(Pose2D(0.0, -5.0, 0.0))
        w.set_command(0.5, 0.0)
        w.step(0.15)
        assert w.twist()[0] == pytest.approx(0.5, abs=0.02)


def _slip_run(**kwargs) -> tuple[np.ndarray, float]:
    with P3DXWorld('planar', seed=0, **kwargs) as w:
        w.reset(Pose2D(0.0, -6.0, 0.0))
        for v, wz in [(0.4, 0.0), (0.4, 0.3), (0.3, -0.3)]:
            w.set_command(v, wz)
            w.step(1.0)
        return np.array(w.pose()), w.sim_time


def test_slip_is_seeded_and_sigma_zero_is_no_slip():
    ideal, t0 = _slip_run()
    a, t1 = _slip_run(slip_sigma=0.1, slip_seed=3)
    b, _ = _slip_run(slip_sigma=0.1, slip_seed=3)
    c, _ = _slip_run(slip_sigma=0.1, slip_seed=4)
    zero, _ = _slip_run(slip_sigma=0.0, slip_seed=9)
    assert t0 == t1
    assert np.array_equal(a, b)  # same seed, same trajectory
    assert np.max(np.abs(a - c)) > 1e-3  # another seed, another one
    assert np.max(np.abs(a - ideal)) > 1e-3
    assert np.array_equal(zero, ideal)  # sigma 0: the ideal base, bit for bit
    for bad in (dict(slip_sigma=-0.1), dict(slip_hold_s=0.0), dict(time_constant_s=-1.0),
                dict(slip_seed=-1)):
        with pytest.raises(ValueError, match=next(iter(bad))):
            P3DXWorld('planar', **bad)


def test_camera_info_carries_the_lens():
    from twoview_servo_ros.nodes import conversions as conv
    with P3DXWorld('planar', seed=0, camera=CameraSpec(width=320, height=240)) as w:
        ideal = conv.camera_to_camera_info(w.camera_model(), lens=w.lens())
        before = conv.camera_to_camera_info(w.camera_model())
    assert ideal.distortion_model == before.distortion_model  # unchanged for the ideal case
    assert list(ideal.d) == list(before.d)
    with P3DXWorld('planar', seed=0, camera=CameraSpec(width=320, height=240, **BARREL)) as w:
        info = conv.camera_to_camera_info(w.camera_model(), lens=w.lens())
        assert info.distortion_model == 'plumb_bob'
        assert list(info.d) == list(BARREL['d'])
        assert conv.camera_info_to_lens(info) == w.lens()
        assert np.allclose(np.reshape(info.k, (3, 3)), w.camera_model().K)


def test_every_named_rig_builds_a_world_that_renders():
    from twoview_servo_ros.sim.rigs import RIG_NAMES, load_rig
    for name in RIG_NAMES:
        rig = load_rig(name)
        spec = CameraSpec.with_rig(rig.mount, rig.camera.lens, width=rig.camera.width,
                                   height=rig.camera.height, hfov_deg=rig.camera.hfov_deg)
        with P3DXWorld('mixed', seed=0, camera=spec, time_constant_s=rig.base.time_constant_s,
                       slip_sigma=rig.base.slip_sigma, slip_hold_s=rig.base.slip_hold_s) as w:
            assert w.lens() == rig.camera.lens
            rc = w.render_camera
            assert rc.width * rc.height <= world_mod.RENDER_PIXELS_MAX * spec.width * spec.height
            w.reset(Pose2D(1.0, -3.0, 0.0))
            img = w.render()
            assert img.shape == (spec.height, spec.width, 3), name
            assert np.any(img != w._backdrop, axis=2).mean() > 0.04, name
