"""The photo scene (sim.photos, sim.scenes 'photo'): real photographs, per seed, matchable."""
import math
import sys

import numpy as np
import pytest

from twoview_servo_ros.core.estimation import TwoViewEstimator
from twoview_servo_ros.core.features import FeatureMatcher
from twoview_servo_ros.core.frames import Pose2D
from twoview_servo_ros.sim import photos
from twoview_servo_ros.sim.image_profiles import apply_profile, frame_rng
from twoview_servo_ros.sim.scenes import build_scene
from twoview_servo_ros.sim.world import P3DXWorld

pytestmark = pytest.mark.sim


def _textures(scene):
    return [m.texture for m in scene.meshes]


def test_same_seed_same_scene_other_seed_another():
    """Built afresh (no cache) from one seed, every texture and vertex is the same; another
    seed gives other photographs and another layout."""
    a = build_scene('photo', 0)
    build_scene.cache_clear()
    photos.load_photo.cache_clear()
    b = build_scene('photo', 0)
    assert a is not b and len(a.meshes) == len(b.meshes) == 12
    for ma, mb in zip(a.meshes, b.meshes):
        assert ma.name == mb.name
        assert np.array_equal(ma.vertices, mb.vertices)
        assert np.array_equal(ma.texture, mb.texture)
    c = build_scene('photo', 1)
    assert not np.array_equal(a.meshes[-1].texture, c.meshes[-1].texture)  # the walls
    va, vc = (np.concatenate([m.vertices for m in s.meshes]) for s in (a, c))
    assert va.shape != vc.shape or not np.allclose(va, vc)


def test_the_textures_are_the_photographs():
    """Posters are crops of the sample photographs, not shapes on flat colours: in every
    band of the wall most neighbouring texels differ (the procedural wall: about a quarter),
    every photograph is used, and no poster repeats another's cell."""
    def flat(texture):
        grey = texture.mean(axis=2)
        return [float((np.abs(np.diff(b, axis=1)) < 0.5).mean())
                for b in np.array_split(grey, 4, axis=0)]

    wall = next(m for m in build_scene('photo', 0).meshes if m.name == 'wall').texture
    procedural = next(m for m in build_scene('mixed', 0).meshes if m.name == 'wall').texture
    assert max(flat(wall)) < 0.5 < min(flat(procedural))
    tex = photos.PhotoTexturer(np.random.default_rng(0))
    tex(60.0, 12.0, 64.0, 0.25, 2.0)
    assert tex.dealt >= 2 * len(photos.PHOTOS)  # every photograph, each cut into cells
    cells = [(tex.order[k % len(tex.order)], photos._grid_cell(k // len(tex.order)))
             for k in range(tex.dealt)]
    assert len(set(cells)) == len(cells)


def test_two_nearby_views_match():
    """The servo's own matcher and estimator find the scene's geometry between the target
    view and views 1.5 m and 3 m away (ORB, the package defaults)."""
    with P3DXWorld('photo', seed=0) as w:
        cam = w.camera_model()
        target = w.render(Pose2D(0.0, 0.0, 0.0))
        fm = FeatureMatcher()
        fm.set_target(target, True)
        est = TwoViewEstimator(cam)
        for pose, n_min in ((Pose2D(0.3, -1.5, math.radians(5.0)), 120),
                            (Pose2D(1.0, -3.0, 0.0), 50)):
            m = fm.match(w.render(pose), True)
            g = est(m.current_px, m.target_px, 1.0)
            assert len(m.current_px) >= n_min, pose
            assert g.f_valid and g.f_inliers >= 0.6 * n_min, (pose, g.f_inliers)
            assert g.h_valid, pose  # the wall is the dominant plane


def test_rendered_frames_are_the_same_per_seed():
    """Two worlds of one seed render the same frame, clean and through a profile."""
    pose = Pose2D(-0.5, -4.0, math.radians(6.0))
    with P3DXWorld('photo', seed=0) as a, P3DXWorld('photo', seed=0) as b:
        fa, fb = a.render(pose), b.render(pose)
        assert np.array_equal(fa, fb)
        assert np.array_equal(apply_profile(fa, 'harsh', frame_rng(0, 3), 'homing'),
                              apply_profile(fb, 'harsh', frame_rng(0, 3), 'homing'))


def test_without_scikit_image_the_error_says_so(monkeypatch):
    photos.load_photo.cache_clear()
    monkeypatch.setitem(sys.modules, 'skimage', None)  # import skimage raises ImportError
    try:
        with pytest.raises(ImportError, match='scikit-image'):
            photos.load_photo('astronaut')
    finally:
        photos.load_photo.cache_clear()
