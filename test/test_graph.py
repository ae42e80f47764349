"""The process graph (twoview_servo_ros/processes/graph.py): one table of the node processes."""
import importlib
import importlib.util
import re
import runpy
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from twoview_servo_ros.processes import graph
from twoview_servo_ros.core import params

ROOT = Path(__file__).resolve().parents[1]


def _node_name_in_source(module: str) -> str:
    """The name a node module gives rclpy (``super().__init__('<name>', ...)``)."""
    src = (ROOT / 'twoview_servo_ros' / 'nodes' / f'{module}.py').read_text()
    found = re.findall(r"super\(\).__init__\('([a-z0-9_]+)'", src)
    assert len(found) == 1, module
    return found[0]


def test_every_node_module_exists_and_names_its_node_as_the_table_does():
    for name, module in graph.NODES.items():
        assert importlib.util.find_spec(f'twoview_servo_ros.nodes.{module}'), module
        assert _node_name_in_source(module) == name


def test_the_table_and_the_parameter_schema_know_the_same_nodes():
    assert set(graph.NODES) == set(params.NODES)


# ----------------------------------------------------------------------------------------------
# Entry points: a module moved or renamed must leave every way in working

#: the files that name the package's modules and executables to users and tools (the
#: README and the pages under docs/)
NAMING_FILES = ('twoview_servo_ros/processes/graph.py', 'Makefile', 'setup.py',
                'launch/homing.launch.py', 'launch/sim.launch.py', 'README.md',
                *sorted(str(p.relative_to(ROOT)) for p in (ROOT / 'docs').glob('*.md')))
#: ``python -m X``, ``$(PY) -m X``, ``[sys.executable, '-m', 'X']`` (also across a line break)
PYTHON_M = re.compile(r"(?:python3?|\$\(PY\)|sys\.executable)\W{0,6}-m\W{1,6}"
                      r"(twoview_servo_ros(?:\.\w+)*)")
DOTTED = re.compile(r'\btwoview_servo_ros(?:\.[A-Za-z_]\w*)+')
SOURCE_PATH = re.compile(r'(?<![\w/])twoview_servo_ros/[\w/]+\.py\b')
ROS2_RUN = re.compile(r'ros2 run twoview_servo_ros (\w+)')
ROS2_LAUNCH = re.compile(r'ros2 launch twoview_servo_ros ([\w.]+)')
MAKE_BIN = re.compile(r'\$\(VENV\)/bin/([\w-]+)')


def console_scripts(monkeypatch) -> dict[str, str]:
    """setup.py's console_scripts (name -> 'module:function'), from running it with
    ``setuptools.setup`` captured."""
    import setuptools
    seen: dict = {}
    monkeypatch.setattr(setuptools, 'setup', lambda **kw: seen.update(kw))
    monkeypatch.chdir(ROOT)
    runpy.run_path(str(ROOT / 'setup.py'), run_name='setup')
    scripts = [s.split('=', 1) for s in seen['entry_points']['console_scripts']]
    names = [n.strip() for n, _ in scripts]
    assert len(names) == len(set(names)), names
    return {n.strip(): t.strip() for n, t in scripts}


def resolves(dotted: str) -> bool:
    """``dotted`` is a module, or an attribute of the longest module it starts with."""
    parts = dotted.split('.')
    for k in range(len(parts), 0, -1):
        name = '.'.join(parts[:k])
        try:
            if importlib.util.find_spec(name) is None:
                continue
        except ModuleNotFoundError:
            continue
        obj = importlib.import_module(name)
        for attr in parts[k:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


def test_every_console_script_is_a_function_of_an_importable_module(monkeypatch):
    scripts = console_scripts(monkeypatch)
    # each node and helper of the graph, named as in `ros2 run`, and the command
    assert set(scripts) == set(graph.NODES) | set(graph.HELPERS) | {'twoview-servo'}
    for name, target in scripts.items():
        module, _, func = target.partition(':')
        assert callable(getattr(importlib.import_module(module), func, None)), (name, target)
    for name, module in graph.NODES.items():  # the executable runs the node's module
        assert scripts[name] == f'twoview_servo_ros.nodes.{module}:main'


def test_the_processes_the_graph_starts_are_modules_with_a_main():
    commands = [graph.command(m) for m in graph.NODES.values()]
    commands += [spec.command() for g in graph.GRAPHS for spec in graph.node_specs(g)]
    for cmd in commands:
        assert cmd[1] == '-m', cmd
        assert callable(getattr(importlib.import_module(cmd[2]), 'main', None)), cmd
    for module in graph.HELPERS.values():
        assert callable(getattr(importlib.import_module(module), 'main', None)), module


@pytest.mark.parametrize('path', NAMING_FILES)
def test_every_module_a_file_names_exists(path, monkeypatch):
    """``python -m`` modules, dotted names (a module or its attribute), source paths, and the
    executables and launch files of ``ros2 run`` / ``ros2 launch`` and the Makefile."""
    text = (ROOT / path).read_text()
    named = set(PYTHON_M.findall(text)) | set(DOTTED.findall(text))
    assert [n for n in sorted(named) if not resolves(n)] == [], path
    for m in PYTHON_M.findall(text):
        assert importlib.util.find_spec(m) is not None, (path, m)
    assert [p for p in SOURCE_PATH.findall(text) if not (ROOT / p).is_file()] == [], path
    scripts = console_scripts(monkeypatch)
    runs = set(ROS2_RUN.findall(text)) | (set(MAKE_BIN.findall(text)) - {'python', 'pip'})
    assert runs <= set(scripts), (path, runs - set(scripts))
    assert all((ROOT / 'launch' / f).is_file() for f in ROS2_LAUNCH.findall(text)), path


def test_the_naming_files_name_the_ways_in():
    """The patterns above find what they check (a pattern that matches nothing checks
    nothing): the pages' python -m modules, ros2 run and launch, the Makefile's tools."""
    found = {p: set(PYTHON_M.findall((ROOT / p).read_text())) for p in NAMING_FILES}
    assert {'twoview_servo_ros.devtools.mutate', 'twoview_servo_ros.devtools.docs'} <= \
        found['Makefile']
    pages = [p for p in NAMING_FILES if p.endswith('.md')]
    assert 'README.md' in pages and len(pages) > 1
    assert any(found[p] for p in pages)  # (python -m, also across a line break)
    text = ' '.join((ROOT / p).read_text() for p in pages)
    assert ROS2_RUN.findall(text) and ROS2_LAUNCH.findall(text)
    assert 'twoview-servo' in MAKE_BIN.findall((ROOT / 'Makefile').read_text())
    assert 'twoview_servo_ros.processes.graph.launch_specs' in DOTTED.findall(
        (ROOT / 'launch' / 'sim.launch.py').read_text())


def test_command_qualifies_overrides_with_the_node_name():
    cmd = graph.command('controller_node', ['a.yaml', Path('b.yaml')],
                        {'autostart': 'true'}, log_level='warn')
    assert cmd[:3] == [sys.executable, '-m', 'twoview_servo_ros.nodes.controller_node']
    assert cmd[3:] == ['--ros-args', '--log-level', 'warn', '--params-file', 'a.yaml',
                       '--params-file', 'b.yaml', '-p', 'switching_controller:autostart:=true']


def test_child_env_puts_this_tree_first_and_keeps_traffic_local(monkeypatch):
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')
    env = graph.child_env(42, one_host=False)
    assert env['ROS_DOMAIN_ID'] == '42' and env['PYTHONUNBUFFERED'] == '1'
    assert env['PYTHONPATH'].split(':')[0] == str(ROOT)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'  # the caller's choice stands
    assert graph.child_env(42, one_host=False, localhost=True)[
        'ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'


def test_stop_interrupts_then_kills():
    code = ('import signal, time\n'
            'signal.signal(signal.SIGINT, signal.SIG_IGN)\n'  # deaf to SIGINT: needs the kill
            'print("ready", flush=True)\ntime.sleep(60)\n')
    # Python's own SIGINT handler (absent when the tests run with SIGINT ignored)
    polite_code = ('import signal, time\n'
                   'signal.signal(signal.SIGINT, signal.default_int_handler)\n'
                   'print("ready", flush=True)\ntime.sleep(60)\n')
    polite = subprocess.Popen([sys.executable, '-c', polite_code], stdout=subprocess.PIPE,
                              text=True)
    deaf = subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE, text=True)
    polite.stdout.readline()
    deaf.stdout.readline()
    codes = graph.stop({'polite': polite, 'deaf': deaf}, grace_s=1.0)
    # the polite one ended on the SIGINT, the deaf one was killed (no wall-time bound: a
    # stop that waited for the 60 s sleeps would end them with 0)
    assert codes == {'polite': -signal.SIGINT, 'deaf': -signal.SIGKILL}
    polite.stdout.close()
    deaf.stdout.close()
