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


def test_node_sections_override_the_shared_ones():
    flat = params.load_params_file(params.default_params_path(), 'p3dx_sim')
    assert flat['scene'] in ('planar', 'general', 'mixed')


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
