"""The process graph: the package's node processes, and how a tool starts and stops them.

One table (:data:`NODES`) names each node, its module under ``twoview_servo_ros.nodes`` and
so its ``ros2 run`` executable (the same name as the node). ``setup.py`` takes its console
scripts from :func:`entry_points`; ``twoview-servo sim``, ``bench``, the recorder of
``replay`` and the tests start their processes with :func:`command`, :func:`child_env` and
:func:`spawn`, and stop them with :func:`stop`.

The module's top imports only the standard library: ``setup.py`` reads it with ``runpy``
before the package's dependencies are installed.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Iterable, Mapping, Optional

#: ROS node name (also its executable) -> module under twoview_servo_ros.nodes
NODES: dict[str, str] = {
    'p3dx_sim': 'sim_node',
    'feature_matcher': 'matcher_node',
    'model_estimator': 'estimator_node',
    'switching_controller': 'controller_node',
    'bag_record': 'bag_record_node',
    'bag_play': 'bag_play_node',
}
#: module -> ROS node name
NODE_OF_MODULE: dict[str, str] = {mod: name for name, mod in NODES.items()}

#: the servo's three nodes, images in, cmd_vel out, in data-flow order (modules)
SERVO_CHAIN = ('matcher_node', 'estimator_node', 'controller_node')
#: the closed loop of ``twoview-servo sim``: the simulator and the servo chain
CLOSED_LOOP = ('sim_node',) + SERVO_CHAIN

PACKAGE_ROOT = Path(__file__).resolve().parents[1]


def entry_points() -> list[str]:
    """``console_scripts`` of setup.py: one executable per node, named as the node."""
    return [f'{name} = twoview_servo_ros.nodes.{mod}:main' for name, mod in NODES.items()]


def command(module: str, params_files: Iterable[os.PathLike | str] = (),
            overrides: Optional[Mapping[str, Any]] = None, log_level: Optional[str] = None,
            ) -> list[str]:
    """The command line of one node process (``module`` of :data:`NODE_OF_MODULE`).

    ``params_files`` load in order (a later one beats an earlier one). ``overrides`` are
    node-qualified (``-p node:name:=value``): rclpy lets a params file's node section beat a
    plain ``-p`` (a ``/**`` value), whatever the order on the line.
    """
    node = NODE_OF_MODULE[module]  # KeyError: not a node of this package
    cmd = [sys.executable, '-m', f'twoview_servo_ros.nodes.{module}', '--ros-args']
    if log_level:
        cmd += ['--log-level', log_level]
    for path in params_files:
        cmd += ['--params-file', str(path)]
    for k, v in (overrides or {}).items():
        cmd += ['-p', f'{node}:{k}:={v}']
    return cmd


def child_env(domain_id: Optional[int] = None, one_host: bool = True,
              localhost: bool = False) -> dict[str, str]:
    """The environment of a node process: this checkout first on ``PYTHONPATH``, unbuffered
    output, localhost discovery unless the caller's environment chose another range.

    - ``domain_id``: its ``ROS_DOMAIN_ID`` (default: this process's);
    - ``one_host``: the one-host Fast DDS profile (shared memory large enough for an image,
      ``dds.apply_one_host_profile``), which this process takes too, before its own first
      participant (tools that talk to their children over DDS);
    - ``localhost``: force ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (the tests).
    """
    if one_host:
        from .dds import apply_one_host_profile
        apply_one_host_profile(os.environ)
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(int(domain_id))
    if localhost:
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    else:
        env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(PACKAGE_ROOT),
                                                      env.get('PYTHONPATH', '')]))
    return env


def spawn(cmd: list[str], env: Mapping[str, str], stdout: Any = subprocess.DEVNULL,
          stderr: Any = subprocess.STDOUT, **popen: Any) -> subprocess.Popen:
    """Start one process, registered with ``stopping`` (a second Ctrl-C SIGKILLs it)."""
    from . import stopping
    return stopping.register(subprocess.Popen(cmd, env=dict(env), stdout=stdout,
                                              stderr=stderr, **popen))


def stop(procs: Mapping[str, subprocess.Popen], grace_s: float = 5.0,
         settle_s: float = 0.0) -> dict[str, int]:
    """SIGINT every child, wait up to ``grace_s``, then SIGKILL the rest; their exit codes.

    ``settle_s``: first let the children exit on their own for up to that long (after a
    terminal's Ctrl-C they got the SIGINT already; a second one could land in the
    interpreter's teardown and kill the process by the signal).
    """
    from . import stopping
    settle_end = time.monotonic() + settle_s
    for p in procs.values():
        try:
            p.wait(timeout=max(settle_end - time.monotonic(), 0.0) if settle_s > 0 else 0.0)
        except subprocess.TimeoutExpired:
            pass
    for p in procs.values():
        if p.poll() is None:
            try:
                p.send_signal(signal.SIGINT)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + grace_s
    codes = {}
    for name, p in procs.items():
        try:
            codes[name] = p.wait(timeout=max(deadline - time.monotonic(), 0.1))
        except subprocess.TimeoutExpired:
            p.kill()
            codes[name] = p.wait()
        stopping.unregister(p)
    return codes
