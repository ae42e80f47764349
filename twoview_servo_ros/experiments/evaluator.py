"""The evaluator of ``twoview-servo sim``: a ROS node in this process beside the node graph.

``ServoClient`` calls the servo's Trigger services and hears its ``servo/state``; that is all
the teach step needs (:func:`teach_and_place`: teach by showing at the target pose, then
place the robot at the start and start the servo), and ``processes.sim_teach`` runs it alone
under sim.launch.py. ``Evaluator`` records, besides, what the run is judged by: ``cmd_vel``,
``odom`` (ground truth, EVALUATION ONLY: the controller never sees it), ``/clock`` (the
latency from a frame's tick to the command answering it) and ``two_view/geometry`` (the
model's health, for the plot); with ``keep_images`` it keeps the recent camera frames, so
that the taught one can be published again after a fault (``experiments.fault``).

Each client has its own rclpy context, and leaves the signals to the caller
(``processes.stopping``): a Ctrl-C lands between callbacks, never inside one. rclpy is
imported when a client is made, not with this module.
"""
from __future__ import annotations

import logging
import math
import time
from typing import Any, Optional

from ..core.frames import Pose2D
from ..processes import stopping
from ..wire.layouts import parse_trigger_message

log = logging.getLogger('twoview_servo_ros.sim')  # the run's own lines, as sim_run's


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
