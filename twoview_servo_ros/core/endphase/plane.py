"""The plane distance ``d_pi / n_z`` the end phase uses: the configured prior, or the one
learnt from the commanded motion (:class:`core.scale.PlaneScaleEstimator`).

The observer's pose is H's position in units of this distance, so it sets the posture law's
speed (``gamma e``) and, through :attr:`PlaneScale.fade_m`, where the goal's bearing fades.
"""
from __future__ import annotations

import math

from ..controllers import NO_OFFSET, ControllerConfig, Measurement, Offset
from ..scale import PlaneScaleEstimator, ScaleEstimate
from .evidence import facing
from .focal import FOCAL_MAX_TILT

# The plane-distance estimate (``scale_band``, ``scale_online``) reads H's position as eq. 9
# does, so it takes the same frames as evidence: in the rendered general scene the rest left
# runs parked 2-3 cm off and timing out (docs/limitations.md).
SCALE_MAX_TILT = FOCAL_MAX_TILT


class PlaneScale:
    """``d``: ``d_pi / n_z`` in use (m, negative): the configured ``d_over_nz``, then the
    estimate from the commanded motion, always with ``scale_online``, else once it is
    ``scale_band`` farther (:meth:`use`). ``learnt``: the estimate itself, whether in use or
    not (servo/state's ``d_over_nz_est``), NaN until the robot has moved between two frames
    that are evidence.

    ``offset``: the camera centre's ``(forward_m, left_m)`` on the base: H measures the
    camera's position, so the estimator dead-reckons the camera (``core.scale``).
    """

    def __init__(self, config: ControllerConfig, offset: Offset = NO_OFFSET) -> None:
        self.cfg = config
        self.d = config.d_over_nz
        self.estimator = PlaneScaleEstimator(config.d_over_nz, offset=offset)
        self.learnt = math.nan
        self._latched = config.scale_online

    def predict(self, t: float, v: float, phi: float, w: float) -> None:
        """The command ``(v, w)`` in force up to ``t``, the heading ``phi`` (the observer's):
        :meth:`core.scale.PlaneScaleEstimator.predict`."""
        self.estimator.predict(t, v, phi, w)

    def update(self, t: float, m: Measurement, camera_pose: tuple[float, float, float]
               ) -> float:
        """This frame's camera position from H (metres of the distance in use, :attr:`d`) as
        evidence, where its plane faces the target camera (``SCALE_MAX_TILT``); the distance
        in use after it, which is also :attr:`d` from now on."""
        if not facing(m, SCALE_MAX_TILT):
            return self.d
        est = self.estimator.update(t, (camera_pose[0] / self.d, camera_pose[1] / self.d))
        if est.evidence_m2 > 0:
            self.learnt = est.d_over_nz
        self.d = self.use(est)
        return self.d

    def use(self, est: ScaleEstimate) -> float:
        """The plane distance the observer uses, given the estimate from the commanded motion.

        The posture law's speed is ``gamma e`` with ``e`` in units of the distance in use, so
        a configured distance shorter than the truth slows the end phase by that factor, and
        runs time out still closing in; a longer one speeds it up, which the law tolerates.
        The estimate is used, then, once it puts the plane more than ``scale_band`` farther
        than configured, and from then on (latched); nearer, the configured value stays.
        Nearer is the side on which the learnt distance cost runs: in the rendered general
        scene it learns the nearest objects, short of the configured distance, and the slower
        end phase left runs parked beside the goal. ``scale_online`` uses the estimate on both
        sides from the start. Why: docs/limitations.md (the verdict trusts the plane distance).
        """
        if not self._latched and (
                abs(est.d_over_nz) > (1.0 + self.cfg.scale_band) * abs(self.cfg.d_over_nz)):
            self._latched = True
        return est.d_over_nz if self._latched else self.d

    @property
    def fade_m(self) -> float:
        """The distance (m, in the observer's units) within which the goal's bearing fades
        out: ``pose_e0`` times the plane distance, the configured ``|d_over_nz|`` or the
        learnt one in use where that is farther.

        The bearing fades because near the goal it is mostly noise, the noise of H's
        translation ``t n_z / d_pi``, which the image sets. The observer's pose is in units
        of the distance in use, so a zone fixed in those metres would move in true metres
        with an error in it; relative to it the steering is the same whatever distance is
        configured, and a learnt distance that replaces a short prior leaves the zone where
        it was in true metres (relative to the prior, the zone halved at half the truth, and
        runs parked with the heading off). A learnt distance nearer than configured
        (``scale_online``) leaves the zone at the configured scene's: relative to it the zone
        shrank, and runs parked beside the goal with the heading off too
        (docs/limitations.md: near the goal).
        """
        return self.cfg.pose_e0 * max(abs(self.cfg.d_over_nz), abs(self.d))
