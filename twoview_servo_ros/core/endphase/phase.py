"""The pose-based end phase: the homography law as a posture stabiliser on the pose that H
measures, composed of the parts of this package.

- :class:`~core.endphase.observer.PoseObserver`: the base pose from H, predicted between
  frames with the commands sent, corrected by each frame's H;
- :class:`~core.endphase.focal.FocalLengthEstimate`: the focal length H is read with;
- :class:`~core.endphase.plane.PlaneScale`: the plane distance H's position is scaled by,
  learnt from the commanded motion;
- :class:`~core.endphase.posture.PostureLaw`: Aicardi's law on the observed pose, with the
  re-approach via a point behind the goal;
- :class:`~core.endphase.verdict.PoseVerdict`: the tolerances, one predicate for the verdict
  and the re-approach.

Each frame (:meth:`PoseEndPhase.observe`): the observer predicts and the plane distance
dead-reckons the same motion; with a valid H the focal estimate takes the frame, the observer
measures the camera pose with the focal length and distance in use, the plane distance learns
from it (a new distance rescales the observer), and the observer is corrected; then the
posture law decides on the re-approach. Table 1's homography law, which plans the h13/h33
goals reported on servo/state, is not part of it: ``core.switching.SwitchingController`` runs
both side by side.

A camera off the axle (``camera_offset = (l, s)``, ``core.controllers``): H gives the camera's
pose in the target camera's frame; the observer, the law and the verdict are about the base.
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

from ..controllers import (NO_OFFSET, ControllerConfig, Measurement, Offset,
                           camera_to_goal_base, check_offset)
from ..models import pose_from_homography
from ..timeline import CommandTimeline
from ..trajectories import cosine_decay
from .focal import FocalLengthEstimate
from .observer import Pose, PoseObserver
from .plane import PlaneScale
from .posture import PostureLaw
from .verdict import PoseVerdict


class PoseEndPhase:
    """The end phase's law: observe each frame, (v, w) on the observed pose, the verdict's
    measure. Continuity at a switch: an offset on (v, w) fades out over ``pose_blend_s``
    like the offsets of Table 1's trackers (:meth:`align`, :meth:`activate`).

    The parts are built from ``config`` unless given (a test may hand in its own).
    """

    def __init__(self, config: ControllerConfig, alpha_x: float,
                 camera_offset: Offset = NO_OFFSET, *,
                 observer: Optional[PoseObserver] = None,
                 focal: Optional[FocalLengthEstimate] = None,
                 plane: Optional[PlaneScale] = None,
                 verdict: Optional[PoseVerdict] = None,
                 posture: Optional[PostureLaw] = None) -> None:
        self.cfg = config
        self.camera_offset = check_offset(camera_offset)
        self.observer = observer or PoseObserver(config, self.camera_offset)
        self.focal = focal or FocalLengthEstimate(config, alpha_x)
        self.plane = plane or PlaneScale(config, self.camera_offset)
        self.verdict = verdict or PoseVerdict(config)
        self.posture = posture or PostureLaw(config, self.verdict)
        self.blend_s = config.pose_blend_s
        self.u_offset = np.zeros(2)
        self.t_active: Optional[float] = None

    # ------------------------------------------------------------------ each frame
    def observe(self, t: float, m: Measurement, v: float, w: float,
                structure: bool = False, timeline: Optional[CommandTimeline] = None) -> None:
        """Predict with the command in force (``timeline``: with their act times), correct
        with this frame's H (``structure``: the scene has depth off the plane, so the
        epipoles mean something), then the re-approach. Without a valid H it only predicts.

        The plane distance is fed the camera's position (what H measures) and the camera's
        dead-reckoned motion (``w`` too: :meth:`core.scale.PlaneScaleEstimator.predict`).
        """
        frame_dt, motion = self.observer.predict(t, v, w, timeline)
        for t_end, vi, phi, wi in motion:
            self.plane.predict(t_end, vi, phi, wi)
        self._correct(t, m, structure, frame_dt)
        self.posture.update_via(t, self.observer.pose, self.plane.fade_m)

    def _correct(self, t: float, m: Measurement, structure: bool, frame_dt: float) -> None:
        """The correction by this frame's H (:meth:`observe`)."""
        if not m.h_valid:
            return
        self.focal.update(m)
        meas = self.observer.measure(m, structure, self.focal.law_alpha, self.plane.d,
                                     self.plane.fade_m)
        if not all(math.isfinite(q) for q in meas):
            return
        d0 = self.plane.d
        d = self.plane.update(t, m, meas)
        if d != d0:  # the camera's position is in units of the distance in use
            k = d / d0
            meas = (meas[0] * k, meas[1] * k, meas[2])
            self.observer.rescale(k)
        self.observer.correct(meas, frame_dt)

    def lead(self, t: float, now: float, timeline: CommandTimeline) -> None:
        """The observed pose carried from the stamp ``t`` to ``now``, when the command acts
        (:meth:`core.endphase.observer.PoseObserver.lead`)."""
        self.observer.lead(t, now, timeline)

    # ------------------------------------------------------------------ the law
    def pose(self, m: Measurement) -> Pose:
        """The base pose in the goal-base frame: the observer's (carried to the time the
        command acts), else this frame's from H."""
        pose = self.observer.current
        if pose is not None:
            return pose
        return camera_to_goal_base(pose_from_homography(m.H, self.focal.law_alpha, self.plane.d),
                                   self.camera_offset)

    def polar(self, m: Measurement) -> tuple[float, float, dict]:
        """(v, w, info) of the posture law at :meth:`pose`."""
        return self.posture.command(self.pose(m), self.plane.fade_m)

    def _blend(self, t: float) -> float:
        if self.t_active is None:
            return 1.0
        return cosine_decay(t, self.t_active, self.t_active + self.blend_s, 1.0, 0.0)[0]

    def align(self, t: float, m: Measurement, v: float, w: float) -> None:
        """Take over the command (v, w) in force: the offset that makes :meth:`compute`
        return it now (the inactive law, or at a switch)."""
        pv, pw, _ = self.polar(m)
        off = np.array([v - pv, w - pw])
        if np.isfinite(off).all():
            self.u_offset = off
        self.t_active = None

    def activate(self, t: float) -> None:
        """The law takes over at ``t``: its offset fades out from now."""
        self.t_active = t

    def compute(self, t: float, m: Measurement) -> tuple[float, float]:
        pv, pw, _ = self.polar(m)
        b = self._blend(t)
        return float(pv + b * self.u_offset[0]), float(pw + b * self.u_offset[1])

    # ------------------------------------------------------------------ what it knows
    @property
    def pose_estimate(self) -> Optional[Pose]:
        """The observer's pose (x, z, phi) of the BASE in the goal-base frame (m, m, rad):
        the target frame for a camera on the axle, else the frame at the goal base pose
        ``(s, -l)`` with the target camera's axes; None before H."""
        return self.observer.pose

    def at_goal(self, tau: float, m: Optional[Measurement], scale: float = 1.0) -> bool:
        """The observed base pose (from the images, carried to when the command acts) within
        the convergence tolerances (times ``scale``); the pose law needs no clock, nor this
        frame's outputs (``tau``, ``m``: the signature of Table 1's verdict)."""
        return self.verdict.at_goal(self.observer.current, scale)
