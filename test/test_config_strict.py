"""Strict configuration: typos and wrong types are errors, in the CLI and in the nodes; a params
file is an overlay on the package defaults; the schema in core.params agrees with what the
nodes declare."""
import dataclasses
import subprocess
from pathlib import Path

import pytest

from twoview_servo_ros import cli
from twoview_servo_ros.processes import graph
from twoview_servo_ros.core import params
from twoview_servo_ros.core import schema as core_schema
from twoview_servo_ros.core.ranges import RANGES, range_errors

DOMAIN_ID = 191
SCHEMA_DOMAIN_ID = 192

BAD = {  # file text -> (the bad name, the nearest valid one)
    'section': ('/**:\n  ros__parameters:\n    controler:\n      T1: 30.0\n',
                "'controler'", "'controller'"),
    'wildcard': ('/*:\n  ros__parameters:\n    controller:\n      T1: 30.0\n',
                 "'/*'", "'/**'"),
    'ros_parameters': ('/**:\n  ros_parameters:\n    controller:\n      T1: 30.0\n',
                       "'ros_parameters'", "'ros__parameters'"),
    'node': ('/switching_controler:\n  ros__parameters:\n    autostart: true\n',
             "'/switching_controler'", "'/switching_controller'"),
    'key': ('/**:\n  ros__parameters:\n    controller:\n      k_cc: 0.3\n',
            "'controller.k_cc'", "'controller.k_c'"),
    'node_key': ('/switching_controller:\n  ros__parameters:\n    watchdog_timout_s: 1.0\n',
                 "'watchdog_timout_s'", "'watchdog_timeout_s'"),
    'string_for_float': ('/**:\n  ros__parameters:\n    controller:\n      T1: "forty"\n',
                         'controller.T1', 'double'),
    'bool_for_float': ('/**:\n  ros__parameters:\n    controller:\n      k_c: true\n',
                       'controller.k_c', 'double'),
    'int_for_float': ('/**:\n  ros__parameters:\n    controller:\n      T1: 30\n',
                      'controller.T1', '30.0'),
    'float_for_int': ('/**:\n  ros__parameters:\n    matcher:\n      n_features: 500.0\n',
                      'matcher.n_features', 'integer'),
    'int_array': ('/**:\n  ros__parameters:\n    policy:\n      schedule_s: [10, 20]\n',
                  'policy.schedule_s', 'double_array'),
    # the nodes' own parameters, in /** and in their sections (the bag tools' too)
    'wildcard_node_key': ('/**:\n  ros__parameters:\n    image_transprot: compressed\n',
                          "'image_transprot'", "'image_transport'"),
    'bag_node_key': ('/bag_play:\n  ros__parameters:\n    rat: 2.0\n', "'rat'", "'rate'"),
    'int_for_float_node': ('/p3dx_sim:\n  ros__parameters:\n    camera_rate_hz: 10\n',
                           'camera_rate_hz', '10.0'),
    'string_for_array': ('/bag_record:\n  ros__parameters:\n    topics: cmd_vel\n',
                         'topics', 'string_array'),
}


def write(tmp_path, text: str, name: str = 'p.yaml') -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize('case', list(BAD))
def test_the_cli_exits_2_naming_the_bad_name_and_the_nearest(case, tmp_path, capsys):
    text, bad, nearest = BAD[case]
    path = write(tmp_path, text)
    rc = cli.main(['synth', '--params', str(path), '--duration', '1'])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert bad in err and nearest in err, err


def test_a_partial_file_loads_on_top_of_the_package_defaults(tmp_path):
    path = write(tmp_path, '/**:\n  ros__parameters:\n    controller:\n      k_c: 0.3\n'
                           '    matcher:\n      ratio: 0.7\n'
                           '/switching_controller:\n  ros__parameters:\n'
                           '    limits:\n      v_max: 0.5\n')
    base, base_limits = params.node_configs(None)
    got, limits = params.node_configs(path)
    assert got['controller'] == dataclasses.replace(base['controller'], k_c=0.3)
    assert got['matcher'] == dataclasses.replace(base['matcher'], ratio=0.7)
    assert got['estimator'] == base['estimator'] and got['policy'] == base['policy']
    assert limits == dataclasses.replace(base_limits, v_max=0.5)
    # the defaults file's own values are the base, not only the dataclass defaults
    full = params.load_node_params('switching_controller', [params.default_params_path()])
    assert base['controller'].T2 == full['controller.T2']
    assert cli.load_configs(str(path))['controller'].k_c == 0.3


def test_a_node_section_beats_wildcard_values_whatever_the_file_order(tmp_path):
    a = write(tmp_path, '/switching_controller:\n  ros__parameters:\n    controller:\n'
                        '      k_c: 0.3\n', 'a.yaml')
    b = write(tmp_path, '/**:\n  ros__parameters:\n    controller:\n      k_c: 0.4\n'
                        '      k_t: 0.45\n', 'b.yaml')
    flat = params.load_node_params('switching_controller', [a, b])
    assert flat['controller.k_c'] == 0.3 and flat['controller.k_t'] == 0.45
    assert 'matcher.ratio' not in flat  # the controller declares no matcher parameters


def test_python_values_are_typed_too():
    with pytest.raises(ValueError, match='controller.k_c'):
        params.build('controller', {'controller.k_c': True})
    with pytest.raises(ValueError, match='controller.T1'):
        params.build('controller', {'controller.T1': 'forty'})
    assert params.build('controller', {'controller.T1': 30}).T1 == 30.0  # int is fine here


def test_every_numeric_field_has_a_range_and_the_dataclasses_enforce_it():
    for section, cls in params.SECTIONS.items():
        for f in dataclasses.fields(cls):
            key = f'{section}.{f.name}'
            default = getattr(cls(), f.name)
            if isinstance(default, (int, float)) and not isinstance(default, bool):
                assert key in RANGES, f'{key} has no range'
        assert range_errors(section, cls()) == [], section
    for key, (lo, hi) in RANGES.items():
        section, name = key.split('.', 1)
        cls = params.SECTIONS[section]
        default = getattr(cls(), name)
        assert lo <= default <= hi, f'{key}: default {default} outside [{lo}, {hi}]'
        outside = hi * 2 + 1 if isinstance(default, int) else hi * 2 + 1.0
        with pytest.raises(ValueError, match=name):
            cls(**{name: outside})


@pytest.mark.ros
@pytest.mark.parametrize('case', ['key', 'node_key', 'string_for_float', 'bool_for_float'])
def test_a_node_refuses_to_start_and_its_log_names_the_parameter(case, tmp_path, child_env):
    text, bad, nearest = BAD[case]
    path = write(tmp_path, text)
    r = subprocess.run(graph.command('controller_node', [params.default_params_path(), path]),
                       env=child_env(DOMAIN_ID), capture_output=True, text=True, timeout=60)
    log = r.stdout + r.stderr
    assert r.returncode == 2, log
    assert bad.strip("'") in log and 'Traceback' not in log, log
    if case in ('key', 'node_key'):
        assert nearest.strip("'") in log, log


def node_makers(tmp_path) -> dict:
    """node name -> (class, overrides): every node of the package. The player needs a bag
    (and waits, so that it does not shut the context down when done); the recorder a place
    to write (by default it writes into the working directory)."""
    from rclpy.parameter import Parameter

    from twoview_servo_ros.nodes.bag_play_node import BagPlayNode
    from twoview_servo_ros.nodes.bag_record_node import BagRecordNode
    from twoview_servo_ros.nodes.controller_node import ControllerNode
    from twoview_servo_ros.nodes.estimator_node import EstimatorNode
    from twoview_servo_ros.nodes.matcher_node import MatcherNode
    from twoview_servo_ros.nodes.sim_node import SimNode
    from twoview_servo_ros.wire.bag import BagWriter, qos_profile_yaml
    from twoview_servo_ros.wire.bag import messages as M
    bag = tmp_path / 'play'
    with BagWriter(bag) as w:
        w.add_topic('/cmd_vel', 'geometry_msgs/msg/Twist', qos_profile_yaml())
        w.write('/cmd_vel', 1_000_000, M.twist_to_msg(0.0, 0.0))
    return {'feature_matcher': (MatcherNode, []), 'model_estimator': (EstimatorNode, []),
            'switching_controller': (ControllerNode, []), 'p3dx_sim': (SimNode, []),
            'bag_record': (BagRecordNode, [Parameter('output', value=str(tmp_path / 'rec'))]),
            'bag_play': (BagPlayNode, [Parameter('bag', value=str(bag)),
                                       Parameter('delay_s', value=60.0)])}


@pytest.mark.ros
@pytest.mark.sim
def test_the_schema_agrees_with_what_the_nodes_declare(ros_context, tmp_path):
    ctx = ros_context(SCHEMA_DOMAIN_ID)
    from rclpy.parameter import Parameter
    kinds = {Parameter.Type.BOOL: 'bool', Parameter.Type.INTEGER: 'integer',
             Parameter.Type.DOUBLE: 'double', Parameter.Type.STRING: 'string',
             Parameter.Type.DOUBLE_ARRAY: 'double_array',
             Parameter.Type.STRING_ARRAY: 'string_array'}
    makers = node_makers(tmp_path)
    assert set(makers) == set(core_schema.NODES)
    for name, (cls, overrides) in makers.items():
        node = cls(context=ctx, parameter_overrides=overrides)
        given = {p.name for p in overrides}
        try:
            declared = {n: p for n, p in node._parameters.items()}
            schema = params.node_defaults(name)
            assert set(declared) == set(schema), name
            ranges = params.node_ranges(name)
            own = {p.name: p for p in core_schema.node_params(name)}
            for n, p in declared.items():
                assert kinds[p.type_] == params.ros_type(schema[n]), (name, n)
                if n not in ('start_type_description_service',) and n not in given:
                    assert p.value == schema[n] or list(p.value) == list(schema[n]), (name, n)
                d = node.describe_parameter(n)
                rng = d.floating_point_range or d.integer_range
                want = ranges.get(n)
                got = (rng[0].from_value, rng[0].to_value) if rng else None
                assert got == (tuple(float(v) if kinds[p.type_] == 'double' else v
                                     for v in want) if want else None), (name, n, got, want)
                # what `ros2 param describe` says: the schema's
                if n in core_schema.DOCS:
                    assert d.description == core_schema.describe(n, schema[n]), (name, n)
                elif n in own:
                    assert d.description == core_schema.description(own[n]), (name, n)
        finally:
            node.destroy_node()


@pytest.mark.ros
@pytest.mark.parametrize('node,name,value,words', [
    ('feature_matcher', 'image_transport', 'jpeg', ("'raw'", "'compressed'")),
    ('model_estimator', 'image_transport', 'jpeg', ("'raw'",)),
    ('bag_record', 'storage', 'zip', ("'mcap'", "'sqlite3'")),
    ('model_estimator', 'debug_image_max_hz', -1.0, ()),
    ('feature_matcher', 'best_effort_input', 'yes', ()),
    ('switching_controller', 'limits.v_max', 0.0, ()),
])
def test_a_node_refuses_a_bad_value_of_its_own_by_name(node, name, value, words, ros_context,
                                                       tmp_path):
    """Outside its choices, out of range or of the wrong type: the node does not start,
    and the reason names the parameter (run_node logs it and exits 2)."""
    from rclpy.parameter import Parameter
    ctx = ros_context(SCHEMA_DOMAIN_ID)
    cls, overrides = node_makers(tmp_path)[node]
    with pytest.raises(params.ParamsError, match=name.replace('.', r'\.')) as err:
        cls(context=ctx, parameter_overrides=overrides + [Parameter(name, value=value)])
    assert all(w in str(err.value) for w in words), str(err.value)


def test_sim_gives_the_nodes_the_defaults_then_the_overlay(tmp_path):
    import argparse
    from twoview_servo_ros.processes import launcher
    overlay = write(tmp_path, '/**:\n  ros__parameters:\n    controller:\n      k_c: 0.3\n')
    args = argparse.Namespace(start=[1.0, -3.0, 0.0], lockstep_timeout=5.0, scene='mixed',
                              seed=0, controller='switching')
    for cmd in launcher.node_commands(args, str(overlay)).values():
        files = [cmd[i + 1] for i, a in enumerate(cmd) if a == '--params-file']
        assert files == [str(params.default_params_path()), str(overlay)]


@pytest.mark.parametrize('argv', [['sweep', '--n', '1', '--workers', '1'], ['sim', '--quiet'],
                                  ['replay', 'BAGDIR']])
def test_every_subcommand_checks_the_file_before_it_starts(argv, tmp_path, capsys):
    """(replay: an existing directory, so that the bag argument itself passes its check.)"""
    text, bad, nearest = BAD['key']
    path = write(tmp_path, text)
    (tmp_path / 'bag').mkdir()
    argv = [str(tmp_path / 'bag') if a == 'BAGDIR' else a for a in argv]
    rc = cli.main(argv + ['--params', str(path)])
    err = capsys.readouterr().err
    assert rc == 2 and bad in err and nearest in err, err
