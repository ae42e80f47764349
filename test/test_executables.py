"""Each node module runs as its own process with the package params file, shows up in the
ROS graph (and answers its service), and exits 0 on SIGINT."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import rclpy  # noqa: E402 - an install requirement of the test extra, never skipped
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

DOMAIN_ID = 102
ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / 'config' / 'twoview_servo.yaml'
# module -> (node name, a service it offers or None)
NODES = {
    'sim_node': ('p3dx_sim', 'reset_to_start'),
    'matcher_node': ('feature_matcher', 'capture_target'),
    'estimator_node': ('model_estimator', None),
    'controller_node': ('switching_controller', 'start'),
}


def child_env() -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1')
    env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(ROOT), env.get('PYTHONPATH')]))
    return env


@pytest.fixture(scope='module')
def procs():
    ps = {}
    for mod in NODES:
        ps[mod] = subprocess.Popen(
            [sys.executable, '-m', f'twoview_servo_ros.nodes.{mod}', '--ros-args',
             '--params-file', str(PARAMS)],
            env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    yield ps
    for p in ps.values():
        if p.poll() is None:
            p.kill()
            p.wait()


@pytest.fixture(scope='module')
def probe():
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID)
    node = rclpy.create_node('exec_probe', context=ctx)
    yield node
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def wait_for_node(probe, name: str, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if name in [n for n, _ in probe.get_node_names_and_namespaces()]:
            return True
        time.sleep(0.2)
    return False


def call(probe, service: str, timeout_s: float) -> Trigger.Response:
    cli = probe.create_client(Trigger, service)
    try:
        assert cli.wait_for_service(timeout_sec=timeout_s), f'{service} not offered'
        fut = cli.call_async(Trigger.Request())
        ex = SingleThreadedExecutor(context=probe.context)
        ex.add_node(probe)
        try:
            ex.spin_until_future_complete(fut, timeout_sec=timeout_s)
        finally:
            ex.remove_node(probe)
            ex.shutdown()
        assert fut.done(), f'{service} did not answer'
        return fut.result()
    finally:
        probe.destroy_client(cli)


@pytest.mark.parametrize('module', list(NODES))
def test_node_in_graph(procs, probe, module):
    name, service = NODES[module]
    ok = wait_for_node(probe, name, 30.0)
    if not ok and procs[module].poll() is not None:
        pytest.fail(f'{module} exited: {procs[module].stdout.read()}')
    assert ok, f'{name} not in the graph'
    if service is not None:
        res = call(probe, service, 20.0)
        if module == 'matcher_node':  # whether a frame of the (real-time) sim came yet
            assert res.success or 'no image' in res.message, res.message
        else:
            assert res.success, res.message


def test_sigint_exits_zero(procs):
    for p in procs.values():
        assert p.poll() is None, p.stdout.read()
        p.send_signal(signal.SIGINT)
    for mod, p in procs.items():
        try:
            rc = p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            pytest.fail(f'{mod} ignored SIGINT')
        out = p.stdout.read()
        assert rc == 0, f'{mod} exited {rc}: {out[-2000:]}'
        assert 'Traceback' not in out, out[-2000:]
