"""Each node module runs as its own process with the package params file, shows up in the
ROS graph (and answers its service), and exits 0 on SIGINT; a driving controller's last
cmd_vel on SIGINT is a zero."""
import math
import signal
import subprocess
import time
from pathlib import Path

import pytest

import rclpy  # noqa: E402 - an install requirement of the test extra, never skipped
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from twoview_servo_ros.processes import graph
from twoview_servo_ros.wire.layouts import parse_trigger_message
from twoview_servo_ros.experiments.evaluator import trigger_reply

pytestmark = pytest.mark.ros

DOMAIN_ID = 102
SIGINT_DOMAIN_ID = 161  # the driving-controller SIGINT test, its own graph
ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / 'config' / 'twoview_servo.yaml'
# module -> (node name, a service it offers or None); the names are the process graph's
SERVICES = {'sim_node': 'reset_to_start', 'matcher_node': 'capture_target',
            'estimator_node': None, 'controller_node': 'start'}
NODES = {mod: (graph.NODE_OF_MODULE[mod], svc) for mod, svc in SERVICES.items()}
# the times each service's JSON answer carries (layouts.trigger_message)
REPLY_TIMES = {'reset_to_start': ('sim_time_s',), 'capture_target': ('image_stamp_s',)}


def child_env(domain_id: int = DOMAIN_ID) -> dict:
    return graph.child_env(domain_id, one_host=False, localhost=True)


@pytest.fixture(scope='module')
def procs():
    ps = {}
    for mod in NODES:
        ps[mod] = subprocess.Popen(
            graph.command(mod, [PARAMS]),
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


@pytest.mark.sim
@pytest.mark.parametrize('module', list(NODES))
def test_node_in_graph(procs, probe, module):
    name, service = NODES[module]
    ok = wait_for_node(probe, name, 30.0)
    if not ok and procs[module].poll() is not None:
        pytest.fail(f'{module} exited: {procs[module].stdout.read()}')
    assert ok, f'{name} not in the graph'
    if service is None:
        return
    # the sim builds its world (textures, meshes) after its node appears: seconds unloaded,
    # 17 s measured on a machine at load 10, so the first wait is generous
    res = call(probe, service, 60.0)
    # the matcher can take a target only once a frame of the (real-time) sim has come: ask
    # again until one has; it must then succeed (the sim publishes at 10 Hz)
    end = time.monotonic() + 30.0
    while module == 'matcher_node' and not res.success and time.monotonic() < end:
        assert 'no image' in parse_trigger_message(res.message)['text'], res.message
        time.sleep(0.5)
        res = call(probe, service, 20.0)
    assert res.success, res.message
    _, reply = trigger_reply(service, res)  # the JSON message sim_run reads
    for key in REPLY_TIMES.get(service, ()):
        assert isinstance(reply[key], float) and math.isfinite(reply[key]), reply


@pytest.mark.sim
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


def driving_geometry(stamp: float, alpha_x: float):
    """A valid F and H of a robot at (1, -3, 10 deg) from the target: the servo drives."""
    import numpy as np
    from twoview_servo_ros.core import models
    from twoview_servo_ros.core.frames import Pose2D
    from twoview_servo_ros.core.geometry_types import TwoViewGeometry
    pose = Pose2D(1.0, -3.0, math.radians(10.0))
    e_cx, e_tx = models.epipoles(pose, alpha_x)
    return TwoViewGeometry(
        stamp=stamp, n_matches=200, F=models.fundamental(pose, alpha_x),
        H=models.homography(pose, np.array([0.0, 0.0, -1.0]), 8.0, alpha_x), e_cx=e_cx,
        e_tx=e_tx, f_inliers=180, h_inliers=120, f_residual_px=0.3, h_residual_px=0.5,
        parallax_px=4.0, epipole_jump_px=0.0, f_valid=True, h_valid=True)


def test_sigint_while_driving_ends_with_zero_velocity():
    """switching_controller as a process, started by its service and fed geometry that makes
    it drive; SIGINT while geometry still flows: exit code 0 and the LAST cmd_vel is zero."""
    from geometry_msgs.msg import Twist
    from std_msgs.msg import Float64MultiArray
    from twoview_servo_ros.core.params import load_params_file
    from twoview_servo_ros.nodes import conversions as conv
    alpha_x = float(load_params_file(str(PARAMS), 'switching_controller')['camera.alpha_x'])
    proc = subprocess.Popen(
        graph.command('controller_node', [PARAMS]),
        env=child_env(SIGINT_DOMAIN_ID), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=SIGINT_DOMAIN_ID)
    node = rclpy.create_node('sigint_probe', context=ctx)
    cmds = []
    node.create_subscription(Twist, 'cmd_vel', lambda m: cmds.append(conv.twist_from_msg(m)),
                             1000)
    pub = node.create_publisher(Float64MultiArray, 'two_view/geometry', 10)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    k = [0]

    def feed(seconds: float) -> None:
        """Geometry at 20 Hz for ``seconds``, stamps 50 ms apart."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            pub.publish(conv.geometry_to_msg(driving_geometry(100.0 + 0.05 * k[0], alpha_x)))
            k[0] += 1
            t_next = time.monotonic() + 0.05
            while time.monotonic() < t_next:
                ex.spin_once(timeout_sec=0.01)

    try:
        assert wait_for_node(node, 'switching_controller', 30.0), 'controller not in the graph'
        ex.remove_node(node)  # call() spins the probe on its own executor
        try:
            assert call(node, 'start', 20.0).success
        finally:
            ex.add_node(node)
        end = time.monotonic() + 20.0
        while not any(v != 0.0 for v, _ in cmds) and time.monotonic() < end:
            feed(0.2)
        assert any(v != 0.0 for v, _ in cmds), f'never drove: {cmds[-5:]}'
        feed(0.5)
        assert cmds[-1] != (0.0, 0.0), cmds[-5:]
        n_before = len(cmds)
        proc.send_signal(signal.SIGINT)
        end = time.monotonic() + 15.0
        while proc.poll() is None and time.monotonic() < end:
            feed(0.1)  # geometry keeps coming while it shuts down
        assert proc.poll() is not None, 'the controller ignored SIGINT'
        t_drain = time.monotonic() + 1.0
        while time.monotonic() < t_drain:
            ex.spin_once(timeout_sec=0.05)
        out = proc.stdout.read()
        assert proc.returncode == 0, f'exit code {proc.returncode}: {out[-2000:]}'
        assert 'Traceback' not in out, out[-2000:]
        assert len(cmds) > n_before, f'no cmd_vel after SIGINT: {out[-2000:]}'
        assert cmds[-1] == (0.0, 0.0), f'last cmd_vel {cmds[-1]} (of {cmds[-5:]})'
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


ACK_DOMAIN_ID = 164  # the unacknowledged-final-zero test, its own graph
# A cmd_vel subscriber as its own process: prints 'matched' once it sees the controller.
_FROZEN_SUBSCRIBER = '''
import time, rclpy
from geometry_msgs.msg import Twist
rclpy.init()
node = rclpy.create_node('frozen_cmd_vel_reader')
node.create_subscription(Twist, 'cmd_vel', lambda m: None, 10)
end = time.monotonic() + 30.0
while node.count_publishers('cmd_vel') == 0 and time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
print('matched' if node.count_publishers('cmd_vel') else 'unmatched', flush=True)
while True:
    rclpy.spin_once(node, timeout_sec=0.05)
'''


def test_final_zero_waits_for_the_subscribers_ack():
    """A reliable writer resends a lost sample only while it exists, so the controller must
    not tear cmd_vel down before its final zero is acknowledged (CI once saw that zero lost).
    A subscriber process frozen with SIGSTOP cannot ack: the controller waits, says so, and
    still exits 0 on SIGINT."""
    import sys
    from twoview_servo_ros.nodes.controller_node import FINAL_ZERO_ACK_S
    env = child_env(ACK_DOMAIN_ID)
    ctrl = subprocess.Popen(graph.command('controller_node', [PARAMS]), env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    reader = subprocess.Popen([sys.executable, '-c', _FROZEN_SUBSCRIBER], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert reader.stdout.readline().strip() == 'matched', 'the reader never saw cmd_vel'
        time.sleep(1.0)  # both ends of the match: the controller's writer knows the reader
        reader.send_signal(signal.SIGSTOP)
        ctrl.send_signal(signal.SIGINT)
        out, _ = ctrl.communicate(timeout=30.0)
        assert ctrl.returncode == 0, f'exit code {ctrl.returncode}: {out[-2000:]}'
        assert 'Traceback' not in out, out[-2000:]
        # the node waited for the ack and says so (how long it waited is rclpy's, in wall time)
        assert f'not acknowledged by every cmd_vel subscriber within {FINAL_ZERO_ACK_S:g} s' \
            in out, out[-2000:]
    finally:
        reader.send_signal(signal.SIGCONT)
        for p in (ctrl, reader):
            if p.poll() is None:
                p.kill()
                p.wait()
