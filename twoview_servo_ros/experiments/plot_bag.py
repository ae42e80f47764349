"""``twoview-servo plot BAG``: the paper-style figure of a recorded run, without ROS.

The figure (``experiments.plots.plot_run``) of a recorded run from its ``servo/state``,
``cmd_vel`` (through servo/state), ``odom`` (ground truth, the path panel) and
``two_view/geometry`` (inlier counts). The bag is read as the replay reads it
(``experiments.replay.read_run``), the servo/state it needs, not the camera frames.

A missing bag: exit code 2 (bad input). A corrupt or truncated one, or one without
servo/state: a message on stderr, exit code 1, nothing written (the figure is staged in a
hidden file and moved into place at the end).
"""
from __future__ import annotations

import argparse
import logging
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ..cli import types as T
from .replay import ODOM, STATE, Recorded, ReplayError, guarded, read_run

log = logging.getLogger('twoview_servo_ros.replay')  # as the replay's: one command family


def run_rows(rec: Recorded) -> list[dict]:
    """plot_run rows: the servo states from the start on, with odom pose and inliers."""
    odom_ns = np.array([o[0] for o in rec.odom], np.int64)
    geo = {int(round(g.stamp * 1e9)): g for g in rec.geometries}
    rows = []
    started = False
    for s in rec.states:
        started = started or s['phase'] != 'idle'
        if not started:
            continue
        ns = int(round(s['stamp'] * 1e9))
        r = dict(s)
        r['t'] = r['t_servo']
        r['x'] = r['z'] = r['phi'] = math.nan
        if odom_ns.size:
            j = int(np.argmin(np.abs(odom_ns - ns)))
            p = rec.odom[j][1]
            r['x'], r['z'], r['phi'] = p.x, p.z, p.phi
        g = geo.get(ns)
        if g is not None:
            r['f_inliers'], r['h_inliers'] = g.f_inliers, g.h_inliers
        rows.append(r)
    return rows


def plot(args: argparse.Namespace) -> int:
    from .plots import plot_run
    bag = Path(args.bag)
    out = Path(args.out) if args.out else bag.parent / f'{bag.name}_run.png'
    rec = read_run(str(bag), need_images=False)
    if not rec.states:
        raise ReplayError(f'bag {bag} has no {STATE} messages to plot')
    rows = run_rows(rec)
    if not rows:
        raise ReplayError(f'bag {bag}: the recorded servo never left idle')
    if not rec.odom:
        log.warning(f'bag {bag} has no {ODOM}: the path panel is empty')
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f'.{out.stem}.partial-', suffix='.png', dir=out.parent)
    os.close(fd)
    try:
        plot_run(rows, tmp, f'recorded run {bag.name}')
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    print(f'{len(rows)} servo states of {bag} plotted into {out}')
    return 0


def add_parser(sub: Any) -> None:
    p = T.subcommand(sub, 'plot', 'paper-style figure of a recorded run', __doc__)
    p.add_argument('bag', type=T.existing_path,
                   help='rosbag2 directory with servo/state (and odom)')
    p.add_argument('--out', metavar='PNG', help='output PNG (default: BAG_run.png)')
    p.set_defaults(func=guarded(plot))
