"""Camera realism profiles (sim.image_profiles): deterministic per seed, and they degrade."""
import numpy as np
import pytest

from twoview_servo_ros.sim.image_profiles import (PROFILES, apply_profile, frame_rng,
                                                  get_profile)


def _scene(h=120, w=160):
    rng = np.random.default_rng(7)
    img = (rng.random((h // 8, w // 8, 3)) * 255).astype(np.uint8)
    return np.kron(img, np.ones((8, 8, 1), np.uint8))  # blocks with sharp edges


@pytest.mark.parametrize('name', ['realistic', 'harsh'])
def test_same_seed_and_frame_same_image_other_seed_other_noise(name):
    img = _scene()
    a = apply_profile(img, name, frame_rng(3, 10), 'homing')
    b = apply_profile(img, name, frame_rng(3, 10), 'homing')
    c = apply_profile(img, name, frame_rng(4, 10), 'homing')
    d = apply_profile(img, name, frame_rng(3, 11), 'homing')
    assert a.shape == img.shape and a.dtype == np.uint8
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c) and not np.array_equal(a, d)


def test_clean_is_the_render_itself():
    img = _scene()
    assert np.array_equal(apply_profile(img, 'clean', frame_rng(0, 0), 'homing'), img)


def test_harsher_profiles_differ_more_and_homing_light_differs_from_target():
    img = _scene()
    err = {}
    for name in ('realistic', 'harsh'):
        tgt = apply_profile(img, name, frame_rng(0, 0), 'target').astype(float)
        hom = apply_profile(img, name, frame_rng(0, 0), 'homing').astype(float)
        err[name] = np.abs(tgt - img).mean()
        # the homing phase has its own exposure: darker on average than the target capture
        assert hom.mean() < tgt.mean() - 5.0
    assert 0.5 < err['realistic'] < err['harsh']


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match='unknown image profile'):
        get_profile('foggy')
    with pytest.raises(ValueError, match='phase'):
        apply_profile(_scene(), 'harsh', frame_rng(0, 0), 'teaching')
    with pytest.raises(ValueError, match='uint8'):
        apply_profile(np.zeros((4, 4, 3), np.float32), 'harsh', frame_rng(0, 0))
    assert set(PROFILES) == {'clean', 'realistic', 'harsh'}


@pytest.mark.sim
def test_rendered_frames_per_seed_and_features_survive_realistic():
    """Two worlds of one seed give the same profiled frame; the realistic target capture and
    a homing frame from 1 m back still match (the profile degrades, it does not blind)."""
    from twoview_servo_ros.core.features import FeatureMatcher
    from twoview_servo_ros.core.frames import Pose2D
    from twoview_servo_ros.sim.world import P3DXWorld
    a, b = P3DXWorld('mixed', seed=0), P3DXWorld('mixed', seed=0)
    try:
        fa = [apply_profile(w.render(), 'realistic', frame_rng(0, 5), 'homing') for w in (a, b)]
        assert np.array_equal(fa[0], fa[1])
        target = apply_profile(a.render(), 'realistic', frame_rng(0, 1), 'target')
        a.reset(Pose2D(0.2, -1.0, 0.0))
        homing = apply_profile(a.render(), 'realistic', frame_rng(0, 2), 'homing')
        fm = FeatureMatcher()
        fm.set_target(target, True)
        assert len(fm.match(homing, True)) >= 30
    finally:
        a.close()
        b.close()
