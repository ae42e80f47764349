"""The online focal-length estimate of the end phase (``focal_online``).

The pose from H couples the lateral position to the heading through the focal length
(``x n_z / d_pi = h13 / alpha_x - sin(phi)``, ``sin(phi) = -alpha_x h31``): with ``alpha_x``
25 % off, a heading error reads as a lateral one and the posture law ends at the wrong place
or oscillates. Eq. 9 determines the focal length wherever ``phi != 0``
(:func:`core.models.focal_evidence`), and the approach turns the robot through tens of
degrees, so the end phase estimates it from the valid H of the run.
"""
from __future__ import annotations

import math

from ..controllers import ControllerConfig, Measurement
from ..models import focal_evidence
from .evidence import facing

# The focal estimate (``focal_online``) is used once its evidence is this many times the
# configured value's weight (``focal_prior``): ten frames at 28 deg; an approach gathers
# hundreds.
FOCAL_LATCH_EVIDENCE = 10.0
# A frame is focal evidence when its plane's n_x puts at most these shares of its h31 and of
# its 1 - h11^2 (core.models.plane_tilt). Chosen on logged runs (docs/limitations.md): in the
# rendered general scene, where eq. 9 alone read a correct focal length 8-28 % off, they keep
# it within 5 % (one run 14 %), and they keep x0.8-x1.2 in the synthetic mixed scene.
FOCAL_MAX_TILT = (0.1, 0.2)


class FocalLengthEstimate:
    """Least-squares focal length from the valid H so far that are eq. 9's, and the value the
    posture law reads H with.

    ``scale``: ``alpha_true / alpha_x`` in use (1 until the estimate is used, the paper's);
    ``estimate``: the least-squares ratio itself once there is enough evidence to use it
    (``FOCAL_LATCH_EVIDENCE``), NaN before and with ``focal_online`` off (servo/state's
    ``alpha_x_est`` is it times ``alpha_x``); :attr:`law_alpha`: the focal length in pixels
    that H is read with.
    """

    def __init__(self, config: ControllerConfig, alpha_x: float) -> None:
        self.cfg = config
        self.alpha = alpha_x
        self.scale = 1.0
        self.estimate = math.nan
        self._num = self._den = 0.0
        self._latched = False

    def update(self, m: Measurement) -> None:
        """One frame's valid H as evidence (``focal_online``).

        Eq. 9 is a plane facing the target camera (``n_x = 0``); the H of a scene without one
        fits whichever surface the view holds, at an angle, and read as eq. 9 it put a
        correct focal length 16-20 % long (docs/limitations.md). So where F gives the
        epipole, a frame whose plane is seen turned away (:func:`core.models.plane_tilt`,
        beyond ``FOCAL_MAX_TILT``) is no evidence, nor one where the views cannot tell. A
        planar scene's F is degenerate: there H is the scene. ``focal_prior`` is the weight
        of the configured value, in units of ``g^4`` (one frame at ``phi`` = 28 deg weighs
        0.05); the estimate stays within a factor of 2 of it (every frame it averages does).

        A frame that alone puts the focal length beyond a factor of 2 is skipped (a bad H
        weighs most: its weight grows with its ``h31``). Until the evidence is
        ``FOCAL_LATCH_EVIDENCE`` times the prior's weight, the configured value is used.

        Then the estimate is used on the side where it is safe to be wrong. A true focal length
        SHORTER than configured puts the observed pose's origin behind the robot and
        destabilises the posture law near the goal; a longer one puts it ahead, which costs
        little. Image noise alone biases the estimate by several per cent either way (the far
        frames at large |phi| weigh most and fit worst, and the target image's noise is frozen
        into every H). So a shorter estimate is used as it is (a correct camera read a little
        short then looks a little long: the harmless side), a longer one only once it is more
        than ``focal_band`` long, and from then on (latched). ``focal_band: 0`` always uses the
        estimate. An estimate in use is shortened by up to ``focal_margin``
        (:attr:`law_alpha`). The reasons behind these choices: docs/limitations.md.
        """
        if not self.cfg.focal_online:
            return
        if not facing(m, FOCAL_MAX_TILT):
            return  # H's plane is not eq. 9's, or the views cannot tell (NaN)
        num, den = focal_evidence(m.H, self.alpha)
        if not (math.isfinite(num) and math.isfinite(den) and den > 0):
            return
        if not 0.25 * den <= num <= 4.0 * den:
            return  # this frame alone puts the focal length beyond 2x: a bad H, not evidence
        self._num += num
        self._den += den
        p = self.cfg.focal_prior
        if self._den < FOCAL_LATCH_EVIDENCE * p:
            return
        # a weighted mean of per-frame ratios in [1/4, 4] and the prior's 1: within 2x
        s = math.sqrt((self._num + p) / (self._den + p))
        self.estimate = s
        if s > 1.0 + self.cfg.focal_band:
            self._latched = True
        self.scale = s if self._latched else min(s, 1.0)

    @property
    def law_alpha(self) -> float:
        """The focal length (pixels) the posture law reads H with: the value in use
        (:attr:`scale` times the configured one), shortened by its distance from the
        configured one, at most ``focal_margin``.

        The law is stable with a focal length shorter than the true one and not with a longer
        one (:meth:`update`), and an estimate's noise is a few per cent either way. An
        estimate that says the calibration is off is used, so its noise lands on the unstable
        side half the time; the margin keeps it on the stable side. The configured value, or
        an estimate that agrees with it, is used as it is: a shortened correct focal length
        slows the end phase and leaves lateral residuals of a few cm.
        """
        s = self.scale
        return self.alpha * s * (1.0 - min(self.cfg.focal_margin, abs(s - 1.0)))
