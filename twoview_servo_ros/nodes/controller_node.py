"""``switching_controller``: two-view geometry -> cmd_vel, by the switching law of section 5.

Inputs (the honesty rule): ``two_view/geometry`` and ``camera/camera_info`` (for alpha_x only,
the ``camera.alpha_x`` parameter until it arrives). Never odom or any ground truth.
Outputs: ``cmd_vel`` (Twist, or TwistStamped when ``use_stamped``) and ``servo/state``
(the servo-state layout of ``wire.layouts``, its current version: with the plane distance and
the focal length the end phase has learnt, for a user tuning ``controller.d_over_nz`` and
``camera.alpha_x``), one of each per geometry message.

- Servo time is the geometry's source stamp (the image stamp, seconds), so a lockstep
  simulation is deterministic; ``t_servo`` in servo/state is that time minus the stamp of the
  first valid geometry after ``start``.
- The per-frame step is ``core.servo.ServoLoop`` (shared with ``twoview-servo replay``):
  saturation bounds speed and acceleration over dt = the time between the source stamps of
  consecutive frames, not the node clock (rclpy takes /clock best-effort, and one late or
  lost tick would change dt and so the trajectory). After a watchdog or stop zero the next
  command ramps up from zero.
- Idle until the ``start`` service (std_srvs/Trigger) or ``autostart``; ``stop`` halts. While
  idle or stopped every geometry is answered with a zero command.
- Converged: zero velocity and one "converged" log line.
- No valid model (the target out of view, too few matches, degenerate geometry): zero
  velocity on that very frame; servo/state has delta = -1, phase ``stopped`` and the reason
  in its ``reason:`` label, the diagnostics state turns WARN with the same reason, and the
  servo resumes (ramping up from zero) at the next frame with a valid model.
- Watchdog: no geometry for ``watchdog_timeout_s`` (node clock; three frame periods where the
  camera is slower) -> zero velocity, a warning
  and the diagnostics state say why. When geometry returns the servo resumes ON THE SERVO
  CLOCK: the desired trajectories are functions of the image stamps, so the time spent
  without images is not replayed; the trajectories simply continue from the new stamp.
- ``destroy_node`` publishes a zero velocity before the publishers go away.
- ``servo/pose`` (geometry_msgs/PoseStamped): the controller's own estimate of the robot
  pose, from the images only (the pose law's observer), in the frame ``target`` (REP 103 at
  the target pose: X along the target camera's optical axis, Y to its left, yaw about Z),
  stamped with the image stamp, one per frame that has an estimate. ``servo/goal``
  (PoseStamped, latched): the goal, the origin of ``target``. In the simulator ``target``
  coincides with ``odom`` (the target pose is odom's origin), so both show side by side.
"""
from __future__ import annotations

from collections import deque
from typing import Any, Optional

import numpy as np
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo
from std_msgs.msg import Float64MultiArray, Header
from std_srvs.srv import Trigger

from ..core import params, schema
from ..core.p3dx import VelocityLimits
from ..core.servo import ServoLoop
from ..core.timeline import MAX_PREDICT_S
from ..wire.layouts import trigger_message
from . import conversions as conv
from .common import (LOG_THROTTLE_S, Diagnostics, SectionParams, declare_node_params,
                     latest_only_qos, run_node, steady_clock, transient_local_qos)
# How long the final zero cmd_vel waits, at shutdown, for every subscriber to acknowledge it.
FINAL_ZERO_ACK_S = 1.0


class ControllerNode(Node):
    """Thin shell over ``core.servo.ServoLoop``."""

    def __init__(self, **kwargs) -> None:
        super().__init__('switching_controller', **kwargs)
        self.params = SectionParams(self, ['controller', 'policy', 'mount'],
                                    on_change=self._on_params)
        own = declare_node_params(self, schema.CONTROLLER)
        self.alpha_x = float(own['camera.alpha_x'])  # until camera_info arrives
        self.use_stamped = bool(own['use_stamped'])
        self.autostart = bool(own['autostart'])
        self.watchdog_timeout_s = float(own['watchdog_timeout_s'])
        self.control_rate_hz = float(own['control_rate_hz'])
        self.limits = VelocityLimits(**{name: float(own[f'limits.{name}'])
                                        for name in ('v_max', 'w_max', 'a_max', 'alpha_max')})
        self.alpha_from_info = False
        self.camera_error = ''  # why the last camera_info was refused ('' when usable)
        self.clock_warned = False
        self.geometry_periods: deque = deque(maxlen=20)  # s between geometries (watchdog)
        self.diag = Diagnostics(self)
        cfg = self.params.configs()
        self.loop = ServoLoop(cfg['controller'], cfg['policy'], self.alpha_x, self.limits,
                              offset=cfg['mount'].offset)
        self.converged_logged = False
        self.prev_cmd = (0.0, 0.0)
        self.prev_cmd_time: Optional[int] = None  # node clock, ns (for the watchdog)
        self.last_geometry_time: Optional[int] = None
        self.stale = False
        self.model_lost = False  # the last frame had no valid model (robot stopped)

        self.cmd_pub = self.create_publisher(TwistStamped if self.use_stamped else Twist,
                                             'cmd_vel', 10)
        self.state_pub = self.create_publisher(Float64MultiArray, 'servo/state', 10)
        self.pose_pub = self.create_publisher(PoseStamped, 'servo/pose', 10)
        self.goal_pub = self.create_publisher(PoseStamped, 'servo/goal', transient_local_qos())
        self.goal_pub.publish(conv.pose_to_msg((0.0, 0.0, 0.0),
                                               Header(frame_id=conv.TARGET_FRAME)))
        self.create_subscription(Float64MultiArray, 'two_view/geometry', self._on_geometry,
                                 latest_only_qos())
        self.create_subscription(CameraInfo, 'camera/camera_info', self._on_info,
                                 latest_only_qos())
        self.create_service(Trigger, 'start', self._on_start)
        self.create_service(Trigger, 'stop', self._on_stop)
        period = max(self.watchdog_timeout_s / 5.0, 0.01)
        self.create_timer(period, self._watchdog)  # node clock: sim time under use_sim_time
        self.create_timer(1.0, self._publish_diag_values, clock=steady_clock())
        if self.control_rate_hz > 0.0:
            self.create_timer(1.0 / self.control_rate_hz, self._tick)
        if self.autostart:
            self._start()
        else:
            self.diag.set_state(Diagnostics.OK, 'idle: waiting for the start service')

    # -- configuration ----------------------------------------------------------------------
    @property
    def started(self) -> bool:
        return self.loop.started

    def _on_params(self, flat: dict) -> None:
        cfg = params.configs_from_flat(flat)
        self.loop.reconfigure(cfg['controller'], cfg['policy'], offset=cfg['mount'].offset)
        self.get_logger().info('parameters changed: controller rebuilt')

    def _on_info(self, msg: CameraInfo) -> None:
        cam = self.diag.decode(conv.camera_info_to_camera, msg, 'camera_info')
        if cam is None:
            return
        try:
            conv.camera_info_to_lens(msg)
        except ValueError as exc:  # the estimator refuses it too: no geometry will come
            self._refuse_camera(f'camera_info: {exc}')
            return
        if self.camera_error:
            self.camera_error = ''
            self.get_logger().info('camera_info usable again: the start service may start')
            self.diag.set_state(Diagnostics.OK, 'idle: waiting for the start service')
        alpha = cam.alpha_x
        if alpha != self.alpha_x or not self.alpha_from_info:
            self.alpha_x, self.alpha_from_info = alpha, True
            self.get_logger().info(f'alpha_x = {alpha:.3f} px from camera_info')
            self.loop.set_alpha(alpha)  # never changes the gains of a running servo

    def _refuse_camera(self, why: str) -> None:
        """A camera that cannot be used: zero now, the run ends ``bad_camera``, and the
        start service refuses until a usable camera_info arrives."""
        first = why != self.camera_error
        self.camera_error = why
        self.diag.count('rejected_camera_info')
        if not first:
            return
        self.get_logger().error(f'camera refused, robot stopped: {why}')
        self.diag.set_state(Diagnostics.ERROR, f'camera refused: {why}')
        was = self.loop.started
        self.loop.abort('bad_camera')
        self.publish_zero()
        if was:
            state = self.loop.state(self.get_clock().now().nanoseconds * 1e-9, None, 0.0, 0.0)
            state['reason'] = why
            self._publish_state(state)

    # -- services ----------------------------------------------------------------------------
    def _start(self) -> None:
        self.loop.start()
        self.converged_logged = False
        self.model_lost = False
        self.diag.set_state(Diagnostics.OK, 'servoing')
        self.get_logger().info('servo started')

    def _on_start(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        if self.camera_error:
            response.success = False
            response.message = trigger_message(f'not started: {self.camera_error}')
            return response
        self._start()
        response.success, response.message = True, trigger_message('servo started')
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        self.loop.stop()
        self.publish_zero()
        self.diag.set_state(Diagnostics.OK, 'stopped by the stop service')
        self.get_logger().info('servo stopped')
        response.success, response.message = True, trigger_message('servo stopped')
        return response

    # -- output ------------------------------------------------------------------------------
    def _publish_cmd(self, v: float, w: float, stamp_msg: Any = None) -> None:
        header = None
        if self.use_stamped:
            header = Header(frame_id='base_link')
            header.stamp = stamp_msg if stamp_msg is not None else self.get_clock().now().to_msg()
        self.cmd_pub.publish(conv.twist_to_msg(v, w, self.use_stamped, header))
        self.prev_cmd = (v, w)
        self.prev_cmd_time = self.get_clock().now().nanoseconds

    def publish_zero(self) -> None:
        self._publish_cmd(0.0, 0.0)
        self.loop.halted()  # not a command of the servo clock: ramp from zero afterwards

    def _publish_state(self, state: dict) -> None:
        self.state_pub.publish(conv.state_to_msg(state))

    # -- the loop ----------------------------------------------------------------------------
    def _on_geometry(self, msg: Float64MultiArray) -> None:
        g = self.diag.decode(conv.geometry_from_msg, msg, 'geometry')
        if g is None:
            return
        now = self.get_clock().now().nanoseconds
        if self.last_geometry_time is not None and now > self.last_geometry_time:
            self.geometry_periods.append((now - self.last_geometry_time) * 1e-9)
        self.last_geometry_time = now
        self.diag.count('geometry')
        if self.stale:
            self.stale = False
            self.get_logger().info('geometry is back: servo resumes on the servo clock')
            self.diag.set_state(Diagnostics.OK, 'servoing' if self.started else 'idle')
        v, w, state, out = self.loop.step(g, self._act_time(g.stamp, now))
        state['reason'] = out.reason if out is not None else 'not started'
        if out is None:  # not started: every frame is answered with a zero
            pass
        elif out.converged:
            if not self.converged_logged:
                self.converged_logged = True
                self.get_logger().info(f'converged at t_servo = {state["t_servo"]:.2f} s')
                self.diag.set_state(Diagnostics.OK, 'converged')
        elif out.delta < 0:
            self.model_lost = True
            self.diag.count('frames_without_model')
            why = f'no valid model, robot stopped: {out.reason}'
            self.get_logger().warn(why, throttle_duration_sec=LOG_THROTTLE_S)
            self.diag.set_state(Diagnostics.WARN, why)
        elif self.model_lost:
            self.model_lost = False
            self.get_logger().info('valid model again: servo resumes')
            self.diag.set_state(Diagnostics.OK, 'servoing')
        self._publish_cmd(v, w, conv.sec_to_stamp(g.stamp))
        self._publish_state(state)
        pose = self.loop.pose_estimate()
        if pose is not None:
            self.pose_pub.publish(conv.pose_to_msg(
                pose, Header(frame_id=conv.TARGET_FRAME, stamp=conv.sec_to_stamp(g.stamp))))

    def _act_time(self, stamp: float, now_ns: int) -> Optional[float]:
        """When this command acts, on the image-stamp clock: now, the image's age being the
        camera's delay and the pipeline's compute (``ServoLoop.step``'s ``now``). None where
        now is not after the stamp (lockstep: the simulated clock stands still while the
        nodes compute) or the two clocks cannot be the same one (more than
        ``MAX_PREDICT_S`` apart, a camera stamping on another clock: logged once)."""
        age = now_ns * 1e-9 - stamp
        if age <= 1e-6:
            return None
        if age > MAX_PREDICT_S:
            if not self.clock_warned:
                self.clock_warned = True
                self.get_logger().warn(
                    f'image stamps are {age:.1f} s behind this node\'s clock: not the same '
                    'clock? The command is computed as if it acted at the stamp')
            return None
        return stamp + age

    def _tick(self) -> None:
        """A command between two frames of a slow camera (``control_rate_hz``): the servo's
        answer to the pose it predicts for now (``ServoLoop.tick``), only while the frames
        come slower than the control rate and the last one is recent."""
        if self.stale or self.camera_error or len(self.geometry_periods) < 3:
            return
        if float(np.median(self.geometry_periods)) < 1.5 / self.control_rate_hz:
            return  # the camera is as fast as the control rate: frames answer themselves
        now = self.get_clock().now().nanoseconds
        if self.prev_cmd_time is not None and \
                (now - self.prev_cmd_time) * 1e-9 < 0.5 / self.control_rate_hz:
            return  # a frame was just answered
        cmd = self.loop.tick(now * 1e-9)
        if cmd is not None:
            self._publish_cmd(*cmd)

    def _watchdog_s(self) -> float:
        """``watchdog_timeout_s``, or three frame periods of the geometry seen so far where
        that is longer: a 0.75 Hz camera's frames are 1.3 s apart, and the robot must not be
        stopped between every two of them."""
        if len(self.geometry_periods) < 3:
            return self.watchdog_timeout_s
        return max(self.watchdog_timeout_s, 3.0 * float(np.median(self.geometry_periods)))

    def _watchdog(self) -> None:
        if self.last_geometry_time is None:
            return  # nothing to guard before the first geometry
        now = self.get_clock().now().nanoseconds
        timeout = self._watchdog_s()
        if (now - self.last_geometry_time) * 1e-9 <= timeout:
            return
        last_zero = self.stale and self.prev_cmd == (0.0, 0.0) and self.prev_cmd_time is not None \
            and (now - self.prev_cmd_time) * 1e-9 < timeout
        if last_zero:
            return  # repeat the zero once per timeout, not at every tick
        if not self.stale:
            self.stale = True
            self.diag.count('watchdog_stops')
            why = (f'no two_view/geometry for {timeout:g} s: '
                   'zero velocity until it returns')
            self.get_logger().warn(why)
            self.diag.set_state(Diagnostics.WARN, why)
        self.publish_zero()

    def _publish_diag_values(self) -> None:
        self.diag.set_value('started', self.started)
        self.diag.set_value('alpha_x', f'{self.alpha_x:.3f}')
        self.diag.set_value('delta', self.loop.ctrl.delta)

    def destroy_node(self) -> None:
        # cmd_vel is reliable, but a reliable writer resends a lost sample only while it
        # exists: destroyed at once, the final zero dropped by a busy socket is never resent
        # and the base keeps its last velocity. Wait (bounded) for every reader to ack it.
        try:
            self.publish_zero()
            if not self.cmd_pub.wait_for_all_acked(Duration(seconds=FINAL_ZERO_ACK_S)):
                self.get_logger().warn(
                    f'the final zero velocity was not acknowledged by every cmd_vel '
                    f'subscriber within {FINAL_ZERO_ACK_S:g} s')
        except Exception as exc:  # the context may already be gone
            self.get_logger().warn(f'could not publish the final zero velocity: {exc}')
        super().destroy_node()


def main(args: Optional[list[str]] = None) -> int:
    return run_node(ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
