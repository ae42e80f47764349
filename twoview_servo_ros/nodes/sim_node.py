"""``p3dx_sim``: the PyBullet P3-DX world as a ROS 2 node (camera, clock, ground truth).

Publishes ``camera/image_raw`` (rgb8) and ``camera/camera_info`` (intrinsics, distortion_model
and d that match the renders exactly), ``/clock`` (simulated time; the other nodes run with
``use_sim_time``) and ``odom`` (nav_msgs/Odometry, GROUND TRUTH of base_link in the ROS world
frame ``odom`` with the target base pose at the origin: for evaluation only, never an input of
the controller). Subscribes ``cmd_vel``
(Twist: ``linear.x`` = v, ``angular.z`` = w). Services (std_srvs/Trigger): ``reset_to_start``
puts the robot at the start pose (``start_x``, ``start_z``, ``start_phi_deg``, paper frame),
``go_to_target`` at the target pose (0, 0, 0); both zero the command and answer with the
simulated time (``sim_time_s`` in the JSON message of ``layouts.trigger_message``) so a caller
can wait for the first frame taken after the move. After a move the
robot is HELD at rest: the clock advances and frames are published but the physics is not
stepped until the first nonzero cmd_vel. A robot at rest with a zero command stays at rest
anyway; holding it also removes the contact solver's slow creep, so the time a caller takes
between the move and the start of the servo does not change the trajectory.

The simulated robot is a real one's (``sim.world``): the camera sits where the ``mount.*``
section says (the same section the estimator and controller read, so one params file describes
one robot), its lens distorts as ``camera.distortion_model`` / ``camera.d`` say, and the base
lags (``base.time_constant_s``) and slips (``base.slip_sigma``, seeded by ``seed``). The
defaults are the paper's ideal camera on the axle and an ideal base. They are read once, when
the node starts.

Real-time mode: a wall timer steps the physics by one camera period and publishes a frame.

Lockstep mode (``lockstep: true``): after publishing frame k the simulation waits; it steps
(one camera period, with the newest command) as soon as a cmd_vel arrives after frame k was
published, or, after ``lockstep_timeout_s`` of wall time, with the last command received.
With one frame in flight through matcher -> estimator -> controller this gives the same
trajectory for the same seeds however fast the machine is.
"""
from __future__ import annotations

import math
import time
from collections import deque
from typing import Any, Optional

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from ..core import schema
from ..core.frames import Pose2D
from ..core.lens import Lens
from ..wire.layouts import trigger_message
from ..sim.image_profiles import apply_profile, frame_rng, get_profile
from ..sim.world import CameraSpec, P3DXWorld
from . import conversions as conv
from .common import (Diagnostics, SectionParams, declare_node_params, latest_only_qos,
                     run_node, steady_clock)

POLL_S = 0.01
ODOM_FRAME = 'odom'
BASE_FRAME = conv.BASE_FRAME
CAMERA_FRAME = 'camera_optical_frame'


class SimNode(Node):
    """Thin shell over ``sim.world.P3DXWorld``."""

    def __init__(self, **kwargs) -> None:
        super().__init__('p3dx_sim', **kwargs)
        # all read once: a later set changes the parameter, not the built world
        own = declare_node_params(self, schema.SIM)
        scene = str(own['scene'])
        seed = int(own['seed'])
        self.camera_rate_hz = float(own['camera_rate_hz'])
        physics_hz = float(own['physics_hz'])
        # the true camera's pose on the base
        self.mount_params = SectionParams(self, ['mount'])
        spec = CameraSpec.with_rig(
            self.mount_params.configs()['mount'], self._lens(own),
            width=int(own['camera.width']), height=int(own['camera.height']),
            hfov_deg=float(own['camera.hfov_deg']))
        time_constant_s = float(own['base.time_constant_s'])
        slip_sigma = float(own['base.slip_sigma'])
        self.start_pose = Pose2D(float(own['start_x']), float(own['start_z']),
                                 math.radians(float(own['start_phi_deg'])))
        self.lockstep = bool(own['lockstep'])
        self.lockstep_timeout_s = float(own['lockstep_timeout_s'])
        self.latency_s = float(own['camera_latency_s'])
        use_egl = bool(own['use_egl'])
        self.profile = get_profile(str(own['image_profile']))
        self.seed = seed
        self.phase = 'homing'  # 'target' from go_to_target until reset_to_start
        if not (self.camera_rate_hz > 0 and math.isfinite(self.camera_rate_hz)):
            raise ValueError(f'camera_rate_hz must be positive, got {self.camera_rate_hz}')
        self.period = 1.0 / self.camera_rate_hz
        self.world = P3DXWorld(scene, seed, spec, physics_hz, use_egl=use_egl,
                               time_constant_s=time_constant_s, slip_sigma=slip_sigma,
                               slip_seed=seed)
        self.camera = self.world.camera_model()
        self.lens = self.world.lens()
        self.world.reset(self.start_pose)
        self.diag = Diagnostics(self)

        self.cmd = (0.0, 0.0)
        self.hold = False
        self.held_frames = 0  # camera periods spent held (the world's own clock stops then)
        # camera_latency_s: frames exposed, not yet published: (publish at, exposed at,
        # image), world time; and the world time of the next exposure
        self.in_flight: deque = deque()
        self.next_exposure = self.world.sim_time + self.period
        self.cmd_count = 0
        self.awaiting = False
        self.published_at = 0.0
        self.frames = 0

        self.image_pub = self.create_publisher(Image, 'camera/image_raw', latest_only_qos())
        self.info_pub = self.create_publisher(CameraInfo, 'camera/camera_info',
                                              latest_only_qos())
        self.clock_pub = self.create_publisher(Clock, '/clock', QoSProfile(depth=10))
        self.odom_pub = self.create_publisher(Odometry, 'odom', 10)
        self.create_subscription(Twist, 'cmd_vel', self._on_cmd, 10)
        self.create_service(Trigger, 'reset_to_start', self._on_reset)
        self.create_service(Trigger, 'go_to_target', self._on_target)
        wall = steady_clock()
        if self.lockstep:
            self.create_timer(POLL_S, self._lockstep_poll, clock=wall)
        else:
            self.create_timer(self.period, self._advance, clock=wall)
        self.diag.set_state(Diagnostics.OK, f'{scene} scene, seed {seed}, '
                            f'{"lockstep" if self.lockstep else "real time"}')

    @staticmethod
    def _lens(own: dict) -> Lens:
        """The simulated lens from ``camera.distortion_model`` and ``camera.d`` (all zero:
        none); a bad model or coefficient count is a ValueError naming them."""
        return Lens.from_camera_info(str(own['camera.distortion_model']),
                                     [float(v) for v in own['camera.d']])

    # -- stepping ---------------------------------------------------------------------------
    def _advance(self) -> None:
        """Apply the newest command until the next frame is published, then publish it.

        Without ``camera_latency_s`` that is one camera period. With it, frame k is exposed
        at k periods (rendered then, stamped then) and published ``camera_latency_s`` later,
        the world moving on meanwhile: the command that answers it acts that much after the
        exposure, as on a robot. A latency longer than a period leaves several frames in
        flight, each published in turn. While the robot is held at rest no time passes.
        """
        self.world.set_command(*self.cmd)
        if self.hold and self.cmd == (0.0, 0.0):
            self.held_frames += 1
            self.in_flight.clear()
            self.publish_frame()
            return
        if self.hold:  # released: exposures start again from now
            self.hold = False
            self.next_exposure = self.world.sim_time + self.period
        if self.latency_s <= 0.0:
            self.world.step(self.period)
            self.publish_frame()
            return
        while True:
            t_pub = self.in_flight[0][0] if self.in_flight else math.inf
            t_next = min(self.next_exposure, t_pub)
            self.world.step(max(t_next - self.world.sim_time, 0.0))
            if t_pub <= self.next_exposure:
                _, t_img, img = self.in_flight.popleft()
                self.publish_frame((t_img + self.held_frames * self.period, img))
                return
            self.in_flight.append((self.next_exposure + self.latency_s, self.next_exposure,
                                   (self._frame(), self.world.pose(), self.world.twist())))
            self.next_exposure += self.period

    @property
    def sim_time(self) -> float:
        """Seconds on /clock: the world's physics time plus the time spent held."""
        return self.world.sim_time + self.held_frames * self.period

    def _frame(self) -> Any:
        return apply_profile(self.world.render(), self.profile,
                             frame_rng(self.seed, self.frames), self.phase)

    def publish_frame(self, exposed: Optional[tuple[float, Any]] = None) -> None:
        """/clock, odom and the frame: the one rendered now, or ``exposed`` (its exposure
        time, and the image, pose and twist of then) taken earlier, all stamped then: odom is
        the ground truth at the frame's stamp, as the evaluator pairs them."""
        t = self.sim_time
        stamp = conv.sec_to_stamp(t)
        self.clock_pub.publish(Clock(clock=stamp))
        if exposed is None:
            t_img, rgb = t, self._frame()
            self._publish_odom(stamp)
        else:
            t_img, (rgb, pose, twist) = exposed
            self._publish_odom(conv.sec_to_stamp(t_img), pose, twist)
        header = Header(frame_id=CAMERA_FRAME, stamp=conv.sec_to_stamp(t_img))
        self.image_pub.publish(conv.array_to_image_msg(rgb, 'rgb8', header))
        self.info_pub.publish(conv.camera_to_camera_info(self.camera, header, lens=self.lens))
        self.frames += 1
        self.awaiting = self.lockstep
        self.published_at = time.monotonic()
        self.diag.set_value('sim_time', f'{t:.3f}')
        self.diag.set_value('frames', self.frames)

    def _publish_odom(self, stamp, pose: Optional[Pose2D] = None,
                      twist: Optional[tuple[float, float]] = None) -> None:
        v, w = twist if twist is not None else self.world.twist()
        self.odom_pub.publish(conv.odometry_to_msg(
            pose if pose is not None else self.world.pose(), v, w,
            Header(frame_id=ODOM_FRAME, stamp=stamp), BASE_FRAME))

    def _on_cmd(self, msg: Twist) -> None:
        v, w = conv.twist_from_msg(msg)
        if not (math.isfinite(v) and math.isfinite(w)):
            self.diag.count('rejected_cmd_vel')
            self.get_logger().error(f'non-finite cmd_vel ({v}, {w}) ignored',
                                    throttle_duration_sec=2.0)
            return
        self.cmd = (v, w)
        self.cmd_count += 1
        if self.awaiting:
            self._advance()
        elif self.lockstep:
            self.diag.count('cmd_vel_between_frames')  # more than one answer to a frame

    def _lockstep_poll(self) -> None:
        if self.frames == 0:
            self._advance()  # the first frame
        elif self.awaiting and time.monotonic() - self.published_at > self.lockstep_timeout_s:
            self.diag.count('lockstep_timeouts')
            self.get_logger().warn(f'lockstep: no cmd_vel within {self.lockstep_timeout_s:g} s '
                                   'of the last frame; stepping with the last command',
                                   throttle_duration_sec=5.0)
            self._advance()

    # -- services ---------------------------------------------------------------------------
    def _teleport(self, pose: Pose2D, what: str, phase: str, response: Trigger.Response
                  ) -> Trigger.Response:
        self.world.reset(pose)
        self.in_flight.clear()  # frames of the old place are never published
        self.phase = phase
        self.cmd = (0.0, 0.0)
        self.hold = True
        response.success = True
        # frames published after this simulated time show the new pose
        text = f'{what} at sim time {self.sim_time:.9f}'
        response.message = trigger_message(text, sim_time_s=self.sim_time)
        self.get_logger().info(text)
        return response

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        return self._teleport(self.start_pose, 'reset to start', 'homing', response)

    def _on_target(self, request: Trigger.Request, response: Trigger.Response
                   ) -> Trigger.Response:
        return self._teleport(Pose2D(0.0, 0.0, 0.0), 'at target', 'target', response)

    def destroy_node(self) -> None:
        self.get_logger().info(f'{self.frames} frames, {self.cmd_count} cmd_vel, counters '
                               f'{self.diag.counters}')
        try:
            self.world.close()
        finally:
            super().destroy_node()


def main(args: Optional[list[str]] = None) -> int:
    return run_node(SimNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
