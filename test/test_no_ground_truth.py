"""The honesty rule, read from the ROS graph: the controller subscribes to no ground truth.

The controller runs as its own process (with use_sim_time, as in the simulation loop) and a
probe reads its subscriptions with ``get_subscriber_names_and_types_by_node``.
"""
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
import rclpy  # noqa: E402 - an install requirement of the test extra, never skipped
from rclpy.context import Context  # noqa: E402

from twoview_servo_ros.processes import graph

pytestmark = pytest.mark.ros

DOMAIN_ID = 103
ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / 'config' / 'twoview_servo.yaml'
ALLOWED = {'/two_view/geometry', '/camera/camera_info', '/clock', '/parameter_events'}
FORBIDDEN_WORDS = ('odom', 'ground_truth', 'groundtruth', 'pose', 'tf', 'model_states',
                   'link_states')


def test_controller_subscribes_to_no_ground_truth():
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(ROOT), env.get('PYTHONPATH')]))
    proc = subprocess.Popen(graph.command('controller_node', [PARAMS], {'use_sim_time': 'true'}),
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID)
    probe = rclpy.create_node('gt_probe', context=ctx)
    try:
        topics: list = []
        end = time.monotonic() + 30.0
        while time.monotonic() < end:
            try:
                topics = probe.get_subscriber_names_and_types_by_node(
                    'switching_controller', '/')
            except Exception:  # NodeNameNonExistentError until discovery completes
                topics = []
            names = {t for t, _ in topics}
            if {'/two_view/geometry', '/camera/camera_info', '/clock'} <= names:
                break
            time.sleep(0.2)
        names = {t for t, _ in topics}
        assert '/two_view/geometry' in names, f'controller not found; subscriptions {names}'
        assert names <= ALLOWED, f'unexpected subscriptions {names - ALLOWED}'
        for t in names:
            parts = t.strip('/').split('/')
            assert not any(w in p for p in parts for w in FORBIDDEN_WORDS), t
    finally:
        probe.destroy_node()
        rclpy.try_shutdown(context=ctx)
        proc.send_signal(signal.SIGINT)
        try:
            assert proc.wait(timeout=15) == 0
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
