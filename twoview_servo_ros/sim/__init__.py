"""PyBullet simulation layer: a P3-DX, generated scenes (procedural or photo textures), a camera.

Imports ``core`` and pybullet, never rclpy. See :class:`world.P3DXWorld`.
"""
from .scenes import SCENES, Scene, build_scene
from .world import URDF_PATH, CameraSpec, P3DXWorld, points_ros_to_paper

__all__ = ['SCENES', 'Scene', 'build_scene', 'URDF_PATH', 'CameraSpec', 'P3DXWorld',
           'points_ros_to_paper']
