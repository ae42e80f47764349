"""The end phase's pose observer: the base pose from H, predicted between frames with the
commands in force (eq. 2) and corrected by each frame's H.

Under ``n_x = 0`` (eq. 9) H gives the whole planar pose of the CAMERA in the target camera's
frame, ``(x, z) n_z / d_pi`` and ``phi`` (:func:`core.models.pose_from_homography`), scaled to
metres by the plane distance in use. Only the base is a unicycle (a camera off the axle also
moves sideways, ``l w``), so the observer's state is the BASE pose in the goal-base frame
(origin at the goal base pose ``(s, -l)``, heading 0; :func:`core.controllers.
camera_to_goal_base`): it predicts with eq. 2 and is corrected by H's camera pose converted
to it. The conversion is in metres (``l``, ``s``), so H's position is in metres of the plane
distance in use, and a new distance rescales the camera's position, not the base's
(:meth:`PoseObserver.rescale`).

No ground truth enters: the prediction integrates the commands the controller itself sent.
"""
from __future__ import annotations

import math
from typing import Optional

from ..controllers import (NO_OFFSET, ControllerConfig, Measurement, Offset,
                           camera_to_goal_base, goal_base_to_camera)
from ..frames import wrap_angle
from ..models import pose_from_homography
from ..timeline import MAX_PREDICT_S, CommandTimeline, noise_gain_for

Pose = tuple[float, float, float]


def unicycle(pose: Pose, v: float, w: float, dt: float) -> Pose:
    """One Euler step of eq. 2 (the observer's prediction, as it always was)."""
    x, z, phi = pose
    return (x - math.sin(phi) * v * dt, z + math.cos(phi) * v * dt, phi + w * dt)


class PoseObserver:
    """``pose``: the observed base pose ``(x, z, phi)`` in the goal-base frame (m, m, rad),
    None before the first valid H; ``t``: the stamp of the last frame it was brought to;
    ``lead_pose``: the pose carried on to when the next command acts (:meth:`lead`), None
    in lockstep. ``offset``: the camera centre's ``(forward_m, left_m)`` on the base."""

    def __init__(self, config: ControllerConfig, offset: Offset = NO_OFFSET) -> None:
        self.cfg = config
        self.offset = offset
        self.pose: Optional[Pose] = None
        self.t: Optional[float] = None
        self.lead_pose: Optional[Pose] = None

    @property
    def current(self) -> Optional[Pose]:
        """The pose the law and the verdict act on: the lead where there is one."""
        return self.lead_pose if self.lead_pose is not None else self.pose

    def predict(self, t: float, v: float, w: float, timeline: Optional[CommandTimeline] = None
                ) -> tuple[float, list[tuple[float, float, float, float]]]:
        """Carry the pose to the frame at ``t`` with the command in force (eq. 2).

        ``timeline``: the commands with the times they act (``core.timeline``), where a
        command acts later than its frame's stamp (a robot's clock). The prediction then
        integrates each command from its own act time, not the last one over the whole frame
        interval. Without it, ``(v, w)`` is in force since the last frame (lockstep). Frames
        more than ``MAX_PREDICT_S`` apart are not bridged.

        Returns the frame interval (NaN at the first frame) and the motion, one
        ``(t_end, v, phi, w)`` per piece with the heading reached at its end (NaN without a
        pose), for the plane distance's dead reckoning (:meth:`PlaneScale.predict`).
        """
        self.lead_pose = None
        frame_dt = t - self.t if self.t is not None else math.nan
        bridged = self.t is not None and 0.0 < frame_dt <= MAX_PREDICT_S
        motion = []
        if timeline is None:
            if bridged and self.pose is not None:
                self.pose = unicycle(self.pose, v, w, frame_dt)
            motion.append((t, v, self.pose[2] if self.pose is not None else math.nan, w))
        else:
            pieces = timeline.pieces(self.t, t) if bridged else [(t, 0.0, v, w)]
            for t_end, dt, vi, wi in pieces:
                if bridged and self.pose is not None:
                    self.pose = unicycle(self.pose, vi, wi, dt)
                motion.append((t_end, vi, self.pose[2] if self.pose is not None else math.nan,
                               wi))
        self.t = t
        return frame_dt, motion

    def measure(self, m: Measurement, structure: bool, alpha: float, d: float, fade_m: float
                ) -> Pose:
        """This frame's CAMERA pose from H (in the target camera's frame, metres of the plane
        distance ``d``, read with the focal length ``alpha``), the heading taken where it is
        best measured.

        H's own heading (``h31``, the perspective term) is its weakest element, and the lateral
        position inherits its error times ``d_pi`` (``x n_z / d_pi = h13 / alpha - sin phi``:
        1 deg is 14 cm at 8 m). So the heading comes instead from
        - the epipoles, ``phi = atan(e_cx / alpha) - atan(e_tx / alpha)`` (eq. 3), while F is
          valid, the scene has ``structure`` off the plane (F explains clearly more matches
          than H), and the goal is beyond ``pose_phi_epipoles_m`` (blended in over one more
          such distance; nearer, the short baseline makes the epipoles unstable, as the paper
          says);
        - ``h13`` near the goal (``pose_phi_h13``): there ``h13 = alpha (sin phi + (x cos phi +
          z sin phi) / (d_pi / n_z))`` is mostly rotation, the small translation term taken from
          the observer; weight ``e0^2 / (e^2 + e0^2)`` with ``e0`` the fade distance
          ``fade_m``.
        Both sources are better conditioned than ``h31`` where they are used, so the lateral
        position inherits a smaller heading error (docs/results.md: the synthetic sweep).

        The distances above are the camera's from the target camera, and the translation term
        of ``h13`` is the camera's position, so the observer's base pose is converted back to
        the camera's for it (:func:`core.controllers.goal_base_to_camera`).
        """
        c = self.cfg
        a = alpha
        x, z, phi = pose_from_homography(m.H, a, d)
        if c.pose_phi_epipoles_m > 0 and m.f_valid and structure:
            wgt = min(max(math.hypot(x, z) / c.pose_phi_epipoles_m - 1.0, 0.0), 1.0)
            if wgt > 0:
                phi += wgt * wrap_angle(math.atan(m.e_cx / a) - math.atan(m.e_tx / a) - phi)
        if c.pose_phi_h13 and self.pose is not None:
            ox, oz, op = goal_base_to_camera(self.pose, self.offset)
            e2, e02 = ox * ox + oz * oz, fade_m ** 2
            s13 = m.h13 / a - (ox * math.cos(op) + oz * math.sin(op)) / d
            phi += e02 / (e2 + e02) * wrap_angle(math.asin(min(max(s13, -1.0), 1.0)) - phi)
        return pose_from_homography(m.H, a, d, phi=phi)

    def rescale(self, k: float) -> None:
        """A new plane distance, ``k`` times the old: the camera's position scales, the
        camera's offset on the base does not."""
        if self.pose is not None:
            cx, cz, cp = goal_base_to_camera(self.pose, self.offset)
            self.pose = camera_to_goal_base((cx * k, cz * k, cp), self.offset)

    def correct(self, camera_pose: Pose, frame_dt: float) -> None:
        """The correction by this frame's camera pose from H (:meth:`measure`), converted to
        the base's: the first one is taken as it is.

        The correction gains (``pose_filter_xz``, ``pose_filter_phi``) average the per-frame
        noise of the pose from H (a few cm laterally at sigma = 1 px) without lagging behind
        the motion. They are per 10 Hz frame; at another rate they keep the balance between
        the per-frame noise of H's pose and the drift of the prediction per second
        (:func:`core.timeline.noise_gain_for`), not the decay per second (``gain_for``),
        which at 0.75 Hz took 75 % of one frame's H pose.
        """
        c = self.cfg
        meas = camera_to_goal_base(camera_pose, self.offset)
        if self.pose is None:
            self.pose = meas
            return
        x, z, phi = self.pose
        dphi = wrap_angle(meas[2] - phi)
        kx = noise_gain_for(c.pose_filter_xz, frame_dt)
        kp = noise_gain_for(c.pose_filter_phi, frame_dt)
        self.pose = (x + kx * (meas[0] - x), z + kx * (meas[1] - z), phi + kp * dphi)

    def lead(self, t: float, now: float, timeline: CommandTimeline) -> None:
        """The observed pose carried from the frame's stamp ``t`` to ``now``, when the next
        command acts, with the commands already sent (``timeline``): the law and the verdict
        act on it. On a robot that is the camera's delay plus the pipeline's compute; at
        200 ms the robot otherwise drove on a pose 200 ms old and stopped 6 cm off."""
        self.lead_pose = None
        if self.pose is None or not 0.0 < now - t <= MAX_PREDICT_S:
            return
        pose = self.pose
        for _, dt, v, w in timeline.pieces(t, now):
            pose = unicycle(pose, v, w, dt)
        self.lead_pose = pose
