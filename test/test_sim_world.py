"""The PyBullet world: URDF, determinism, diff-drive signs and limits, camera intrinsics."""
from __future__ import annotations

import math
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

import pybullet as p  # noqa: E402 - an install requirement, never skipped

from twoview_servo_ros.core import p3dx  # noqa: E402
from twoview_servo_ros.core.camera import PinholeCamera  # noqa: E402
from twoview_servo_ros.core.frames import Pose2D, unicycle_step  # noqa: E402
from twoview_servo_ros.core.p3dx import VelocityLimits  # noqa: E402
from twoview_servo_ros.sim import world as world_mod  # noqa: E402
from twoview_servo_ros.sim.scenes import SCENES, MeshSpec, build_scene, write_obj  # noqa: E402
from twoview_servo_ros.sim.textures import write_png  # noqa: E402
from twoview_servo_ros.sim.world import (URDF_PATH, CameraSpec, P3DXWorld,  # noqa: E402
                                         points_ros_to_paper)

pytestmark = pytest.mark.sim

PKG = Path(__file__).resolve().parents[1] / 'twoview_servo_ros'
# paper-frame starts of the paper and its real robot
STARTS = [Pose2D(1.0, -3.0, 0.0), Pose2D(-2.0, -10.0, math.radians(-20.0)),
          Pose2D(-8.0, -20.0, math.radians(-10.0)), Pose2D(5.0, -15.0, math.radians(5.0))]


@pytest.fixture(scope='module')
def world():
    """One shared world; every test that uses it starts with a reset."""
    w = P3DXWorld('planar', seed=0)
    yield w
    w.close()


def drive(w: P3DXWorld, v: float, wz: float, seconds: float, dt: float = 0.05
          ) -> list[tuple[float, float]]:
    """Hold (v, w) for ``seconds`` in steps of dt; returns the measured twists."""
    w.set_command(v, wz)
    out = []
    for _ in range(int(round(seconds / dt))):
        w.step(dt)
        out.append(w.twist())
    return out


def test_urdf_dimensions_match_core_p3dx():
    cid = p.connect(p.DIRECT)
    try:
        robot = p.loadURDF(str(URDF_PATH), flags=world_mod.URDF_FLAGS,
                           physicsClientId=cid)
        joints = {p.getJointInfo(robot, j, physicsClientId=cid)[1].decode(): j
                  for j in range(p.getNumJoints(robot, physicsClientId=cid))}
        links = {p.getJointInfo(robot, j, physicsClientId=cid)[12].decode()
                 for j in joints.values()}
        assert 'camera_link' in links
        ys = []
        for name in (world_mod.LEFT_WHEEL_JOINT, world_mod.RIGHT_WHEEL_JOINT):
            info = p.getJointInfo(robot, joints[name], physicsClientId=cid)
            assert info[2] == p.JOINT_REVOLUTE  # URDF 'continuous'
            assert info[8] == 0.0 and info[9] == -1.0  # no position limits
            assert np.allclose(info[13], (0.0, 1.0, 0.0))  # forward roll about +y
            ys.append(info[14][1])
            col = p.getCollisionShapeData(robot, joints[name], physicsClientId=cid)[0]
            assert col[2] == p.GEOM_SPHERE  # a point contact under the axle
            assert col[3][0] == pytest.approx(p3dx.WHEEL_RADIUS_M, abs=1e-9)
            vis = [s for s in p.getVisualShapeData(robot, physicsClientId=cid)
                   if s[1] == joints[name]][0]
            assert vis[2] == p.GEOM_CYLINDER
            assert vis[3][1] == pytest.approx(p3dx.WHEEL_RADIUS_M, abs=1e-9)  # (length, r)
        assert ys[0] > 0 > ys[1]  # left wheel on +y (REP 103)
        assert ys[0] - ys[1] == pytest.approx(p3dx.TRACK_M, abs=1e-9)
        masses = [p.getDynamicsInfo(robot, j, physicsClientId=cid)[0]
                  for j in [-1, *joints.values()]]
        assert sum(masses) == pytest.approx(p3dx.MASS_KG, abs=1e-9)
    finally:
        p.disconnect(cid)
    # body footprint and height as in core.p3dx (the URDF states them in text)
    text = URDF_PATH.read_text()
    assert f'{p3dx.BODY_LENGTH_M} {p3dx.BODY_WIDTH_M}' in text


def test_sim_never_imports_rclpy():
    for path in sorted((PKG / 'sim').glob('*.py')) + [PKG / 'experiments' / 'feature_probe.py']:
        assert not re.search(r'^\s*(import|from)\s+rclpy', path.read_text(), re.M), path


def test_same_seed_same_images_and_trajectory():
    a, b = P3DXWorld('mixed', seed=0), P3DXWorld('mixed', seed=0)
    try:
        assert a.render().tobytes() == b.render().tobytes()
        for w in (a, b):
            w.reset(Pose2D(-1.0, -6.0, math.radians(-15.0)))
            for v, wz in [(0.5, 0.3), (0.2, -0.4), (0.0, 0.8)]:
                w.set_command(v, wz)
                w.step(0.4)
        pa, pb = np.array(a.pose()), np.array(b.pose())
        assert np.max(np.abs(pa - pb)) < 1e-9
        assert np.max(np.abs(np.subtract(a.twist(), b.twist()))) < 1e-9
        assert a.sim_time == b.sim_time
        assert a.render().tobytes() == b.render().tobytes()
    finally:
        a.close()
        b.close()


def test_different_seeds_differ(world):
    s0, s1 = build_scene('planar', 0), build_scene('planar', 1)
    assert not np.array_equal(s0.meshes[0].texture, s1.meshes[0].texture)
    with P3DXWorld('planar', seed=1) as other:
        world.reset(Pose2D(0.0, 0.0, 0.0))
        assert world.render().tobytes() != other.render().tobytes()


@pytest.mark.parametrize('name', SCENES)
def test_scenes_stand_in_front_of_the_target(name):
    scene = build_scene(name, 0)
    assert scene is build_scene(name, 0)  # cached
    assert len(scene.meshes) <= 40  # modest body count: render time
    for m in scene.meshes:
        assert np.min(m.vertices[:, 0]) > 0.0, m.name
        assert np.all((m.uvs >= 0.0) & (m.uvs <= 1.0)), m.name
        assert m.indices.max() < len(m.vertices)
    walls = [m for m in scene.meshes if m.name == 'wall']
    if name == 'general':
        assert scene.wall_x is None and not walls
    else:
        assert len(walls) == 1 and np.allclose(walls[0].vertices[:, 0], scene.wall_x)
        assert np.allclose(walls[0].normals, [-1.0, 0.0, 0.0])  # facing the target
        others = [m for m in scene.meshes if m.name != 'wall']
        assert all(np.max(m.vertices[:, 0]) < scene.wall_x for m in others)
    if name == 'planar':
        assert 8.0 <= scene.wall_x <= 10.0 and len(scene.meshes) == 1


def test_straight_line_moves_along_heading(world):
    # accelerating at a_max for v / a_max, then cruising: v T - v^2 / (2 a) in T seconds
    v, T = 0.3, 2.0
    for limits in (VelocityLimits(), VelocityLimits(a_max=3.0)):
        world.limits = limits
        world.reset(Pose2D(0.0, -5.0, 0.0))
        drive(world, v, 0.0, T)
        end = world.pose()
        expected = v * T - v * v / (2.0 * limits.a_max)
        assert end.z - (-5.0) == pytest.approx(expected, abs=0.02)  # phi = 0: dz > 0
        assert abs(end.x) < 0.01 and abs(end.phi) < 0.01
        assert world.twist()[0] == pytest.approx(v, abs=0.01)
    world.limits = VelocityLimits()
    # heading pi/2 (turned left of the optical axis): eq. 2 gives dx = -sin(phi) v < 0
    world.reset(Pose2D(0.0, -5.0, math.pi / 2.0))
    drive(world, v, 0.0, T)
    end = world.pose()
    assert end.x == pytest.approx(-(v * T - v * v / (2.0 * world.limits.a_max)), abs=0.02)
    assert abs(end.z + 5.0) < 0.01


def test_positive_w_turns_left(world):
    world.reset(Pose2D(0.0, -5.0, 0.0))
    twists = drive(world, 0.0, 0.5, 1.5)
    end = world.pose()
    # ramp at alpha_max = 1 rad/s^2 for 0.5 s, then 1 s at 0.5 rad/s
    assert end.phi == pytest.approx(0.5 * 1.5 - 0.5 ** 2 / 2.0, abs=0.02)
    assert math.hypot(end.x, end.z + 5.0) < 0.01  # turning on the spot
    assert twists[-1][1] == pytest.approx(0.5, abs=0.01)


def test_arc_follows_the_unicycle_model(world):
    # the paper's eq. 2 integrated over the commands the wheels were given
    world.reset(Pose2D(1.0, -8.0, math.radians(-20.0)))
    model = world.pose()
    for v, wz in [(0.5, 0.3), (0.4, -0.5), (0.2, 0.0)]:
        world.set_command(v, wz)
        for _ in range(30):
            world.step(0.05)
            model = unicycle_step(model, *world.applied_command, 0.05)
    end = world.pose()
    assert math.hypot(end.x - model.x, end.z - model.z) < 0.02
    assert abs(end.phi - model.phi) < 0.01


def test_speed_never_exceeds_limit(world):
    world.limits = VelocityLimits(a_max=2.0)
    try:
        world.reset(Pose2D(0.0, -15.0, 0.0))
        twists = drive(world, 5.0, 0.0, 1.5, dt=0.02)
        v = np.array([t[0] for t in twists])
        assert np.max(np.abs(v)) <= p3dx.MAX_V_MPS + 1e-3
        assert v[-1] == pytest.approx(p3dx.MAX_V_MPS, abs=0.01)
        assert world.applied_command[0] == pytest.approx(p3dx.MAX_V_MPS)
    finally:
        world.limits = VelocityLimits()


def test_reset_places_robot_at_rest(world):
    world.set_command(0.8, 0.0)
    world.step(0.5)
    target = Pose2D(1.5, -7.0, 0.3)
    world.reset(target)
    assert np.allclose(world.pose(), target, atol=1e-6)
    assert np.allclose(world.twist(), (0.0, 0.0), atol=1e-9)
    assert world.applied_command == (0.0, 0.0)
    world.step(0.5)  # the command was cleared: it stays put
    assert np.allclose(world.pose(), target, atol=1e-3)


def test_step_keeps_time_on_the_substep_grid(world):
    t0 = world.sim_time
    for _ in range(100):
        world.step(0.01)
    assert world.sim_time - t0 == pytest.approx(1.0, abs=1.0 / world.physics_hz)
    with pytest.raises(ValueError):
        world.step(-0.1)


def test_render_shape_and_target_image(world):
    world.reset(Pose2D(0.0, 0.0, 0.0))
    img = world.render()
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8
    assert img.flags['C_CONTIGUOUS']
    # the robot is invisible to its own camera: the target image is the render at (0, 0, 0)
    world.reset(Pose2D(3.0, -8.0, 0.5))
    assert world.render(Pose2D(0.0, 0.0, 0.0)).tobytes() == img.tobytes()


@pytest.mark.parametrize('name', SCENES)
def test_scene_is_seen_from_every_start(name):
    with P3DXWorld(name, seed=0) as w:
        for start in STARTS:
            w.reset(start)
            img = w.render()
            drawn = np.any(img != w._backdrop, axis=2)
            assert drawn.mean() > 0.04, (name, start)


def _add_marker(w: P3DXWorld, centre: np.ndarray, half: float, path: Path) -> None:
    """A small red two-sided square facing -X at ``centre`` (ROS world)."""
    v = np.array([[0, -half, -half], [0, half, -half], [0, half, half], [0, -half, half]], float)
    mesh = MeshSpec('marker', v, np.tile([-1.0, 0.0, 0.0], (4, 1)), np.zeros((4, 2)),
                    np.array([[0, 1, 2], [0, 2, 3], [0, 2, 1], [0, 3, 2]]))
    write_obj(path, mesh)
    cid = w.client_id
    vs = p.createVisualShape(p.GEOM_MESH, fileName=str(path), rgbaColor=[1, 0, 0, 1],
                             physicsClientId=cid)
    p.createMultiBody(0.0, -1, vs, basePosition=centre.tolist(), physicsClientId=cid)


@pytest.mark.parametrize('spec', [CameraSpec(), CameraSpec(width=480, height=240,
                                                           hfov_deg=50.0, height_m=0.6)])
def test_intrinsics_match_the_render(spec, tmp_path):
    pts = np.array([[5.0, 0.7, 1.2], [5.0, 1.0, 0.5], [3.0, -1.0, 0.3], [4.0, 0.5, 1.45],
                    [2.5, -0.6, 0.9], [6.0, -1.8, 0.2]])
    with P3DXWorld('general', seed=0, camera=spec) as w:
        cam = w.camera_model()
        assert isinstance(cam, PinholeCamera)
        f = (spec.width / 2.0) / math.tan(math.radians(spec.hfov_deg) / 2.0)
        assert cam.alpha_x == cam.alpha_y == pytest.approx(f)
        assert (cam.width, cam.height) == (spec.width, spec.height)
        for body in w.scene_bodies:  # markers only: hide the scene
            p.changeVisualShape(body, -1, rgbaColor=[0, 0, 0, 0], physicsClientId=w.client_id)
        for k, c in enumerate(pts):
            _add_marker(w, c, 0.02, tmp_path / f'm{k}.obj')
        pose = Pose2D(0.3, -1.0, 0.1)
        w.reset(pose)
        img = w.render().astype(int)
        red = (img[..., 0] > 90) & (img[..., 1] < 40) & (img[..., 2] < 40)
        pix, visible = cam.project(points_ros_to_paper(pts, spec.height_m), w.pose())
        assert visible.sum() >= 4
        for (u, v) in pix[visible]:
            r0, c0 = int(round(v)), int(round(u))
            win = red[max(0, r0 - 10):r0 + 11, max(0, c0 - 10):c0 + 11]
            rows, cols = np.nonzero(win)
            assert len(rows) > 4
            centroid = (cols.mean() + max(0, c0 - 10), rows.mean() + max(0, r0 - 10))
            assert np.hypot(centroid[0] - u, centroid[1] - v) < 1.0


def test_points_ros_to_paper_matches_pose_conversion():
    q = points_ros_to_paper(np.array([[4.0, 1.0, 0.45], [2.0, -3.0, 1.45]]), 0.45)
    assert np.allclose(q, [[-1.0, 0.0, 4.0], [3.0, -1.0, 2.0]])


def test_egl_unavailable_falls_back_with_a_warning(monkeypatch):
    monkeypatch.setattr(world_mod.p, 'loadPlugin', lambda *a, **k: -1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        with P3DXWorld('planar', seed=0, use_egl=True) as w:
            assert not w.using_egl
            assert w.camera_model().cx == w.camera.width / 2.0  # TinyRenderer's convention
    assert any(issubclass(c.category, RuntimeWarning) and 'EGL' in str(c.message)
               for c in caught)


def test_close_is_idempotent():
    w = P3DXWorld('planar', seed=0)
    w.close()
    w.close()
    with pytest.raises(RuntimeError):
        w.render()


def test_write_png_round_trip(tmp_path):
    import cv2
    img = np.random.default_rng(3).integers(0, 256, (13, 17, 3), dtype=np.uint8)
    write_png(tmp_path / 'a.png', img)
    back = cv2.imread(str(tmp_path / 'a.png'), cv2.IMREAD_COLOR)[:, :, ::-1]
    assert np.array_equal(back, img)
