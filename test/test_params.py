"""The params file is the one source of tuning: it builds valid configs, and it states the
core defaults (so the synthetic tools, the tests and the nodes run the same settings)."""
import dataclasses

import pytest

from twoview_servo_ros.core import params


def test_params_file_builds_and_matches_the_dataclass_defaults():
    path = params.default_params_path()
    flat = params.load_params_file(path)
    configs = params.configs_from_flat(flat)
    for section, cfg in configs.items():
        default = params.SECTIONS[section]()
        for f in dataclasses.fields(cfg):
            key = f'{section}.{f.name}'
            if key in flat:
                assert getattr(cfg, f.name) == getattr(default, f.name), (
                    f'{key}: the params file says {getattr(cfg, f.name)!r}, the code default '
                    f'is {getattr(default, f.name)!r}')


def test_node_sections_override_the_shared_ones(tmp_path):
    """A key in both ``/**`` and a node's section: that node reads its own value, every other
    reader the shared one; keys only in ``/**`` reach every node (both spellings of the node
    section, with and without the leading slash)."""
    path = tmp_path / 'p.yaml'
    path.write_text('/**:\n  ros__parameters:\n    controller: {T2: 80.0, T1: 40.0}\n'
                    '    estimator: {f_threshold_px: 1.5}\n'
                    '/switching_controller:\n  ros__parameters:\n    controller: {T2: 90.0}\n'
                    'model_estimator:\n  ros__parameters:\n    estimator: {f_threshold_px: 2.5}\n')
    own = params.load_params_file(path, 'switching_controller')
    assert own['controller.T2'] == 90.0 and own['controller.T1'] == 40.0
    assert own['estimator.f_threshold_px'] == 1.5
    assert params.load_params_file(path, 'model_estimator')['estimator.f_threshold_px'] == 2.5
    assert params.load_params_file(path, 'feature_matcher')['controller.T2'] == 80.0
    assert params.load_params_file(path)['controller.T2'] == 80.0
    # the package file: the simulator's own section adds its keys to the shared ones
    flat = params.load_params_file(params.default_params_path(), 'p3dx_sim')
    shared = params.load_params_file(params.default_params_path())
    assert 'scene' not in shared and flat['scene'] in ('planar', 'general', 'mixed')
    assert flat['controller.T2'] == shared['controller.T2']


@pytest.mark.parametrize('key,value', [('controller.T2', 0.0), ('controller.k_c', 100.0),
                                       ('policy.min_dwell_s', -1.0),
                                       ('estimator.confidence', 2.0)])
def test_out_of_range_values_are_rejected(key, value):
    with pytest.raises(ValueError, match=key.split('.')[1]):
        params.build(key.split('.')[0], {key: value})


def test_cross_field_and_unknown_keys_are_rejected():
    assert 'T1' in params.validate_flat({'controller.T1': 90.0, 'controller.T2': 80.0})
    assert 'unknown' in params.validate_flat({'controller.nope': 1.0})
    assert params.validate_flat({'controller.T1': 10.0}) == ''
