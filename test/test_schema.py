"""The parameter schema (core/schema.py) against everything derived from it or beside it:
the dataclasses, the ranges, the generated table and params file, the code it names."""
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


def test_the_committed_table_and_params_file_are_the_schema_s():
    # fails when a default, a range or a description changed without
    # `python -m twoview_servo_ros.devtools.docs` (make docs)
    assert schema_docs.main(['--check']) == 0


def test_the_params_file_block_reads_back_as_the_defaults():
    doc = yaml.safe_load(schema.wildcard_yaml())
    flat = params.flatten(doc['/**']['ros__parameters'])
    defaults = {**params.all_defaults(),
                **{p.name: p.value for p in schema.NODE_PARAMS if p.wildcard}}
    assert flat.keys() == defaults.keys()
    for name, value in defaults.items():
        assert type(flat[name]) is type(value) and flat[name] == value, name


def _file_sections() -> dict[str, dict]:
    """The package params file as YAML reads it: section -> flat parameters."""
    doc = yaml.safe_load(params.default_params_path().read_text())
    return {k: params.flatten(v['ros__parameters']) for k, v in doc.items()}


@pytest.mark.parametrize('node', list(schema.NODES))
def test_every_parameter_of_every_node_is_in_the_params_file_once_with_its_default(node):
    """What each node reads from the package file (``/**``, then its own section) is every
    parameter it declares but rclpy's own, with the schema's default and type, each from
    one place: its section or ``/**``, never both."""
    sections = _file_sections()
    assert set(sections) == {'/**'} | {'/' + n for n in schema.NODES}
    wild, own = sections['/**'], sections['/' + node]
    declared = params.node_defaults(node)
    for p in schema.ROS_AUTOMATIC:
        assert p.name not in wild and p.name not in own
        del declared[p.name]
    mine = {k: v for k, v in {**wild, **own}.items() if k in declared}
    assert mine.keys() == declared.keys(), sorted(set(declared) ^ set(mine))
    for name, value in declared.items():
        assert type(mine[name]) is type(value) and mine[name] == value, (node, name)
        assert (name in wild) != (name in own), (node, name)
    assert set(own) <= set(declared), sorted(set(own) - set(declared))
    # the strict loader reads it the same way
    assert params.load_node_params(node, [params.default_params_path()]) == mine


def test_the_node_declarations_are_consistent():
    seen = set()
    for p in schema.NODE_PARAMS:
        assert p.nodes and set(p.nodes) <= set(schema.NODES), p.name
        for node in p.nodes:
            assert (node, p.name) not in seen, f'{node} declares {p.name} twice'
            seen.add((node, p.name))
        assert p.text and '\n' not in p.text, p.name
        params.ros_type(p.value)  # a type rclpy declares
        if p.range is not None:
            assert isinstance(p.default, (int, float)) and not isinstance(p.default, bool)
            assert p.range[0] <= p.default <= p.range[1], p.name
            if isinstance(p.default, int):
                assert all(isinstance(v, int) for v in p.range), p.name
        if p.choices is not None:
            assert p.default in p.choices, p.name
        assert p.name.split('.', 1)[0] not in params.SECTIONS, f'{p.name}: a config field'
    # a /** value reaches every node: a wildcard name is no other declaration's
    names = [p.name for p in schema.all_params()]
    for p in schema.NODE_PARAMS:
        if p.wildcard:
            assert names.count(p.name) == 1, p.name


def test_a_parameter_of_several_nodes_is_declared_once():
    for name, nodes in [('image_transport', {'feature_matcher', 'model_estimator'}),
                        ('camera.alpha_x', {'model_estimator', 'switching_controller'}),
                        ('camera.width', {'p3dx_sim', 'model_estimator'}),
                        ('camera.d', {'p3dx_sim', 'model_estimator'})]:
        decl = [p for p in schema.NODE_PARAMS if p.name == name]
        assert len(decl) == 1 and set(decl[0].nodes) == nodes, name
    # two parameters of one name: the recorder's topics and the player's
    assert schema.param('bag_record', 'topics').default[0] == 'camera/image_raw'
    assert schema.param('bag_play', 'topics').default == ('',)


def test_the_choices_are_those_of_the_code_that_uses_them():
    from twoview_servo_ros.core.lens import LENS_MODELS
    from twoview_servo_ros.sim.image_profiles import PROFILES
    from twoview_servo_ros.sim.scenes import SCENES
    from twoview_servo_ros.wire.bag.io import STORAGES
    assert schema.param('p3dx_sim', 'scene').choices == tuple(SCENES)
    assert set(schema.param('p3dx_sim', 'image_profile').choices) == set(PROFILES)
    assert set(schema.param('bag_record', 'storage').choices) == set(STORAGES)
    text = schema.param('model_estimator', 'camera.distortion_model').text
    assert all(m in text for m in LENS_MODELS if m)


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


@pytest.mark.parametrize('value,text', [(1e-06, '1.0e-06'), (0.5, '0.5'), (3, '3'),
                                        (True, 'true'), ([], '[]'), ('psi', 'psi'),
                                        ('', "''"), ([''], "['']"), ('true', "'true'"),
                                        ('1.5', "'1.5'"), ('a: b', "'a: b'"),
                                        (['camera/image_raw', 'clock'],
                                         '[camera/image_raw, clock]')])
def test_yaml_values_keep_their_type(value, text):
    assert schema.yaml_value(value) == text
    assert yaml.safe_load(f'k: {text}')['k'] == value


def test_a_stale_file_is_found(tmp_path, monkeypatch):
    (tmp_path / 'docs').mkdir()
    (tmp_path / 'config').mkdir()
    page = tmp_path / 'docs' / 'parameters.md'
    page.write_text(schema.params_page().replace('| `controller.T1` | `switching_controller` '
                                                 '| `/**` | `40.0` |',
                                                 '| `controller.T1` | `switching_controller` '
                                                 '| `/**` | `41.0` |'))
    assert '`41.0`' in page.read_text()
    (tmp_path / 'config' / 'twoview_servo.yaml').write_text(schema.params_yaml())
    monkeypatch.setattr(schema_docs, 'ROOT', tmp_path)
    assert schema_docs.main(['--check']) == 1
    assert schema_docs.main([]) == 0
    assert schema_docs.main(['--check']) == 0
    assert '`41.0`' not in page.read_text()
    (tmp_path / 'config' / 'twoview_servo.yaml').unlink()  # a missing file is written too
    assert schema_docs.main(['--check']) == 1
    assert schema_docs.main([]) == 0
    assert (tmp_path / 'config' / 'twoview_servo.yaml').read_text() == schema.params_yaml()


def test_descriptions_name_unit_range_and_default():
    d = schema.describe('controller.T1', 40.0)
    assert 'pre-phase' in d and 'unit s' in d and 'range [0, 1000]' in d and 'default 40.0' in d
    assert 'one of pose, paper' in schema.describe('controller.homography_law', 'pose')
    d = schema.description(schema.param('p3dx_sim', 'camera_rate_hz'))
    assert 'unit Hz' in d and 'range [0.1, 1000]' in d and 'default 10.0' in d
    assert 'one of raw, compressed' in schema.description(
        schema.param('feature_matcher', 'image_transport'))
