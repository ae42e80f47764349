"""A velocity limit set in a params file reaches the servo of every tool that runs one.

Each tool builds its servo as a ``core.pipeline.Pipeline``; these tests record the limits
each pipeline is built with, from the command line (synth, the synthetic sweep, replay), the
rendered sweep's run, bench's compared pipelines and the controller node. That the servo
then keeps its command within them is ``test_core_control``'s
``test_switching_commands_respect_the_limits``; the simulator's closed loop is checked
end to end in ``test_sim_loop``.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from twoview_servo_ros import cli
from twoview_servo_ros.wire.bag import BagWriter
from twoview_servo_ros.wire.bag import messages as M
from twoview_servo_ros.core import pipeline as P
from twoview_servo_ros.core.camera import PinholeCamera
from twoview_servo_ros.core.frames import Pose2D
from twoview_servo_ros.core.p3dx import VelocityLimits
from twoview_servo_ros.core.params import node_configs

LIMITS = VelocityLimits(v_max=0.11, w_max=0.17, a_max=0.21, alpha_max=0.33)


@pytest.fixture
def params(tmp_path):
    path = tmp_path / 'robot.yaml'
    path.write_text('/switching_controller:\n  ros__parameters:\n    limits:\n'
                    + ''.join(f'      {k}: {getattr(LIMITS, k)}\n'
                              for k in ('v_max', 'w_max', 'a_max', 'alpha_max')))
    return path


@pytest.fixture
def built(monkeypatch):
    """The limits of every Pipeline built while the test runs."""
    seen: list[VelocityLimits] = []
    init = P.Pipeline.__init__

    def recording(self, configs, camera, limits=VelocityLimits(), *a, **kw):
        seen.append(limits)
        init(self, configs, camera, limits, *a, **kw)
    monkeypatch.setattr(P.Pipeline, '__init__', recording)
    return seen


def test_the_file_sets_the_limits_and_they_differ_from_the_defaults(params):
    assert node_configs(params)[1] == LIMITS != node_configs(None)[1]


@pytest.mark.slow
def test_synth_and_the_synthetic_sweep(params, built, tmp_path):
    assert cli.main(['synth', '--params', str(params), '--duration', '1', '-q']) in (0, 3)
    assert cli.main(['sweep', '--params', str(params), '--n', '1', '--workers', '1', '-q',
                     '--json', str(tmp_path / 's.json')]) in (0, 3)
    assert len(built) == 2 and set(built) == {LIMITS}


@pytest.mark.sim
def test_the_rendered_sweep_run(params, built):
    from twoview_servo_ros.experiments.sweep import RenderedRun, run_rendered
    run_rendered(RenderedRun(Pose2D(0.0, -3.0, 0.0), params=str(params), duration_s=0.2))
    assert built == [LIMITS]


def test_replay(params, built, tmp_path, capsys):
    camera = PinholeCamera.from_fov(60.0, 160, 120)
    rng = np.random.default_rng(0)
    texture = rng.integers(0, 255, (120, 160, 3), np.uint8)
    bag = tmp_path / 'bag'
    with BagWriter(bag) as w:
        w.add_topic('/camera/image_raw', M.IMAGE)
        w.add_topic('/camera/camera_info', M.CAMERA_INFO)
        for k in range(3):
            ns = 1_000_000_000 + k * 100_000_000
            w.write('/camera/camera_info', ns, M.camera_to_camera_info(camera, M.header(ns, 'c')))
            w.write('/camera/image_raw', ns,
                    M.array_to_image_msg(np.roll(texture, k, axis=1), 'rgb8', M.header(ns, 'c')))
    rc = cli.main(['replay', str(bag), '--params', str(params), '--target-from-bag', '0',
                   '--out', str(tmp_path / 'out')])
    assert rc in (0, 3), capsys.readouterr().err
    assert built == [LIMITS]


def test_bench_compares_its_pipelines_under_the_files_limits(params):
    from twoview_servo_ros.experiments.bench.common import Codec
    from twoview_servo_ros.experiments.bench.fronts import ours_front, strong_front, tutorial_front
    configs, limits = node_configs(params)
    camera = PinholeCamera.from_fov(60.0, 160, 120)
    target = np.random.default_rng(1).integers(0, 255, (120, 160, 3), np.uint8)
    for make in (ours_front, tutorial_front, strong_front):
        assert make(configs, camera, limits, Codec(), target).build().servo.limits == LIMITS


@pytest.mark.ros
def test_the_controller_node_reads_them(params, ros_context):
    from twoview_servo_ros.nodes.controller_node import ControllerNode
    ctx = ros_context(LIMITS_DOMAIN_ID, args=['--ros-args', '--params-file', str(params)])
    node = ControllerNode(context=ctx)
    try:
        assert node.loop.limits == LIMITS
        assert math.isclose(node.loop.ctrl.limits.v_max, LIMITS.v_max)
    finally:
        node.destroy_node()


LIMITS_DOMAIN_ID = 171
