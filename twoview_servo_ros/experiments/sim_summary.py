"""The JSON summary of a ``twoview-servo sim`` run, from what the evaluator recorded.

One row per servo state from the start on, each with the ground-truth pose of the same frame
(``odom``, evaluation only) and the model's health; then the ``core.metrics.summarise``
schema plus ``loop_rate_hz`` (frames per wall second), ``latency_ms`` {median, p99} (wall
time from the frame's /clock tick to the cmd_vel answering it), the trajectory, the rows and
``commands`` (every cmd_vel of the run as ``[sim time of the frame in flight, v, w]``). Apart
from the run so that the figures of a run are made, and tested, without its processes.
"""
from __future__ import annotations

import argparse
import math
from typing import Any, Optional

import numpy as np

from ..core.frames import Pose2D
from ..core.metrics import summarise, switch_times
from .evaluator import Evaluator


def build_rows(states: list[dict], odom: dict[int, Pose2D],
               health: Optional[dict[int, tuple[int, int, int]]] = None) -> list[dict]:
    """One row per servo state of the run with the ground-truth pose of the same frame."""
    rows = []
    started = False
    for s in states:
        started = started or s['phase'] != 'idle'  # answers to frames before `start`
        if not started:
            continue
        ns = int(round(s['stamp'] * 1e9))
        pose = odom.get(ns)
        if pose is None:
            continue
        r = {k: s[k] for k in ('t_servo', 'delta', 'e_cx', 'e_tx', 'e_cx_d', 'e_tx_d', 'h13',
                               'h33', 'h13_d', 'h33_d', 'v', 'w', 'converged', 'phase',
                               'stamp', 'd_over_nz_est', 'alpha_x_est')}
        r['t'] = r.pop('t_servo')
        r['x'], r['z'], r['phi'] = pose.x, pose.z, pose.phi
        if health and ns in health:
            r['n_matches'], r['f_inliers'], r['h_inliers'] = health[ns]
        rows.append(r)
    return rows


def run_summary(ev: Evaluator, states: list[dict], args: argparse.Namespace,
                extra: dict[str, Any], converged: bool, all_commands: bool = False
                ) -> Optional[dict]:
    """The ``core.metrics.summarise`` summary of the states so far (None without any)."""
    rows = build_rows(states, ev.odom, ev.health)
    if not rows:
        return None
    lat = np.array(ev.latencies_ms) if ev.latencies_ms else np.array([math.nan])
    start = Pose2D(args.start[0], args.start[1], math.radians(args.start[2]))
    wall = extra.get('wall_s', 0.0)
    n_frames = len(states)
    extra = dict(extra, frames=n_frames,
                 loop_rate_hz=(n_frames - 1) / wall if n_frames > 1 and wall > 0 else 0.0,
                 latency_ms={'median': float(np.median(lat)),
                             'p99': float(np.percentile(lat, 99))})
    summary = summarise(rows, start, converged, switch_times(rows), extra).summary
    summary['trajectory'] = [[r['t'], r['x'], r['z'], r['phi']] for r in rows]
    summary['rows'] = rows
    t_end = math.inf if all_commands else states[-1]['stamp']
    summary['commands'] = [[ns * 1e-9, v, w] for ns, v, w in ev.commands
                           if ns * 1e-9 <= t_end + 1e-9]
    return summary
