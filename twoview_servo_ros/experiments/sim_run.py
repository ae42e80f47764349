"""``twoview-servo sim``: the closed loop through the ROS 2 nodes, each its own OS process.

Starts ``p3dx_sim`` (lockstep), ``feature_matcher``, ``model_estimator`` and
``switching_controller`` as separate processes (``python -m twoview_servo_ros.nodes.<module>
--ros-args --params-file <config> ...``), then, from an evaluator node in this process:

1. ``go_to_target`` and ``capture_target`` (teach by showing: the target image is one the
   simulated camera took at the target pose after the move);
2. ``reset_to_start`` and, once the controller has answered a frame taken there, ``start``;
3. records ``servo/state``, ``cmd_vel`` and ``odom`` (ground truth, EVALUATION ONLY: the
   controller never sees it) until convergence or ``--duration`` simulated seconds;
4. writes the JSON summary (``core.metrics.summarise`` schema plus ``loop_rate_hz``, frames
   per wall second, and ``latency_ms`` {median, p99}: wall time from the frame's /clock tick,
   sent just before the frame is rendered, to the arrival of the cmd_vel answering it) and the
   plot. The run ends at the first frame that is converged or past ``--duration``; the final
   pose is the ground truth of that frame. ``commands`` lists every cmd_vel of the run as
   ``[sim time of the frame in flight, v, w]`` (the watchdog's zeros included), and
   ``nodes_alive_at_end`` / ``exit_codes`` whether each node survived.

Fault injection, ``--fault-kill-matcher AT DOWN``: at servo time AT (simulated seconds after
the start, as ``--duration``) ``feature_matcher`` is SIGKILLed, and DOWN simulated seconds
later started again with the same command line; the taught target frame (kept when it was
captured) is then published on the latched ``target/image``, so the new matcher has the same
target. (``capture_target`` again would teach the CURRENT view, not the goal.) Meanwhile the
simulator steps on its lockstep timeout and the controller's watchdog commands zero after
``watchdog_timeout_s``; a short ``--lockstep-timeout`` keeps the outage short in wall time.
The summary's ``fault`` records the times, the matcher's exit code and the pose at the kill.

The run ends with one ``end_reason`` of ``core.outcome`` (in the summary, and the exit code
follows from it): ``converged``; ``timed_out`` at ``--duration``; ``no_model`` /
``target_lost`` after ``--give-up-s`` simulated seconds in a row without a valid model
(servo/state ``delta`` = -1; ``core.giveup``), none found yet / after one was had;
``interrupted`` on SIGINT / SIGTERM: the robot gets a zero command, the summary of the run so
far is written, exit 130 (a second Ctrl-C ends at once); ``error`` when a node died or a
setup step timed out (exit 1, the JSON says why).

Progress (on a terminal, not with ``-q``): a tqdm bar of servo time against ``--duration``
with the real-time factor, phase, delta, matches and inliers, and the end reason.

The children are always stopped (SIGINT, then SIGKILL) on the way out.
"""
from __future__ import annotations

import argparse
import json
import logging
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Optional

from ..cli import types as T
from ..processes import graph, launcher, stopping
from ..cli import report
from ..core.giveup import DEFAULT_GIVE_UP_S, GiveUp
from ..core.outcome import exit_code
from ..core.params import default_params_path
from .evaluator import Evaluator, teach_and_place
from .fault import MatcherFault
from .sim_summary import run_summary

# The run itself: its arguments, the progress bar, the watch over the servo's states and the
# way out. What it starts is processes.launcher's; what it records, experiments.evaluator;
# the fault, experiments.fault; the summary, experiments.sim_summary.

log = logging.getLogger('twoview_servo_ros.sim')  # also when run as __main__


def _rig(args: argparse.Namespace) -> Any:
    from ..sim.rigs import load_rig
    return load_rig(getattr(args, 'rig', 'ideal'))


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    return T.subcommand(subparsers, 'sim', 'closed loop in the PyBullet world through the '
                        'ROS 2 nodes (separate processes, lockstep)', __doc__, add_arguments, run)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('--start', nargs=3, type=T.finite_float, metavar=('X', 'Z', 'PHI_DEG'),
                   default=[1.0, -3.0, 0.0], help='start pose, paper frame (m, m, deg)')
    p.add_argument('--scene', default='mixed', choices=T.RENDERED_SCENES,
                   help='the simulated world (photo: the mixed layout with photographs)')
    p.add_argument('--controller', choices=sorted(launcher.CONTROLLERS), default='switching',
                   help='switching (the params file policy), or one law alone')
    p.add_argument('--seed', type=T.seed, default=0, help='scene seed')
    p.add_argument('--duration', type=T.positive_float, default=None,
                   help='simulated seconds (default 1.5 controller.T2, as synth; the run '
                   'ends at convergence)')
    p.add_argument('--json', default=None, help='write the summary here')
    p.add_argument('--plot', default=None, help='write the PNG plot here')
    p.add_argument('--params', default=None, type=T.existing_path,
                   help='ROS 2 params YAML (default: the package config/twoview_servo.yaml)')
    p.add_argument('--lockstep-timeout', type=T.positive_float, default=5.0,
                   help='wall seconds the simulator waits for cmd_vel before stepping')
    p.add_argument('--setup-timeout', type=T.positive_float, default=60.0,
                   help='wall seconds for the nodes to come up and the target to be taught')
    p.add_argument('--log-dir', default=None, help="keep the nodes' logs here")
    p.add_argument('--record', metavar='DIR', default=None,
                   help='record the run to this rosbag2 directory (bag_record, MCAP)')
    p.add_argument('--fault-kill-matcher', nargs=2, type=T.non_negative_float,
                   metavar=('AT', 'DOWN'),
                   default=None, help='SIGKILL feature_matcher at servo time AT (simulated '
                   's) and start it again DOWN simulated s later, with the same target')
    p.add_argument('--give-up-s', type=T.positive_float, default=None,
                   help='simulated seconds in a row without a valid model after which the '
                   'run ends as no_model (none found yet) or target_lost, exit 3 (default: '
                   'controller.give_up_s of the params file, which the controller obeys too)')
    p.add_argument('--image-profile', choices=T.IMAGE_PROFILES,
                   default=None, help='camera realism of the rendered frames '
                   "(sim.image_profiles: noise, blur, JPEG, lighting change; default the "
                   "rig's, clean for ideal)")
    p.add_argument('--rig', type=T.rig, default='ideal',
                   help='the simulated robot (sim.rigs: ideal, typical, harsh, paper, or a rig '
                   'YAML file): camera mount, lens, rate and delay, base lag and slip, image '
                   'profile; the nodes believe it. --image-profile and --params override '
                   'what it sets')
    p.add_argument('--clock', choices=('lockstep', 'realtime'), default='lockstep',
                   help="lockstep: the simulator waits for each frame's answer (the nodes' "
                   "compute costs the robot nothing); realtime: it runs on the wall clock, "
                   'so compute becomes delay, as on a robot (a run is then not repeatable)')


def run(args: argparse.Namespace) -> int:
    """The ``sim`` subcommand; the exit code follows from the run's ``end_reason``."""
    with stopping.deferred():  # a signal is acted on between ROS callbacks, never inside one
        return _run(args)


class _Progress:
    """The tqdm bar of a run: servo time against the duration, and how the loop is doing."""

    def __init__(self, duration: float, quiet: bool) -> None:
        self.bar = report.bar(duration, 'sim', unit='s', quiet=quiet,
                              bar_format='{desc} {percentage:3.0f}%|{bar}| {n:.1f}/{total:.0f} '
                              's sim [{elapsed}<{remaining}{postfix}]')
        self.wall0 = time.monotonic()
        self.t0: Optional[float] = None
        self.next_debug = 0.0

    def update(self, st: dict, health: Optional[tuple[int, int, int]], giveup: GiveUp) -> None:
        if self.t0 is None:
            self.t0 = st['stamp']
        sim_s = st['stamp'] - self.t0
        rtf = sim_s / max(time.monotonic() - self.wall0, 1e-9)
        m, fi, hi = health if health is not None else (-1, -1, -1)
        fields = {'rtf': f'{rtf:.2f}', 'phase': st['phase'], 'delta': f"{st['delta']:+d}",
                  'matches': m, 'F/H inliers': f'{fi}/{hi}'}
        if giveup.without_model_s > 0:
            fields['no model'] = f'{giveup.without_model_s:.1f}/{giveup.give_up_s:g} s'
        self.bar.n = min(max(float(st['t_servo']), 0.0), float(self.bar.total))
        self.bar.set_postfix(fields, refresh=True)
        if sim_s >= self.next_debug:
            log.debug(f"sim {sim_s:6.1f} s, servo {st['t_servo']:6.1f} s: " + ', '.join(
                f'{k} {v}' for k, v in fields.items()))
            self.next_debug += 10.0

    def close(self, reason: str) -> None:
        self.bar.set_postfix_str(f'end: {reason}', refresh=True)
        self.bar.close()


def watch(ev: Evaluator, procs: dict[str, subprocess.Popen], fault: Optional[MatcherFault],
          giveup: GiveUp, duration: float, bar: '_Progress', log_dir: Path) -> str:
    """Follow the servo's states until the run ends; its end reason. The states after the
    ending frame are dropped (what follows depends on when ``stop`` lands). RuntimeError when
    a node process dies, TimeoutError when the loop makes no progress."""
    wall0 = time.monotonic()
    seen = 0
    while True:
        ev.spin(0.05)
        if fault is not None:
            fault.poll(procs)
        dead = [n for n, p in procs.items() if p.poll() is not None
                and not (fault is not None and fault.down and n == 'matcher_node')]
        if dead:
            raise RuntimeError(f'node processes exited: {dead} (logs in {log_dir})')
        end = None
        for i in range(seen, len(ev.states)):
            st = ev.states[i]
            if st['phase'] == 'idle':  # an answer to a frame before `start`
                continue
            why = st.get('end_reason') or giveup.update(st['stamp'], st['delta'] >= 0)
            if st['converged']:
                end = (i, 'converged')
            elif st['t_servo'] >= duration:
                end = (i, 'timed_out')
            elif why is not None:
                end = (i, why)
            if end is not None:
                break
        if ev.states:
            last = ev.states[end[0] if end else -1]
            bar.update(last, ev.health.get(int(round(last['stamp'] * 1e9))), giveup)
        seen = len(ev.states)
        if end is not None:
            del ev.states[end[0] + 1:]
            return end[1]
        if time.monotonic() - wall0 > 30.0 * duration + 120.0:
            raise TimeoutError('the loop made no progress')


def _run(args: argparse.Namespace) -> int:
    quiet = bool(getattr(args, 'quiet', False))
    params_file = str(Path(args.params) if args.params else default_params_path())
    flat = launcher.controller_params(params_file)  # strict: a bad file stops here, exit 2
    t2 = float(flat.get('controller.T2', 80.0))
    duration = float(args.duration) if args.duration is not None else 1.5 * t2
    if args.give_up_s is None:  # the controller's own rule, which the evaluator mirrors
        args.give_up_s = float(flat.get('controller.give_up_s', DEFAULT_GIVE_UP_S))
    giveup = GiveUp(float(args.give_up_s))  # ValueError (exit 2) before anything starts
    log_dir = Path(args.log_dir) if args.log_dir else Path(tempfile.mkdtemp(prefix='sim_run_'))
    log_dir.mkdir(parents=True, exist_ok=True)
    procs: dict[str, subprocess.Popen] = {}
    files = []
    ev: Optional[Evaluator] = None
    rec: Optional[subprocess.Popen] = None
    fault: Optional[MatcherFault] = None
    bar: Optional[_Progress] = None
    summary: Optional[dict] = None
    reason = 'error'
    error = ''
    extra: dict[str, Any] = {'controller': args.controller, 'scene': args.scene,
                             'image_profile': (getattr(args, 'image_profile', None)
                                               or _rig(args).image_profile),
                             'rig': getattr(args, 'rig', 'ideal'),
                             'clock': getattr(args, 'clock', 'lockstep'),
                             'seed': int(args.seed), 'params_file': params_file,
                             'give_up_s': giveup.give_up_s}
    states: list[dict] = []
    alive: dict[str, bool] = {}
    wall0 = time.monotonic()
    try:
        env = graph.child_env()
        if args.record:
            from . import record
            f = open(log_dir / 'bag_record.log', 'w')
            files.append(f)
            rec = stopping.register(record.start_recorder(args.record, None, env,
                                                          use_sim_time=True, stdout=f))
        cmds = launcher.node_commands(args, params_file, launcher.write_rig_file(args, log_dir))
        launcher.spawn_nodes(cmds, env, log_dir, procs, files)
        ev = Evaluator(keep_images=args.fault_kill_matcher is not None)
        t_reset, t_target_image = teach_and_place(ev, args.setup_timeout)
        extra.update(t_reset_sim_s=t_reset, target_stamp_s=t_target_image)
        if args.fault_kill_matcher is not None:
            fault = MatcherFault(*args.fault_kill_matcher, cmds['matcher_node'], env, log_dir,
                                 files, ev, ev.keep_target(t_target_image), log.info)
        wall0 = time.monotonic()
        bar = _Progress(duration, quiet)
        reason = watch(ev, procs, fault, giveup, duration, bar, log_dir)
        ev.recording = False
        states = list(ev.states)
        alive = {n: p.poll() is None for n, p in procs.items()}
        ev.call('stop', 10.0)
    except KeyboardInterrupt:
        reason = 'interrupted'
        alive = {n: p.poll() is None for n, p in procs.items()}
        if ev is not None:
            states = list(ev.states)
            if alive.get('controller_node'):
                try:  # the controller answers every frame with zero from now on
                    ev.call('stop', 1.0, interruptible=False)
                except TimeoutError:  # it is going down too (the terminal's Ctrl-C)
                    pass
            ev.publish_zero()
            ev.spin(0.2, interruptible=False)  # record the zero as it comes back
            ev.recording = False
    except (RuntimeError, TimeoutError) as exc:
        reason, error = 'error', str(exc)
        log.error(f'{exc} (node logs in {log_dir})')
        if ev is not None:
            states = list(ev.states)
    finally:
        if bar is not None:
            bar.close(reason)
        wall = time.monotonic() - wall0
        extra['wall_s'] = wall
        if ev is not None:
            summary = run_summary(ev, states, args, extra, reason == 'converged',
                                  all_commands=reason == 'interrupted')
            ev.close()
        t_stop = time.monotonic()
        codes = graph.stop(procs, settle_s=1.0 if reason == 'interrupted' else 0.0)
        log.debug(f'nodes stopped in {time.monotonic() - t_stop:.2f} s')
        if rec is not None:  # after the nodes, so the controller's final zero is recorded
            from . import record
            record.stop_recorder(rec)
            stopping.unregister(rec)
        for f in files:
            f.close()
        bad = {n: c for n, c in codes.items() if c != 0}
        if bad:
            log.warning(f'node exit codes {bad} (logs in {log_dir})')
    if summary is None:
        summary = dict(extra, converged=False, frames=len(states))
    summary['end_reason'] = reason
    if error:
        summary['error'] = error
    summary['nodes_alive_at_end'] = {graph.NODE_OF_MODULE[n]: a for n, a in alive.items()}
    if fault is not None:
        summary['fault'] = fault.summary(states)
    if args.plot and summary.get('rows') and reason == 'interrupted':
        log.info(f'no plot for an interrupted run ({args.plot}); the JSON has its rows')
    elif args.plot and summary.get('rows'):
        from .plots import plot_run
        plot_run(summary['rows'], args.plot, title=f'{args.controller} from '
                 f'{tuple(args.start)} ({args.scene}): {reason}')
    if 'final_error' in summary:
        e = summary['final_error']
        log.info(f"end: {reason}; final error {100 * e['position_m']:.1f} cm, "
                 f"{e['phi_deg']:.2f} deg; {summary['loop_rate_hz']:.1f} frames/s wall")
    else:
        log.info(f'end: {reason} before the servo ran')
    if args.json:  # after the children stopped: their exit codes
        summary['exit_codes'] = {graph.NODE_OF_MODULE[n]: c for n, c in codes.items()}
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        with open(args.json, 'w') as f:
            json.dump(summary, f, indent=1, allow_nan=True)
    return exit_code(reason)


def main(argv: Optional[list[str]] = None) -> int:
    """``python -m twoview_servo_ros.experiments.sim_run ...``: ``twoview-servo sim``."""
    from ..cli import main as cli_main
    return cli_main(['sim', *(sys.argv[1:] if argv is None else argv)])


if __name__ == '__main__':
    raise SystemExit(main(sys.argv[2:] if sys.argv[1:2] == ['sim'] else sys.argv[1:]))
