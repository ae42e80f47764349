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
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Optional

import numpy as np

from ..cli import types as T
from ..processes import graph, stopping
from ..cli import report
from ..core import params as core_params
from ..core.frames import Pose2D
from ..core.giveup import DEFAULT_GIVE_UP_S, GiveUp
from ..core.metrics import summarise, switch_times
from ..core.outcome import exit_code
from ..core.params import default_params_path
from ..wire.layouts import parse_trigger_message

log = logging.getLogger('twoview_servo_ros.sim')  # also when run as __main__

CONTROLLERS = {'switching': None, 'epipolar': 'epipolar', 'homography': 'homography'}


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
    p.add_argument('--controller', choices=sorted(CONTROLLERS), default='switching',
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


# ----------------------------------------------------------------------------------------------
# Child processes


def node_commands(args: argparse.Namespace, params_file: str,
                  rig_file: Optional[str] = None) -> dict[str, list[str]]:
    """The command line of each node process: the ``sim`` graph of ``graph.node_specs``, as
    sim.launch.py starts it, with this command's own settings.

    Overrides are node-qualified (``graph.command``). ``rig_file``: the rig's params
    (``sim.rigs.Rig.params_document``) between the package defaults and ``params_file``.
    """
    lockstep = getattr(args, 'clock', 'lockstep') == 'lockstep'
    profile = None
    if getattr(args, 'image_profile', None) is not None or rig_file is None:
        profile = getattr(args, 'image_profile', None) or 'clean'
    sim = graph.sim_settings(args.scene, int(args.seed), tuple(args.start), lockstep,
                             float(args.lockstep_timeout), profile)
    controller: dict[str, Any] = {'policy.name': policy_name(args.controller, params_file)}
    if getattr(args, 'give_up_s', None) is not None:
        controller['controller.give_up_s'] = float(args.give_up_s)
    files: list = core_params.overlay_files(params_file)  # the defaults, then the overlay
    if rig_file is not None:
        files.insert(1 if core_params.default_params_path() is not None else 0, rig_file)
    specs = graph.node_specs('sim', files, use_sim_time=True,
                             overrides={'sim_node': sim, 'controller_node': controller})
    return {graph.NODES[s.name]: s.command() for s in specs}


def _rig_file(args: argparse.Namespace, log_dir: Path) -> str:
    """The rig's params file (belief and truth) in the run's log directory."""
    return graph.write_rig_params(getattr(args, 'rig', 'ideal'), log_dir)


def policy_name(controller: str, params_file: str) -> str:
    """--controller -> policy.name: one law alone, or the file's switching policy."""
    fixed = CONTROLLERS[controller]
    if fixed:
        return fixed
    name = _controller_params(params_file).get('policy.name', 'inliers')
    return 'inliers' if name in ('epipolar', 'homography') else str(name)


def _controller_params(params_file: str) -> dict:
    """What switching_controller reads: the package defaults, then ``params_file``."""
    return core_params.load_node_params('switching_controller',
                                        core_params.overlay_files(params_file))


# ----------------------------------------------------------------------------------------------
# The evaluator


class ServoClient:
    """The servo's services and its ``servo/state``, from a node in a private rclpy context:
    what the teach step needs (:func:`teach_and_place`; ``sim_teach`` runs it alone).

    ``args``: the process's ROS arguments (remaps, ``__node``), as ``rclpy.init`` takes them.
    """

    SERVICES = ('go_to_target', 'reset_to_start', 'capture_target', 'start', 'stop')

    def __init__(self, name: str = 'sim_run_evaluator',
                 args: Optional[list[str]] = None) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import Float64MultiArray
        from std_srvs.srv import Trigger

        self.rclpy = rclpy
        self.ctx = Context()
        # signals are the caller's (stopping): rclpy's handler would shut the context down
        rclpy.init(context=self.ctx, args=args, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.exec = SingleThreadedExecutor(context=self.ctx)
        self.exec.add_node(self.node)
        self.Trigger = Trigger
        self.states: list[dict] = []
        self.recording = False
        self.node.create_subscription(Float64MultiArray, 'servo/state', self._on_state, 100)
        self.clients = {name: self.node.create_client(Trigger, name) for name in self.SERVICES}

    def _on_state(self, msg: Any) -> None:
        from ..nodes import conversions as conv
        s = conv.state_from_msg(msg)
        s['wall'] = time.monotonic()
        self.states.append(s)

    def spin(self, seconds: float, interruptible: bool = True) -> None:
        end = time.monotonic() + seconds
        while True:
            if interruptible:
                stopping.check()  # a Ctrl-C lands here, between callbacks
            self.exec.spin_once(timeout_sec=max(min(end - time.monotonic(), 0.05), 0.0))
            if time.monotonic() >= end:
                return

    def call(self, name: str, timeout_s: float, interruptible: bool = True
             ) -> tuple[bool, dict[str, Any]]:
        """Call the Trigger service ``name``: (success, its JSON message decoded)."""
        cli = self.clients[name]
        end = time.monotonic() + timeout_s
        while not cli.service_is_ready():
            if time.monotonic() > end:
                raise TimeoutError(f'service {name!r} not available after {timeout_s:g} s')
            self.spin(0.1, interruptible)
        fut = cli.call_async(self.Trigger.Request())
        while not fut.done():
            if interruptible:
                stopping.check()
            if time.monotonic() > end:
                raise TimeoutError(f'service {name!r} did not answer within {timeout_s:g} s')
            self.exec.spin_once(timeout_sec=0.05)
        return trigger_reply(name, fut.result())

    def close(self) -> None:
        try:
            self.node.destroy_node()
        finally:
            self.rclpy.try_shutdown(context=self.ctx)


class Evaluator(ServoClient):
    """Records servo/state, cmd_vel, odom and /clock in a private rclpy context."""

    def __init__(self, keep_images: bool = False) -> None:
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry
        from rclpy.qos import QoSProfile
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Image
        from std_msgs.msg import Float64MultiArray

        from ..nodes.common import latest_only_qos, transient_local_qos

        super().__init__('sim_run_evaluator')
        self.odom: dict[int, Pose2D] = {}
        self.last_odom: Optional[tuple[int, Pose2D]] = None
        self.clock_wall: dict[int, float] = {}
        self.last_clock_ns = -1
        self.latencies_ms: list[float] = []
        self.commands: list[tuple[int, float, float]] = []  # (/clock ns, v, w) while recording
        # the recent camera frames, to keep the one taught as the target (fault injection)
        self.images: dict[int, Any] = {}
        self.image_sub = (self.node.create_subscription(Image, 'camera/image_raw',
                                                        self._on_image, latest_only_qos())
                          if keep_images else None)
        self.target_pub = (self.node.create_publisher(Image, 'target/image',
                                                      transient_local_qos())
                           if keep_images else None)
        n = self.node
        # the model health per frame, for the plot (the controller's input, not ground truth)
        n.create_subscription(Float64MultiArray, 'two_view/geometry', self._on_geometry, 100)
        self.health: dict[int, tuple[int, int, int]] = {}
        n.create_subscription(Odometry, 'odom', self._on_odom, 100)
        n.create_subscription(Twist, 'cmd_vel', self._on_cmd, 100)
        n.create_subscription(Clock, '/clock', self._on_clock, QoSProfile(depth=100))
        self.cmd_pub = n.create_publisher(Twist, 'cmd_vel', 10)
        self.Twist = Twist

    def publish_zero(self) -> None:
        """A zero command straight to the robot (the run is being stopped)."""
        self.cmd_pub.publish(self.Twist())

    def _on_geometry(self, msg: Any) -> None:
        from ..nodes import conversions as conv
        try:
            g = conv.geometry_from_msg(msg)
        except ValueError:
            return
        self.health[int(round(g.stamp * 1e9))] = (g.n_matches, g.f_inliers, g.h_inliers)

    def _on_odom(self, msg: Any) -> None:
        from ..nodes import conversions as conv
        ns = conv.header_stamp_ns(msg)
        pose, _, _ = conv.odometry_from_msg(msg)
        self.odom[ns] = pose
        self.last_odom = (ns, pose)

    def _on_clock(self, msg: Any) -> None:
        from ..nodes import conversions as conv
        ns = conv.stamp_to_ns(msg.clock)
        self.clock_wall[ns] = time.monotonic()
        self.last_clock_ns = ns

    def _on_cmd(self, msg: Any) -> None:
        if self.recording:
            self.commands.append((self.last_clock_ns, float(msg.linear.x),
                                  float(msg.angular.z)))
        if self.recording and self.last_clock_ns in self.clock_wall:
            t_frame = self.clock_wall[self.last_clock_ns]
            self.latencies_ms.append(1e3 * (time.monotonic() - t_frame))

    def _on_image(self, msg: Any) -> None:
        from ..nodes import conversions as conv
        self.images[conv.header_stamp_ns(msg)] = msg
        while len(self.images) > 20:
            del self.images[min(self.images)]

    def keep_target(self, stamp_s: float) -> Any:
        """The kept frame with ``stamp_s`` (the taught target); stop keeping frames."""
        ns = int(round(stamp_s * 1e9))
        best = min(self.images, key=lambda k: abs(k - ns), default=None)
        if self.image_sub is not None:
            self.node.destroy_subscription(self.image_sub)
            self.image_sub = None
        if best is None or abs(best - ns) > 1000:
            raise RuntimeError(f'the target frame (stamp {stamp_s:.9f}) was not received')
        target = self.images[best]
        self.images.clear()
        return target


def trigger_reply(name: str, response: Any) -> tuple[bool, dict[str, Any]]:
    """A std_srvs/Trigger response -> (success, message decoded by
    ``layouts.parse_trigger_message``); ``RuntimeError`` names the service if it is not."""
    try:
        return bool(response.success), parse_trigger_message(str(response.message))
    except ValueError as exc:
        raise RuntimeError(f'service {name!r}: {exc}') from None


def _time_in(reply: dict[str, Any], key: str) -> float:
    """The time ``key`` (float seconds) of a Trigger reply; ``RuntimeError`` if absent."""
    t = reply.get(key)
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
        raise RuntimeError(f'the reply {reply!r} has no time {key!r}')
    return float(t)


def teach_and_place(ev: Evaluator, timeout_s: float) -> tuple[float, float]:
    """Teach the target at the target pose, put the robot at the start, start the servo.

    Returns the simulated times of the reset to the start pose and of the target image
    (``twoview-servo replay --target-stamp`` finds the target in a recording by it).
    """
    ok, msg = ev.call('go_to_target', timeout_s)
    t_target = _time_in(msg, 'sim_time_s')
    end = time.monotonic() + timeout_s
    while True:  # the target must be an image rendered after the move
        ok, msg = ev.call('capture_target', timeout_s)
        if ok and _time_in(msg, 'image_stamp_s') > t_target + 1e-9:
            break
        if time.monotonic() > end:
            raise TimeoutError(f'no target image after the move: {msg["text"]}')
        ev.spin(0.1)
    log.info(f'target: {msg["text"]}')
    t_image = _time_in(msg, 'image_stamp_s')
    ok, msg = ev.call('reset_to_start', timeout_s)
    t_reset = _time_in(msg, 'sim_time_s')
    while not any(s['stamp'] > t_reset + 1e-9 for s in ev.states[-5:]):
        if time.monotonic() > end:
            raise TimeoutError('the controller never answered a frame at the start pose')
        ev.spin(0.05)
    ev.states.clear()
    ev.recording = True
    ok, msg = ev.call('start', timeout_s)
    if not ok:
        raise RuntimeError(f'start failed: {msg["text"]}')
    log.info(f'servo started (reset at sim time {t_reset:.2f} s)')
    return t_reset, t_image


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


def _summary(ev: Evaluator, states: list[dict], args: argparse.Namespace,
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


def watch(ev: 'Evaluator', procs: dict[str, subprocess.Popen], fault: Optional['MatcherFault'],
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
    flat = _controller_params(params_file)  # strict: a bad file stops here, exit 2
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
            from . import replay
            f = open(log_dir / 'bag_record.log', 'w')
            files.append(f)
            rec = stopping.register(replay.start_recorder(args.record, None, env,
                                                          use_sim_time=True, stdout=f))
        cmds = node_commands(args, params_file, _rig_file(args, log_dir))
        for name, cmd in cmds.items():
            f = open(log_dir / f'{name}.log', 'w')
            files.append(f)
            procs[name] = graph.spawn(cmd, env, stdout=f)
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
            summary = _summary(ev, states, args, extra, reason == 'converged',
                               all_commands=reason == 'interrupted')
            ev.close()
        t_stop = time.monotonic()
        codes = graph.stop(procs, settle_s=1.0 if reason == 'interrupted' else 0.0)
        log.debug(f'nodes stopped in {time.monotonic() - t_stop:.2f} s')
        if rec is not None:  # after the nodes, so the controller's final zero is recorded
            from . import replay
            replay.stop_recorder(rec)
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
