"""The end phase's tolerances: when the observed base pose is at the goal.

One predicate for both of its users: the verdict (``core.switching``'s tiers ask for a
fraction of the tolerances) and the re-approach, which backs off only from a robot parked
OUTSIDE them (:class:`core.endphase.posture.PostureLaw`), so that the two never disagree on
what "at the goal" is.
"""
from __future__ import annotations

import math
from typing import Optional

from ..controllers import ControllerConfig

Pose = tuple[float, float, float]


class PoseVerdict:
    """``converge_pose_m`` and ``converge_phi_deg`` on a base pose in the goal-base frame
    (the images' only: the observer's)."""

    def __init__(self, config: ControllerConfig) -> None:
        self.cfg = config

    def within(self, pose: Pose, scale: float = 1.0) -> bool:
        """Inside ``scale`` times the tolerances (strictly); a NaN pose is not."""
        x, z, phi = pose
        return bool(math.hypot(x, z) < scale * self.cfg.converge_pose_m
                    and abs(math.degrees(phi)) < scale * self.cfg.converge_phi_deg)

    def outside(self, pose: Pose) -> bool:
        """Not within the whole tolerances: what the verdict refuses."""
        return not self.within(pose)

    def at_goal(self, pose: Optional[Pose], scale: float = 1.0) -> bool:
        """A pose there is (None before the first valid H: not at the goal) within ``scale``
        times the tolerances."""
        return pose is not None and self.within(pose, scale)
