"""The launch files (launch/*.launch.py) and the node specs of the process graph they use.

The ``launch`` packages are not installed here: the facts live in ``graph`` (node specs per
graph, launch arguments), which is tested directly; the launch files are parsed, and run once
against a stand-in ``launch`` that records the actions they make.
"""
import ast
import importlib.util
import subprocess
import sys
import tempfile
import types
from pathlib import Path

import pytest
import yaml

from twoview_servo_ros.cli import types as cli_types
from twoview_servo_ros.processes import graph
from twoview_servo_ros.core.params import default_params_path
from twoview_servo_ros.sim.rigs import RIG_NAMES, load_rig

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILES = {'homing': ROOT / 'launch' / 'homing.launch.py',
                'sim': ROOT / 'launch' / 'sim.launch.py'}
SIM_TEACH_DOMAIN_ID = 173
TOPIC_CALLS = ('create_subscription', 'create_publisher')


def _topics_in_source(module: str) -> set[str]:
    """The topic names a node module publishes or subscribes (string constants in the topic
    argument of create_subscription / create_publisher, both arms of a conditional)."""
    tree = ast.parse((ROOT / 'twoview_servo_ros' / 'nodes' / f'{module}.py').read_text())
    found = set()
    for call in ast.walk(tree):
        if isinstance(call, ast.Call) and isinstance(call.func, ast.Attribute) \
                and call.func.attr in TOPIC_CALLS and len(call.args) >= 2:
            found |= {c.value for c in ast.walk(call.args[1])
                      if isinstance(c, ast.Constant) and isinstance(c.value, str)}
    return found


def _users_in_source(topic: str, modules=graph.CLOSED_LOOP) -> set[str]:
    return {m for m in modules if topic in _topics_in_source(m)}


def _specs(graph_name, tmp_path, **given):
    return {s.name: s for s in graph.launch_specs(graph_name, given, workdir=tmp_path)}


def _module(spec) -> str:
    return spec.module.rsplit('.', 1)[1]


# ------------------------------------------------------------------------------------------
# The graphs


def test_each_graph_is_its_nodes_in_data_flow_order(tmp_path):
    servo = ['feature_matcher', 'model_estimator', 'switching_controller']
    assert [s.name for s in graph.launch_specs('homing', {})] == servo
    assert list(_specs('sim', tmp_path, teach='false')) == ['p3dx_sim'] + servo
    assert list(_specs('sim', tmp_path)) == ['p3dx_sim'] + servo + ['sim_teach']


def test_every_executable_is_a_console_script_of_an_existing_module(tmp_path):
    scripts = dict(s.split(' = ') for s in graph.entry_points())
    for g in ('homing', 'sim'):
        for spec in _specs(g, tmp_path).values():
            assert scripts[spec.executable] == f'{spec.module}:main', spec.name
            assert importlib.util.find_spec(spec.module), spec.module


def test_the_topic_table_is_what_the_nodes_publish_and_subscribe():
    for topic, users in graph.TOPIC_USERS.items():
        assert _users_in_source(topic) == set(users), topic


@pytest.mark.parametrize('graph_name', ['homing', 'sim'])
def test_every_node_that_uses_a_camera_topic_gets_its_remap(graph_name, tmp_path):
    given = {'image': '/robot/cam/image', 'camera_info': '/robot/cam/info',
             'cmd_vel': '/robot/cmd_vel'}
    want = {'camera/image_raw': '/robot/cam/image',
            'camera/image_raw/compressed': '/robot/cam/image/compressed',
            'camera/camera_info': '/robot/cam/info', 'cmd_vel': '/robot/cmd_vel'}
    readers = _users_in_source('camera/camera_info')
    assert {'model_estimator', 'switching_controller'} <= {
        graph.NODE_OF_MODULE[m] for m in readers}
    for spec in _specs(graph_name, tmp_path, **given).values():
        remaps = dict(spec.remaps)
        for topic, to in want.items():  # from the sources, not from graph's own table
            if _module(spec) in _users_in_source(topic, graph.GRAPHS[graph_name]):
                assert remaps.get(topic) == to, (spec.name, topic)
        assert set(remaps) <= set(want), spec.name


def test_params_files_in_order_and_existing(tmp_path):
    mine = tmp_path / 'robot.yaml'
    mine.write_text('/**:\n  ros__parameters:\n    controller:\n      k_c: 0.3\n')
    for spec in _specs('homing', tmp_path, params_file=str(mine)).values():
        assert spec.params_files == (str(default_params_path()), str(mine))
    for spec in graph.launch_specs('homing', {}):
        assert spec.params_files == (str(default_params_path()),)
    sim = _specs('sim', tmp_path, params_file=str(mine), rig='typical')
    for name in ('p3dx_sim', 'feature_matcher', 'model_estimator', 'switching_controller'):
        files = sim[name].params_files
        assert files == (str(default_params_path()), str(tmp_path / 'rig_params.yaml'),
                         str(mine)), name
        assert all(Path(f).is_file() for f in files)
    assert yaml.safe_load((tmp_path / 'rig_params.yaml').read_text()) == \
        load_rig('typical').params_document()
    assert sim['sim_teach'].params_files == ()


def test_the_rig_argument_takes_every_named_rig_and_a_file(tmp_path):
    for name in RIG_NAMES:
        graph.launch_specs('sim', {'rig': name}, workdir=tmp_path)
        doc = yaml.safe_load((tmp_path / 'rig_params.yaml').read_text())
        assert doc == load_rig(name).params_document(), name
    rig = tmp_path / 'mine.yaml'
    rig.write_text('clock: {camera_hz: 5.0}\n')
    graph.launch_specs('sim', {'rig': str(rig)}, workdir=tmp_path)
    doc = yaml.safe_load((tmp_path / 'rig_params.yaml').read_text())
    assert doc['/p3dx_sim']['ros__parameters']['camera_rate_hz'] == 5.0
    with pytest.raises(ValueError, match='unknown rig'):
        graph.launch_specs('sim', {'rig': 'idael'}, workdir=tmp_path)


def test_homing_overrides_only_what_was_asked(tmp_path):
    plain = _specs('homing', tmp_path)
    for spec in plain.values():
        assert spec.overrides == {'use_sim_time': False}  # use_stamped etc.: the file's
    asked = _specs('homing', tmp_path, use_stamped='true', image_transport='compressed',
                   use_sim_time='true')
    assert asked['switching_controller'].overrides == {'use_sim_time': True,
                                                       'use_stamped': True}
    for name in ('feature_matcher', 'model_estimator'):
        assert asked[name].overrides == {'use_sim_time': True,
                                         'image_transport': 'compressed'}


def test_sim_settings_and_sim_time(tmp_path):
    specs = _specs('sim', tmp_path, scene='planar', seed='4', start='0.5, -4 10')
    assert specs['p3dx_sim'].overrides == {
        'lockstep': False, 'lockstep_timeout_s': graph.LOCKSTEP_TIMEOUT_S, 'scene': 'planar',
        'seed': 4, 'start_x': 0.5, 'start_z': -4.0, 'start_phi_deg': 10.0}
    for name in ('feature_matcher', 'model_estimator', 'switching_controller'):
        assert specs[name].overrides == {'use_sim_time': True}  # on the simulator's clock
    assert _specs('sim', tmp_path, lockstep='true')['p3dx_sim'].overrides['lockstep'] is True
    assert specs['sim_teach'].arguments == ('--timeout', '60')


@pytest.mark.parametrize('given, words', [
    ({'start': '1 -3'}, 'three numbers'), ({'start': '1 -3 x'}, 'three numbers'),
    ({'seed': 'one'}, 'an integer'), ({'lockstep': 'yes'}, 'one of'),
    ({'scene': 'forest'}, 'one of'), ({'params_file': '/no/such.yaml'}, 'no such file'),
    ({'teach_timeout': 'soon'}, 'seconds'),
])
def test_a_bad_sim_argument_is_refused_by_name(given, words, tmp_path):
    with pytest.raises(ValueError, match=words) as exc:
        graph.launch_specs('sim', given, workdir=tmp_path)
    assert next(iter(given)) in str(exc.value)


def test_an_unknown_argument_is_refused():
    with pytest.raises(KeyError, match='use_stamped'):
        graph.launch_specs('sim', {'use_stamped': 'true'})  # the simulator takes Twist only


def test_the_arguments_declare_valid_defaults():
    for g, args in graph.LAUNCH_ARGUMENTS.items():
        names = [a.name for a in args]
        assert len(names) == len(set(names)), g
        for a in args:
            assert not a.choices or a.default in a.choices, (g, a.name)
            assert a.description, (g, a.name)
    scene = next(a for a in graph.LAUNCH_ARGUMENTS['sim'] if a.name == 'scene')
    assert scene.choices == cli_types.RENDERED_SCENES
    rig = next(a for a in graph.LAUNCH_ARGUMENTS['sim'] if a.name == 'rig')
    assert all(n in rig.description for n in RIG_NAMES)
    homing = {a.name for a in graph.LAUNCH_ARGUMENTS['homing']}
    assert {'image', 'camera_info', 'cmd_vel', 'use_stamped', 'image_transport',
            'params_file', 'use_sim_time', 'one_host_dds'} <= homing


def test_the_dds_profile_is_set_unless_chosen():
    env = graph.dds_environment({})
    assert list(env) == ['FASTRTPS_DEFAULT_PROFILES_FILE']
    assert Path(env['FASTRTPS_DEFAULT_PROFILES_FILE']).name == 'fastdds_one_host.xml'
    assert graph.dds_environment({'FASTRTPS_DEFAULT_PROFILES_FILE': ''}) == {}
    assert graph.dds_environment({'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}) == {}
    assert graph.dds_environment({}, one_host=False) == {}


def test_spec_command_lines():
    spec = graph.NodeSpec('feature_matcher', 'twoview_servo_ros.nodes.matcher_node',
                          ('a.yaml',), {'best_effort_input': True},
                          (('camera/image_raw', '/cam'), ('cmd_vel', 'cmd_vel')))
    assert spec.command()[1:] == [
        '-m', 'twoview_servo_ros.nodes.matcher_node', '--ros-args', '--params-file', 'a.yaml',
        '-p', 'feature_matcher:best_effort_input:=true', '-r', 'camera/image_raw:=/cam']


def test_twoview_servo_sim_starts_the_sim_graph(tmp_path):
    import argparse

    from twoview_servo_ros.processes import launcher
    args = argparse.Namespace(start=[1.0, -3.0, 0.0], lockstep_timeout=5.0, scene='mixed',
                              seed=0, controller='switching')
    cmds = launcher.node_commands(args, str(default_params_path()))
    assert tuple(cmds) == graph.CLOSED_LOOP
    specs = graph.node_specs('sim', [default_params_path()], use_sim_time=True)
    for spec in specs:  # the same processes, each with its own node-qualified settings
        cmd = cmds[_module(spec)]
        assert cmd[:3] == [sys.executable, '-m', spec.module]
        sets = {cmd[i + 1].split(':=')[0] for i, a in enumerate(cmd) if a == '-p'}
        assert {f'{spec.name}:{k}' for k in spec.overrides} <= sets


# ------------------------------------------------------------------------------------------
# The launch files and setup.py


def test_the_launch_files_take_everything_from_the_graph():
    for g, path in LAUNCH_FILES.items():
        src = path.read_text()
        tree = ast.parse(src)
        compile(tree, str(path), 'exec')
        consts = {n.targets[0].id: n.value.value for n in tree.body
                  if isinstance(n, ast.Assign) and isinstance(n.value, ast.Constant)}
        assert consts['GRAPH'] == g == path.name.split('.')[0]
        calls = {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call)
                 and isinstance(n.func, ast.Name)}
        assert 'description' in calls, g  # twoview_servo_ros.processes.launching makes the actions
        # no node, executable or topic named in the file itself
        strings = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant)
                   and isinstance(n.value, str)}
        assert not strings & (set(graph.NODES) | set(graph.HELPERS)
                              | set(graph.TOPIC_USERS)), g
    tree = ast.parse((ROOT / 'twoview_servo_ros' / 'processes/launching.py').read_text())
    attrs = {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)
             and isinstance(n.value, ast.Name) and n.value.id == 'graph'}
    assert {'LAUNCH_ARGUMENTS', 'launch_specs', 'dds_environment'} <= attrs


def _fake_launch(monkeypatch):
    """Stand-ins for launch / launch_ros that record what a launch file makes."""
    def action(kind):
        class Action:
            def __init__(self, *args, **kwargs):
                self.kind, self.args, self.kwargs = kind, args, kwargs
        Action.__name__ = kind
        return Action

    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return context.launch_configurations[self.name]

    mods = {'launch': {'LaunchDescription': lambda actions: list(actions)},
            'launch.actions': {k: action(k) for k in ('DeclareLaunchArgument', 'OpaqueFunction',
                                                      'SetEnvironmentVariable')},
            'launch.substitutions': {'LaunchConfiguration': LaunchConfiguration},
            'launch_ros': {}, 'launch_ros.actions': {'Node': action('Node')}}
    for name, attrs in mods.items():
        m = types.ModuleType(name)
        m.__dict__.update(attrs)
        monkeypatch.setitem(sys.modules, name, m)


@pytest.mark.parametrize('g', ['homing', 'sim'])
def test_a_launch_file_makes_one_node_per_spec(g, monkeypatch, tmp_path):
    _fake_launch(monkeypatch)
    monkeypatch.setattr(tempfile, 'tempdir', str(tmp_path))  # the rig file of the launch
    spec = importlib.util.spec_from_file_location(f'{g}_launch', LAUNCH_FILES[g])
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    desc = mod.generate_launch_description()
    declared = [a for a in desc if a.kind == 'DeclareLaunchArgument']
    assert [a.args[0] for a in declared] == [a.name for a in graph.LAUNCH_ARGUMENTS[g]]
    given = {a.args[0]: a.kwargs['default_value'] for a in declared}
    given.update(camera_info='/cam/info', params_file='')
    context = types.SimpleNamespace(launch_configurations=given, environment={})
    opaque = [a for a in desc if a.kind == 'OpaqueFunction']
    assert len(opaque) == 1
    actions = opaque[0].kwargs['function'](context)
    env = [a for a in actions if a.kind == 'SetEnvironmentVariable']
    assert [a.args[0] for a in env] == ['FASTRTPS_DEFAULT_PROFILES_FILE']
    nodes = [a.kwargs for a in actions if a.kind == 'Node']
    specs = graph.launch_specs(g, given, workdir=tmp_path)
    assert [n['name'] for n in nodes] == [s.name for s in specs]
    for n, s in zip(nodes, specs):
        assert n['package'] == 'twoview_servo_ros' and n['executable'] == s.executable
        assert n['remappings'] == list(s.remaps)
        if _module(s) in ('estimator_node', 'controller_node'):
            assert ('camera/camera_info', '/cam/info') in n['remappings']
        files = n['parameters'][:len(s.params_files)]  # the rig's is a file per launch
        assert [Path(f).read_text() for f in files] == \
            [Path(f).read_text() for f in s.params_files]
        assert n['parameters'][len(s.params_files):] == ([s.overrides] if s.overrides else [])
        assert list(n['arguments']) == list(s.arguments)


def test_setup_installs_the_launch_files():
    tree = ast.parse((ROOT / 'setup.py').read_text())
    src = ast.unparse(tree)
    assert "('share/' + package_name + '/launch', glob('launch/*.launch.py'))" in src
    assert sorted(p.name for p in (ROOT / 'launch').glob('*.launch.py')) == \
        sorted(p.name for p in LAUNCH_FILES.values())
    assert 'sim_teach = twoview_servo_ros.processes.sim_teach:main' in graph.entry_points()


@pytest.mark.ros
def test_sim_teach_says_which_step_timed_out(child_env):
    """With no simulator to answer, the helper gives up after --timeout and exits 1."""
    r = subprocess.run([sys.executable, '-m', 'twoview_servo_ros.processes.sim_teach',
                        '--timeout', '1', '--ros-args', '-r', '__node:=sim_teach'],
                       env=child_env(SIM_TEACH_DOMAIN_ID), capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "service 'go_to_target' not available" in r.stderr
    assert 'Traceback' not in r.stderr
