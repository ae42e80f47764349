"""The process graph (twoview_servo_ros/processes/graph.py): one table of the node processes."""
import ast
import importlib.util
import re
import subprocess
import sys
import time
from pathlib import Path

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


def test_setup_py_takes_its_executables_from_the_graph():
    tree = ast.parse((ROOT / 'setup.py').read_text())
    names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    assert 'NODE_SCRIPTS' in names
    assert all(s.split(' = ')[1] == f'twoview_servo_ros.nodes.{m}:main'
               for s, m in zip(graph.entry_points(), graph.NODES.values()))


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
    polite = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'])
    deaf = subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE, text=True)
    deaf.stdout.readline()
    t0 = time.monotonic()
    codes = graph.stop({'polite': polite, 'deaf': deaf}, grace_s=1.0)
    assert codes['polite'] != 0 and codes['deaf'] == -9
    assert time.monotonic() - t0 < 10
    deaf.stdout.close()
