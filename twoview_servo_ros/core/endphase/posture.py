"""The end phase's posture law on the observed pose, and its re-approach from beside the goal.

In the goal-base frame the distance ``e``, the bearing ``theta`` of the goal seen from the
robot and ``a = theta - phi`` obey ``de/dt = -v cos a``, ``da/dt = -w + v sin a / e``,
``dtheta/dt = v sin a / e``; the law of Aicardi et al. (1995),

    v = gamma e cos a,   w = k a + gamma (cos a sin a / a) (a + h theta),

drives all three to zero (V = e^2/2 + (a^2 + h theta^2)/2 decreases), backing up when the
goal is behind. Unlike Table 1's law it needs no time-indexed h13 goal from psi(t), which is
noise near the target (psi = -atan(x / z) with x, z -> 0); h13 -> 0, h33 -> 1 alone leaves a
one-parameter family of poses. An error in the plane distance only rescales e, so it changes
the speed, not the goal.
"""
from __future__ import annotations

import math
from typing import Optional

from ..controllers import ControllerConfig
from ..frames import wrap_angle
from .verdict import Pose, PoseVerdict

# The re-approach (PostureLaw.update_via): the back-off ends within this fraction of its
# distance from the point behind the goal (the rest of the way the law would close slowly,
# v = gamma e), or after this many time constants 1 / pose_gamma of the law.
REAPPROACH_REACHED = 0.3
REAPPROACH_TIMEOUT_GAINS = 4.0


class PostureLaw:
    """(v, w) of Aicardi's law for a pose, forward or reversing, with the via point of the
    re-approach.

    ``via_m``: while backing off to re-approach, the distance behind the goal of the point the
    law drives to instead (None while the goal is); ``reapproaches``: the back-offs so far.
    ``verdict``: the tolerances the re-approach reads "parked outside them" from, the
    verdict's own (:class:`core.endphase.verdict.PoseVerdict`).
    """

    def __init__(self, config: ControllerConfig, verdict: PoseVerdict) -> None:
        self.cfg = config
        self.verdict = verdict
        self._reverse = False
        self.via_m: Optional[float] = None
        self._via_since: Optional[float] = None
        self._parked_since: Optional[float] = None
        self.reapproaches = 0

    def command(self, pose: Pose, fade_m: float) -> tuple[float, float, dict]:
        """(v, w, info) of the law at the base pose ``pose`` (goal-base frame), ``fade_m``
        the distance within which the goal's bearing fades (``core.endphase.plane``).

        With the goal behind the robot (past it, or backed away from), the law runs on the
        reversed robot: heading phi + pi, goal heading pi, i.e. the pose (-x, -z, phi) in the
        goal frame turned by pi, with v reversed; a hysteresis on the goal's side keeps the
        direction from chattering.
        """
        x, z, phi = pose
        if self.via_m is not None:  # backing off to re-approach (update_via)
            z += self.via_m
        along = -(x * -math.sin(phi) + z * math.cos(phi))  # goal's distance along the heading
        e = math.hypot(x, z)
        lim = 0.2 * e
        if self._reverse and along > lim:
            self._reverse = False
        elif not self._reverse and along < -lim:
            self._reverse = True
        if self._reverse:
            v, w, info = self._aicardi(-x, -z, phi, fade_m)
            return -v, w, {**info, 'reverse': True}
        v, w, info = self._aicardi(x, z, phi, fade_m)
        return v, w, {**info, 'reverse': False}

    def _aicardi(self, x: float, z: float, phi: float, fade_m: float
                 ) -> tuple[float, float, dict]:
        c = self.cfg
        e = math.hypot(x, z)
        # unicycle frame: X = z (forward), Y = -x (left), heading phi; goal at the origin
        theta = math.atan2(x, -z) if e > 0 else 0.0  # bearing of the goal from the robot
        a = wrap_angle(theta - phi)
        # v = gamma e cos(a) is the goal's distance along the heading: well conditioned at
        # any e. The bearing is not: near the goal it is mostly noise, and a lateral residual
        # there asks for a heading the robot cannot use (the goal beside it), so the steering
        # fades it out (theta -> s theta): 'quartic' smoothly over about e0 (fade_m), 'hold'
        # between 2 e0 and e0, holding the heading inside while v closes the
        # distance along it (the rendered scene, whose H pose is noisier, needs the latter).
        # (Within the hysteresis band of the direction the goal can be up to ~100 deg off the
        # heading; the faded bearing is taken on the line through the goal, in (-pi/2, pi/2],
        # so that a direction flip near the goal does not swing the steering by pi s.)
        e0 = fade_m
        if c.pose_fade == 'hold':  # 0 within e0, 1 beyond twice that
            r = min(max(e / e0 - 1.0, 0.0), 1.0)
            sw = r * r * (3.0 - 2.0 * r)
        else:  # 'quartic': (e^2 / (e^2 + e0^2))^2
            sw = (e * e / (e * e + e0 * e0)) ** 2
        th_line = theta - math.pi if theta > math.pi / 2 else (
            theta + math.pi if theta <= -math.pi / 2 else theta)
        # The line's sign is undefined with the goal beside the robot (th_line -> +-pi/2):
        # a robot parked with a lateral residual, its camera swinging ahead of and behind the
        # goal as it turns, would flip th_s by pi sw and hunt in heading. Near the goal (sw
        # small) the bearing is weighted by cos^2 th_line, which vanishes there; far away
        # (sw -> 1) it is unchanged.
        side = 1.0 - (1.0 - math.cos(th_line) ** 2) * (1.0 - sw)
        th_s = sw * side * th_line
        a_s = wrap_angle(th_s - phi)
        sinc = math.sin(a_s) / a_s if abs(a_s) > 1e-9 else 1.0
        v = c.pose_gamma * e * math.cos(a)
        w = c.pose_k * a_s + c.pose_gamma * math.cos(a_s) * sinc * (a_s + c.pose_h * th_s)
        return v, w, {'e': e, 'a': a, 'theta': theta}

    def update_via(self, t: float, pose: Optional[Pose], fade_m: float) -> None:
        """Back off and re-approach when parked beside the goal (``reapproach_*``), once a
        frame, on the observed pose at the frame's stamp.

        Inside the fade zone the posture law no longer steers toward the goal's bearing
        (:meth:`command`), so a lateral residual left there stays: the law closes the
        distance along the heading and stops beside the goal, the direction a nonholonomic
        base cannot move. Parked so (the goal's distance along the heading closed to half
        the position tolerance, within two fade distances, outside the tolerances: the
        verdict's :meth:`~core.endphase.verdict.PoseVerdict.outside`) for
        ``reapproach_after_s``, the law's goal becomes the point ``reapproach_e0`` fade
        distances straight behind the goal (the goal heading): the robot backs to it, where
        the goal's bearing is well measured again, and once within ``REAPPROACH_REACHED`` of
        that distance from it (or after ``REAPPROACH_TIMEOUT_GAINS / pose_gamma`` seconds)
        drives at the goal anew, with the lateral residual now a bearing the law corrects.
        At most ``reapproach_max`` times a run. The verdict is on the goal throughout.
        """
        c = self.cfg
        if c.reapproach_e0 <= 0 or pose is None:
            return
        x, z, phi = pose
        if self.via_m is not None:
            b = self.via_m
            if (math.hypot(x, z + b) < REAPPROACH_REACHED * b
                    or t - self._via_since > REAPPROACH_TIMEOUT_GAINS / c.pose_gamma):
                self.via_m = self._via_since = self._parked_since = None
            return
        e = math.hypot(x, z)
        along = x * math.sin(phi) - z * math.cos(phi)  # the goal's distance along the heading
        if (self.verdict.outside(pose) and e < 2.0 * fade_m
                and abs(along) < 0.5 * c.converge_pose_m
                and self.reapproaches < c.reapproach_max):
            if self._parked_since is None:
                self._parked_since = t
            elif t - self._parked_since >= c.reapproach_after_s:
                self.via_m = c.reapproach_e0 * fade_m
                self._via_since = t
                self.reapproaches += 1
        else:
            self._parked_since = None
