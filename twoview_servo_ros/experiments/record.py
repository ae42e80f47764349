"""The recorder of ``twoview-servo sim --record DIR``: ``bag_record`` as a child process.

``start_recorder`` starts the package's ``bag_record`` node (MCAP by default) on the run's
topics, ``RECORD_TOPICS``, and ``stop_recorder`` ends it with SIGINT so that it closes the
bag. Apart from the replay, which reads bags and never starts a process, so that reading a
recording needs neither ROS nor the process graph.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

from ..processes import graph

# the topics `twoview-servo sim --record` records; a type makes bag_record subscribe at once
# (cmd_vel is discovered: the controller may publish Twist or TwistStamped)
RECORD_TOPICS = ('camera/image_raw:sensor_msgs/msg/Image',
                 'camera/camera_info:sensor_msgs/msg/CameraInfo',
                 'cmd_vel',
                 'servo/state:std_msgs/msg/Float64MultiArray',
                 'two_view/geometry:std_msgs/msg/Float64MultiArray',
                 'odom:nav_msgs/msg/Odometry',
                 '/clock:rosgraph_msgs/msg/Clock',
                 'target/image:sensor_msgs/msg/Image',
                 'two_view/debug_image:sensor_msgs/msg/Image',
                 'servo/pose:geometry_msgs/msg/PoseStamped',
                 'servo/goal:geometry_msgs/msg/PoseStamped')


def start_recorder(out_dir: str | os.PathLike[str], topics: Optional[Sequence[str]] = None,
                   env: Optional[Mapping[str, str]] = None, use_sim_time: bool = False,
                   stdout: Any = subprocess.DEVNULL, storage: str = 'mcap'
                   ) -> subprocess.Popen:
    """Start ``bag_record`` writing ``out_dir``; stop it with ``stop_recorder`` (SIGINT).

    ``topics``: ``name`` or ``name:pkg/msg/Type`` entries (default ``RECORD_TOPICS``).
    ``out_dir`` must not exist; it appears complete when the recorder has stopped.
    """
    topics = list(RECORD_TOPICS if topics is None else topics)
    sets = {'output': Path(out_dir).resolve(), 'storage': storage,
            'topics': '[' + ', '.join(json.dumps(t) for t in topics) + ']'}
    if use_sim_time:
        sets['use_sim_time'] = 'true'
    cmd = graph.command('bag_record_node', (), sets)
    return subprocess.Popen(cmd, env=None if env is None else dict(env), stdout=stdout,
                            stderr=subprocess.STDOUT)


def stop_recorder(proc: subprocess.Popen, timeout_s: float = 20.0) -> int:
    """SIGINT the recorder and wait for it to finish the bag (SIGKILL after ``timeout_s``)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait()
