"""The parameter schema (core/schema.py) against everything derived from it or beside it."""
import pytest
import yaml

from twoview_servo_ros.core import params, schema
from twoview_servo_ros.core.ranges import RANGES
from twoview_servo_ros.devtools import docs as schema_docs


def test_every_field_of_every_section_is_documented_and_nothing_else():
    fields = set(params.all_defaults())
    assert set(schema.DOCS) == fields, (sorted(fields - set(schema.DOCS)),
                                        sorted(set(schema.DOCS) - fields))
    for name, doc in schema.DOCS.items():
        assert doc.text and '\n' not in doc.text, name


def test_the_ranges_name_only_documented_parameters():
    assert set(RANGES) <= set(schema.DOCS)


@pytest.mark.parametrize('name', [n for n, d in schema.DOCS.items() if d.choices])
def test_the_choices_are_what_the_dataclass_accepts(name):
    section, key = name.split('.', 1)
    cls = params.SECTIONS[section]
    for choice in schema.DOCS[name].choices:
        cls(**{key: choice})  # each documented choice builds
    with pytest.raises(ValueError):
        cls(**{key: 'no_such_choice'})


def test_the_committed_readme_and_params_file_are_the_schema_s():
    # fails when a default, a range or a description changed without
    # `python -m twoview_servo_ros.devtools.docs`
    assert schema_docs.main(['--check']) == 0


def test_the_params_file_block_reads_back_as_the_defaults():
    doc = yaml.safe_load(schema.wildcard_yaml())
    flat = params.flatten(doc['/**']['ros__parameters'])
    defaults = params.all_defaults()
    assert flat.keys() == defaults.keys()
    for name, value in defaults.items():
        assert type(flat[name]) is type(value) and flat[name] == value, name


@pytest.mark.parametrize('value,text', [(1e-06, '1.0e-06'), (0.5, '0.5'), (3, '3'),
                                        (True, 'true'), ([], '[]'), ('psi', 'psi')])
def test_yaml_values_keep_their_type(value, text):
    assert schema.yaml_value(value) == text
    assert yaml.safe_load(f'k: {text}')['k'] == value


def test_a_stale_table_is_found(tmp_path, monkeypatch):
    readme = tmp_path / 'README.md'
    table = schema.params_table().replace('| `controller.T1` | `40.0` |',
                                          '| `controller.T1` | `41.0` |')
    readme.write_text(f'x\n{schema_docs.BEGIN}\n{table}{schema_docs.END}\ny\n')
    (tmp_path / 'config').mkdir()
    (tmp_path / 'config' / 'twoview_servo.yaml').write_text(
        schema.wildcard_yaml() + '\n' + schema_docs.NODE_SECTIONS + '\n')
    monkeypatch.setattr(schema_docs, 'ROOT', tmp_path)
    assert schema_docs.main(['--check']) == 1
    assert schema_docs.main([]) == 0
    assert schema_docs.main(['--check']) == 0
    assert '`41.0`' not in readme.read_text()


def test_descriptions_name_unit_range_and_default():
    d = schema.describe('controller.T1', 40.0)
    assert 'pre-phase' in d and 'unit s' in d and 'range [0, 1000]' in d and 'default 40.0' in d
    assert 'one of pose, paper' in schema.describe('controller.homography_law', 'pose')


def test_the_fallback_camera_is_the_simulator_s_rendered_camera():
    """camera.* is what a node uses until camera_info arrives: the simulator's default
    camera, principal point as TinyRenderer renders it (cy = H / 2 - 1)."""
    from twoview_servo_ros.sim.world import CameraSpec, _tiny_renderer_camera
    cam = _tiny_renderer_camera(CameraSpec())
    for k in ('alpha_x', 'alpha_y', 'cx', 'cy', 'width', 'height'):
        want = getattr(cam, k)
        got = schema.param('model_estimator', f'camera.{k}').default
        assert got == pytest.approx(want, rel=1e-12), k
    assert schema.param('model_estimator', 'camera.cy').default == 239.0
    assert schema.param('switching_controller', 'camera.alpha_x').default == \
        schema.param('model_estimator', 'camera.alpha_x').default
