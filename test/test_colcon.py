"""`colcon build` (colcon-core + colcon-ros from PyPI) installs the package the ROS way:
every executable in lib/twoview_servo_ros (where `ros2 run` looks), the package in the ament
index, the params file in share/; an installed executable starts with the installed params
file and answers (it appears in the ROS graph), then exits cleanly on SIGINT."""
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.context import Context

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]
EXECUTABLES = ('p3dx_sim', 'feature_matcher', 'model_estimator', 'switching_controller',
               'bag_record', 'bag_play', 'sim_teach')
DOMAIN_ID = 131
SKIP = shutil.ignore_patterns('.git', '.venv', 'build', 'install', 'log', 'out', '__pycache__',
                              '*.egg-info', '.pytest_cache', '.hypothesis')


def test_colcon_build_installs_executables_and_ament_index(tmp_path):
    ws = tmp_path / 'ws'
    shutil.copytree(ROOT, ws / 'src' / 'twoview_servo_ros', ignore=SKIP)
    colcon = Path(sys.executable).with_name('colcon')
    r = subprocess.run([str(colcon), 'build'], cwd=ws, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    inst = ws / 'install' / 'twoview_servo_ros'
    for name in EXECUTABLES:
        exe = inst / 'lib' / 'twoview_servo_ros' / name
        assert exe.is_file() and os.access(exe, os.X_OK), name
    assert (inst / 'share' / 'ament_index' / 'resource_index' / 'packages'
            / 'twoview_servo_ros').is_file()
    params = inst / 'share' / 'twoview_servo_ros' / 'config' / 'twoview_servo.yaml'
    assert params.is_file()
    assert (params.parent / 'fastdds_one_host.xml').is_file()  # share/ holds the DDS profile
    launch = inst / 'share' / 'twoview_servo_ros' / 'launch'  # where `ros2 launch` looks
    assert sorted(p.name for p in launch.iterdir()) == ['homing.launch.py', 'sim.launch.py']
    # run an installed executable as `ros2 run` would after sourcing the workspace
    site = next((inst / 'lib').glob('python3*/site-packages'))
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               AMENT_PREFIX_PATH=os.pathsep.join(filter(None, [
                   str(inst), os.environ.get('AMENT_PREFIX_PATH')])))
    env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(site), env.get('PYTHONPATH')]))
    proc = subprocess.Popen([str(inst / 'lib' / 'twoview_servo_ros' / 'model_estimator'),
                             '--ros-args', '--params-file', str(params)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=tmp_path)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID)
    node = rclpy.create_node('colcon_probe', context=ctx)
    try:
        end = time.monotonic() + 30.0
        seen = False
        while time.monotonic() < end and not seen:
            seen = 'model_estimator' in node.get_node_names()
            time.sleep(0.2)
        assert seen, 'the installed model_estimator never joined the graph'
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
    assert proc.returncode == 0, out
    assert 'Traceback' not in out
