"""Fault injection of ``twoview-servo sim --fault-kill-matcher AT DOWN``.

At servo time AT (simulated seconds after the start, as ``--duration``) ``feature_matcher``
is SIGKILLed, and DOWN simulated seconds later started again with the same command line; the
taught target frame (kept by the evaluator when it was captured) is then published on the
latched ``target/image``, so the new matcher has the same target (``capture_target`` again
would teach the CURRENT view, not the goal). Meanwhile the simulator steps on its lockstep
timeout and the controller's watchdog commands zero. Apart from the run so that what is done
to the graph, and when, is read in one place; the run polls it between callbacks.
"""
from __future__ import annotations

import math
import subprocess
from pathlib import Path
from typing import Any, Optional

from ..processes import graph
from .evaluator import Evaluator


class MatcherFault:
    """``--fault-kill-matcher AT DOWN``: SIGKILL ``feature_matcher`` at servo time AT, start
    it again (same command line) DOWN simulated seconds later and re-publish the target."""

    def __init__(self, at_s: float, down_s: float, cmd: list[str], env: dict[str, str],
                 log_dir: Path, files: list, ev: Evaluator, target_msg: Any, log) -> None:
        if not (at_s >= 0.0 and down_s >= 0.0):
            raise ValueError(f'--fault-kill-matcher needs AT, DOWN >= 0, got {at_s}, {down_s}')
        self.at_s, self.down_s = at_s, down_s
        self.cmd, self.env, self.log_dir, self.files = cmd, env, log_dir, files
        self.ev, self.target_msg, self.log = ev, target_msg, log
        self.state = 'armed'  # -> 'down' -> 'restarted'
        self.t0: Optional[float] = None  # sim time of servo time 0
        self.record: dict[str, Any] = {'kill_at_servo_s': at_s, 'down_s': down_s}

    @property
    def down(self) -> bool:
        return self.state == 'down'

    def poll(self, procs: dict[str, subprocess.Popen]) -> None:
        ev = self.ev
        if self.t0 is None:
            self.t0 = next((st['stamp'] - st['t_servo'] for st in ev.states
                            if st['delta'] >= 0), None)
            if self.t0 is None:
                return
        now = ev.last_clock_ns * 1e-9
        if self.state == 'armed' and now - self.t0 >= self.at_s:
            p = procs['matcher_node']
            p.kill()
            code = p.wait()
            self.state = 'down'
            self.record.update(killed_sim_s=now, killed_servo_s=now - self.t0,
                               matcher_exit_code=code, servo_t0_sim_s=self.t0)
            if ev.last_odom is not None:
                pose = ev.last_odom[1]
                self.record['pose_at_kill'] = [pose.x, pose.z, pose.phi]
                self.record['distance_at_kill_m'] = math.hypot(pose.x, pose.z)
            self.log(f'fault: feature_matcher killed (exit {code}) at sim time {now:.2f} s')
        elif self.state == 'down' and now >= self.record['killed_sim_s'] + self.down_s:
            f = open(self.log_dir / 'matcher_node.restart.log', 'w')
            self.files.append(f)
            procs['matcher_node'] = graph.spawn(self.cmd, self.env, stdout=f)
            ev.target_pub.publish(self.target_msg)  # latched: the new matcher gets it
            self.state = 'restarted'
            self.record.update(restarted_sim_s=now, restarted_servo_s=now - self.t0)
            self.log(f'fault: feature_matcher restarted at sim time {now:.2f} s')

    def summary(self, states: list[dict]) -> dict[str, Any]:
        out = dict(self.record, applied=self.state)
        if self.state == 'restarted':
            t_r = self.record['restarted_sim_s']
            out['first_valid_after_restart_sim_s'] = next(
                (st['stamp'] for st in states if st['stamp'] > t_r and st['delta'] >= 0), None)
        return out
