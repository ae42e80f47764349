"""Rigs: the named ones say what the real-camera issue asks, and a bad file is refused by
name."""
from __future__ import annotations

import pytest
import yaml

from twoview_servo_ros.core.params import node_configs
from twoview_servo_ros.sim.rigs import RIG_NAMES, load_rig


def test_the_named_rigs_are_the_cameras_they_stand_for():
    ideal, typical, harsh, paper = (load_rig(n) for n in RIG_NAMES)
    assert ideal.lockstep and ideal.camera.lens.identity and ideal.mount.level
    assert ideal.clock.camera_hz == 10.0 and ideal.base.time_constant_s == 0.0
    assert (typical.mount.forward_m, typical.mount.height_m, typical.mount.pitch_deg) == (
        0.20, 0.35, 8.0)
    assert typical.camera.hfov_deg == 90.0 and typical.camera.lens.model == 'plumb_bob'
    assert typical.camera.d == (-0.25, 0.07, 0.0, 0.0, 0.0)
    assert (typical.clock.camera_hz, typical.clock.latency_s) == (15.0, 0.10)
    assert typical.image_profile == 'realistic' and typical.base.time_constant_s == 0.15
    assert (harsh.mount.forward_m, harsh.mount.left_m, harsh.mount.pitch_deg,
            harsh.mount.roll_deg) == (0.30, 0.03, 15.0, 1.5)
    assert harsh.camera.lens.fisheye and harsh.camera.hfov_deg == 120.0
    assert (harsh.clock.camera_hz, harsh.clock.latency_s) == (5.0, 0.25)
    assert (harsh.base.time_constant_s, harsh.base.slip_sigma) == (0.3, 0.05)
    assert (paper.camera.width, paper.camera.height, paper.camera.hfov_deg) == (480, 240, 60.0)
    assert (paper.clock.camera_hz, paper.mount.height_m, paper.mount.pitch_deg) == (
        0.75, 0.5, 0.0)


def _write(tmp_path, doc) -> str:
    p = tmp_path / 'rig.yaml'
    p.write_text(yaml.safe_dump(doc))
    return str(p)


@pytest.mark.parametrize('doc,words', [
    ({'mount': {'pitch_dg': 3.0}}, "unknown key 'mount.pitch_dg'"),
    ({'mount': {'pitch_dg': 3.0}}, "did you mean 'mount.pitch_deg'"),
    ({'camra': {}}, "unknown key 'camra'"),
    ({'clock': {'camera_hz': 100.0}}, 'clock.camera_hz must be in [0.5, 60]'),
    ({'mount': {'pitch_deg': 80.0}}, 'pitch_deg must be in [-60, 60]'),
    ({'camera': {'distortion_model': 'fisheye', 'd': [0.1, 0, 0, 0]}},
     "unknown distortion_model 'fisheye'"),
    ({'camera': {'distortion_model': 'plumb_bob', 'd': [0.1, 0.2]}}, 'takes 5 coefficients'),
    ({'image_profile': 'foggy'}, "image_profile 'foggy'"),
    ({'base': {'slip_sigma': 'some'}}, 'base.slip_sigma must be a number'),
    ({'servo': {'T1': 50.0, 'T2': 40.0}}, 'T1 (50.0) must be smaller than T2'),
])
def test_a_bad_rig_file_is_refused_by_name(tmp_path, doc, words):
    with pytest.raises(ValueError) as err:
        load_rig(_write(tmp_path, doc))
    assert words in str(err.value)


def test_an_unknown_rig_name_says_which_exist():
    with pytest.raises(ValueError, match="unknown rig 'typcal'.*did you mean 'typical'"):
        load_rig('typcal')


def test_a_rig_file_holds_only_what_it_changes(tmp_path):
    rig = load_rig(_write(tmp_path, {'mount': {'forward_m': 0.15}}))
    assert rig.mount.forward_m == 0.15 and rig.mount.pitch_deg == 0.0
    assert rig.clock.camera_hz == 10.0 and rig.name == 'rig'


def test_the_belief_lies_under_the_users_params_file(tmp_path):
    """A rig sets the nodes' defaults; an explicit params file overrides it."""
    rig = load_rig('typical')
    configs, _ = node_configs(None, rig.belief())
    assert configs['mount'].pitch_deg == 8.0 and configs['mount'].forward_m == 0.2
    user = tmp_path / 'p.yaml'
    user.write_text('/**:\n  ros__parameters:\n    mount:\n      pitch_deg: 7.0\n')
    configs, _ = node_configs(str(user), rig.belief())
    assert configs['mount'].pitch_deg == 7.0 and configs['mount'].forward_m == 0.2
    wrong, _ = node_configs(None, rig.belief({'mount.pitch_deg': 1.0,
                                              'mount.forward_m': 0.02}))
    assert wrong['mount'].pitch_deg == 9.0 and wrong['mount'].forward_m == pytest.approx(0.22)
    with pytest.raises(ValueError, match="belief error on 'mount.pich_deg'"):
        rig.belief({'mount.pich_deg': 1.0})
