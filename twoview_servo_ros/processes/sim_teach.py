"""``sim_teach``: the teach step of sim.launch.py, a one-shot process beside the nodes.

Teach by showing, then home, as ``twoview-servo sim`` does (``evaluator.teach_and_place``, the
same code): ``go_to_target`` (p3dx_sim), ``capture_target`` (feature_matcher) until the image
is one rendered after the move, ``reset_to_start`` (p3dx_sim), and once switching_controller
has answered a frame taken there, ``start``. Then it exits 0 and the nodes home on their own.

It waits up to ``--timeout`` wall seconds for the nodes and each step; on a timeout or a
refused step it says which and exits 1, leaving the nodes running (call the services by
hand, or run ``ros2 run twoview_servo_ros sim_teach`` again). SIGINT or SIGTERM before the
start: it stops quietly (exit 0, nothing started), as the nodes do under ``ros2 launch``.

A helper process rather than a node option: the steps go through three nodes in order and
wait for the simulator's frames, which a node's callbacks should not block on; and the
nodes stay the same for a real robot, where there is no target pose to drive to.
"""
from __future__ import annotations

import argparse
import logging
import sys
from typing import Optional

from . import stopping

log = logging.getLogger('twoview_servo_ros.sim_teach')


def main(argv: Optional[list[str]] = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = argv[argv.index('--ros-args'):] if '--ros-args' in argv else []
    own = argv[:len(argv) - len(ros_args)]
    p = argparse.ArgumentParser(prog='sim_teach', description=__doc__.split('\n\n')[0])
    p.add_argument('--timeout', type=float, default=60.0,
                   help='wall seconds for the nodes to come up and for each step')
    args = p.parse_args(own)
    logging.basicConfig(level=logging.INFO, format='[sim_teach] %(message)s')
    from ..experiments.evaluator import ServoClient, teach_and_place
    previous = stopping.install()
    client: Optional[ServoClient] = None
    try:
        with stopping.deferred():  # a signal is acted on between ROS callbacks
            client = ServoClient('sim_teach', ['sim_teach', *ros_args])
            t_reset, t_image = teach_and_place(client, args.timeout)
        log.info(f'taught: target image at sim time {t_image:.2f} s, homing from the start '
                 f'(placed at {t_reset:.2f} s)')
        return 0
    except KeyboardInterrupt:
        log.info('interrupted: the servo was not started')
        return 0
    except (RuntimeError, TimeoutError) as exc:
        log.error(f'teach step failed: {exc}')
        return 1
    finally:
        if client is not None:
            client.close()
        stopping.restore(previous)


if __name__ == '__main__':
    raise SystemExit(main())
