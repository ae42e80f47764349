"""The markers and their guard (test/conftest.py): a test that starts DDS must be marked
``ros``, one that starts the simulator ``sim``, or it fails; ``fast`` is derived, never
written; a marker name that is not registered fails collection.

Each case runs pytest in a subprocess on a file written here, with this suite's conftest:
the unmarked tests fail before anything starts (the guard fails the test at the call), so
only the test of marked tests starts DDS and pybullet, and it is marked so.
"""
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

import conftest
from twoview_servo_ros.processes import graph

HERE = Path(__file__).resolve().parent
GUARD_DOMAIN_ID = 229  # the marked inner test's private Context

UNMARKED = '''
import subprocess
import sys

import pytest
from twoview_servo_ros.processes import graph


def test_nothing_started():
    assert True


def test_private_context():
    import rclpy
    from rclpy.context import Context
    rclpy.init(context=Context(), domain_id={domain})


def test_default_context():
    import rclpy
    rclpy.init(domain_id={domain})


def test_pybullet_connect():
    import pybullet
    pybullet.connect(pybullet.DIRECT)


def test_a_node_process():
    subprocess.Popen(graph.command('controller_node'))


def test_the_simulator_node():
    subprocess.Popen(graph.command('sim_node'))


def test_a_python_c_program_with_rclpy():
    subprocess.run([sys.executable, '-c', 'import rclpy; rclpy.init()'])


def test_the_failure_swallowed_by_the_code_under_test():
    import pybullet
    try:
        pybullet.connect(pybullet.DIRECT)
    except BaseException:
        pass


@pytest.fixture(scope='module')
def world():
    import pybullet
    return pybullet.connect(pybullet.DIRECT)


def test_through_a_module_fixture(world):
    pass


@pytest.mark.sim
def test_marked_sim_but_starts_dds():
    import rclpy
    from rclpy.context import Context
    rclpy.init(context=Context(), domain_id={domain})
'''

MARKED = '''
import pytest


@pytest.mark.ros
def test_dds():
    import rclpy
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(context=ctx, domain_id={domain})
    rclpy.shutdown(context=ctx)


@pytest.mark.sim
def test_pybullet():
    import pybullet
    cid = pybullet.connect(pybullet.DIRECT)
    assert cid >= 0
    pybullet.disconnect(cid)
'''


Outcomes = dict[str, str]


def run_pytest(tmp_path: Path, source: str, *args: str
               ) -> tuple[subprocess.CompletedProcess, Outcomes]:
    """pytest on ``source`` (one test file) with this suite's conftest: the process and
    each test's outcome (passed, failed, error) with its message."""
    shutil.copy(HERE / 'conftest.py', tmp_path / 'conftest.py')
    (tmp_path / 'test_inner.py').write_text(source.replace('{domain}', str(GUARD_DOMAIN_ID)))
    xml = tmp_path / 'report.xml'
    # no plugins but this conftest: the installed ones cost seconds of start-up each run
    env = dict(os.environ, PYTEST_DISABLE_PLUGIN_AUTOLOAD='1')
    proc = subprocess.run([sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider',
                           f'--junitxml={xml}', *args, 'test_inner.py'], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=300)
    outcomes = {}
    if xml.exists():
        for case in ET.parse(xml).getroot().iter('testcase'):
            bad = case.find('failure')
            bad = case.find('error') if bad is None else bad
            outcomes[case.get('name')] = ('passed' if bad is None else
                                          f"{bad.tag}: {bad.get('message')}")
    return proc, outcomes


def test_an_unmarked_test_that_starts_dds_or_the_simulator_fails(tmp_path):
    proc, outcomes = run_pytest(tmp_path, UNMARKED)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 1, out
    assert outcomes.pop('test_nothing_started') == 'passed', out
    ros = {'test_private_context', 'test_default_context', 'test_a_node_process',
           'test_a_python_c_program_with_rclpy', 'test_marked_sim_but_starts_dds'}
    sim = {'test_pybullet_connect', 'test_the_simulator_node',
           'test_the_failure_swallowed_by_the_code_under_test', 'test_through_a_module_fixture'}
    assert set(outcomes) == ros | sim, outcomes
    for name, outcome in outcomes.items():
        marker = 'ros' if name in ros else 'sim'
        assert outcome.startswith(('failure', 'error')), (name, outcome)
        assert f'is not marked {marker}' in outcome + out, (name, outcome)


@pytest.mark.ros
@pytest.mark.sim
def test_a_marked_test_may_start_them(tmp_path):
    proc, outcomes = run_pytest(tmp_path, MARKED)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert outcomes == {'test_dds': 'passed', 'test_pybullet': 'passed'}


def test_a_misspelt_or_contradictory_marker_fails_collection(tmp_path):
    source = ('import pytest\n\n\n@pytest.mark.slwo\ndef test_x():\n    pass\n\n\n'
              '@pytest.mark.fast\n@pytest.mark.slow\ndef test_y():\n    pass\n')
    proc, _ = run_pytest(tmp_path, source, '--collect-only')
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0, out
    assert 'test_x: unknown marker slwo' in out and 'test_y: marked fast and slow' in out, out


def test_fast_is_what_is_marked_none_of_the_others(tmp_path):
    source = ('import pytest\n\n\ndef test_a():\n    pass\n\n\n@pytest.mark.slow\n'
              'def test_b():\n    pass\n\n\n@pytest.mark.ros\ndef test_c():\n    pass\n'
              '\n\n@pytest.mark.fast\ndef test_d():\n    pass\n')  # as if it were not written
    proc, outcomes = run_pytest(tmp_path, source, '-m', 'fast')
    assert proc.returncode == 0, proc.stdout
    assert outcomes == {'test_a': 'passed', 'test_d': 'passed'}, proc.stdout


PY = sys.executable


@pytest.mark.parametrize('argv,needs', [
    (graph.command('controller_node'), {'ros'}),
    (graph.command('sim_node'), {'ros', 'sim'}),
    ([PY, '-m', 'twoview_servo_ros.processes.sim_teach', '--timeout', '1'], {'ros'}),
    (['/opt/ws/install/lib/twoview_servo_ros/model_estimator', '--ros-args'], {'ros'}),
    (['ros2', 'launch', 'twoview_servo_ros', 'sim.launch.py'], {'ros'}),
    ([PY, '-m', 'twoview_servo_ros.experiments.sim_run', '--duration', '1'], {'ros', 'sim'}),
    ([PY, '-m', 'twoview_servo_ros.cli', 'sim', '--json', 'x.json'], {'ros', 'sim'}),
    (['twoview-servo', 'sim'], {'ros', 'sim'}),
    ([PY, '-m', 'twoview_servo_ros.cli', 'sim', '--help'], set()),
    ([PY, '-m', 'twoview_servo_ros.cli', 'sweep', '--n', '4'], set()),
    ([PY, '-m', 'twoview_servo_ros.cli', 'sweep', '--world', 'sim'], {'sim'}),
    (['twoview-servo', 'sweep', '--world=sim', '--n', '2'], {'sim'}),
    ([PY, '-m', 'twoview_servo_ros.entry', 'bench', '--quick'], {'ros', 'sim'}),
    (['twoview-servo', 'bench', '--no-ros'], {'sim'}),
    (['twoview-servo', 'bench', '--no-ros', '--load'], {'ros', 'sim'}),
    (['twoview-servo', 'bench', '--help'], set()),
    ([PY, '-c', 'import rclpy; rclpy.init()'], {'ros'}),
    ([PY, '-c', 'import pybullet'], {'sim'}),
    ([PY, '-c', 'import time; time.sleep(1)'], set()),
    ('make -s demo', set()),
    ([], set()),
])
def test_which_child_processes_need_a_marker(argv, needs):
    assert set(conftest.child_needs(argv)) == needs
