"""The plane distance ``d_pi / n_z`` from the motion the controller commanded.

H gives the robot's position only up to the plane's scale (eq. 9): ``(x, z) = D u`` with
``u`` the position in units of ``D = d_pi / n_z`` (``pose_from_homography`` with scale 1).
The controller knows the motion it commanded, so over a stretch of path the scale is
observable: dead reckoning with the commanded ``v`` and the image heading ``phi`` (scale-free)
gives displacements ``r(t) = sum v dt (-sin phi, cos phi)`` (eq. 2) in metres, and

    D u(t) = p0 + r(t)

is linear in ``D`` and the start position ``p0``. ``u`` carries H's noise and ``r`` does not
(it is the command), so the regression is of ``u`` on ``r``: regressing ``r`` on ``u`` would
count the noise of ``u`` as spread and bias ``D`` towards zero (errors in variables). Over the
frames seen, with exponential forgetting (H may lock onto another plane later in the run),

    1 / D = sum (r - r_mean) . (u - u_mean) / sum |r - r_mean|^2,

regularised towards the configured prior with the weight of ``prior_m2`` square metres of
motion spread: until the robot has moved about a metre the prior holds. No ground truth enters: the
command is what the controller sent, ``u`` and ``phi`` come from the images.

H measures the CAMERA's position, so ``r`` must be the camera's displacement: with the optical
centre ``offset = (l, s)`` metres forward and left of the axle (``core.controllers``), the
camera moves at ``(v - s w) h(phi) + l w left(phi)``, ``h = (-sin phi, cos phi)``,
``left = (-cos phi, -sin phi)``; the base's ``v h(phi)`` alone would leave the turning part of
the camera's motion in ``u`` unexplained (a bias wherever the path turns).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .timeline import MAX_PREDICT_S


@dataclass
class ScaleEstimate:
    """``d_over_nz`` (m, negative) and the motion evidence behind it (m^2)."""

    d_over_nz: float
    evidence_m2: float


class PlaneScaleEstimator:
    """Online least squares of ``D = d_pi / n_z`` (see the module docstring).

    ``prior``: the configured ``d_over_nz`` (negative); ``prior_m2``: its weight, as the
    spread of dead-reckoned positions (m^2) it counts for; ``memory_s``: the time
    constant of the forgetting; ``bounds``: the estimate is kept within ``[prior * hi,
    prior * lo]`` (a factor ``1/ratio`` .. ``ratio`` of the prior); ``offset``: the camera
    centre's ``(forward_m, left_m)`` on the base (the module docstring).
    """

    def __init__(self, prior: float, prior_m2: float = 1.0, memory_s: float = 30.0,
                 ratio: float = 4.0, offset: tuple[float, float] = (0.0, 0.0)) -> None:
        if not (math.isfinite(prior) and prior < 0):
            raise ValueError(f'the prior d_over_nz must be negative, got {prior!r}')
        if not (prior_m2 > 0 and memory_s > 0 and ratio > 1):
            raise ValueError(f'prior_m2, memory_s must be > 0 and ratio > 1, got '
                             f'{prior_m2}, {memory_s}, {ratio}')
        self.prior = float(prior)
        self.prior_m2 = float(prior_m2)
        self.memory_s = float(memory_s)
        self.ratio = float(ratio)
        self.offset = (float(offset[0]), float(offset[1]))
        if not all(math.isfinite(q) for q in self.offset):
            raise ValueError(f'the camera offset must be finite, got {offset!r}')
        self.reset()

    def reset(self) -> None:
        self.r = np.zeros(2)       # dead-reckoned displacement (m)
        self._t: float | None = None
        self._t_update: float | None = None
        self._n = 0.0              # forgetting-weighted sums
        self._su = np.zeros(2)
        self._sr = np.zeros(2)
        self._srr = 0.0
        self._sur = 0.0
        self.value = self.prior

    def predict(self, t: float, v: float, phi: float, w: float = 0.0) -> None:
        """Dead reckoning of the camera with the command ``(v, w)`` (m/s, rad/s) in force since
        the last call: ``(v - s w) h(phi) + l w left(phi)`` (the module docstring); ``w``
        matters only with an offset."""
        if self._t is not None and 0.0 < t - self._t <= MAX_PREDICT_S and math.isfinite(phi):
            dt = t - self._t
            h = np.array([-math.sin(phi), math.cos(phi)])
            l, s = self.offset
            if l == 0.0 and s == 0.0:
                self.r = self.r + v * dt * h
            else:
                left = np.array([-math.cos(phi), -math.sin(phi)])
                self.r = self.r + (v - s * w) * dt * h + l * w * dt * left
        self._t = t

    def update(self, t: float, u: tuple[float, float]) -> ScaleEstimate:
        """A normalised position ``u`` from H at ``t``; the new estimate."""
        if not all(math.isfinite(q) for q in u):
            return self.estimate()
        dt = t - self._t_update if self._t_update is not None else 0.0
        lam = math.exp(-min(max(dt, 0.0), 1.0) / self.memory_s)
        self._t_update = t
        uu = np.asarray(u, float)
        self._n = lam * self._n + 1.0
        self._su = lam * self._su + uu
        self._sr = lam * self._sr + self.r
        self._srr = lam * self._srr + float(self.r @ self.r)
        self._sur = lam * self._sur + float(uu @ self.r)
        return self.estimate()

    def estimate(self) -> ScaleEstimate:
        if self._n < 2:
            return ScaleEstimate(self.prior, 0.0)
        um, rm = self._su / self._n, self._sr / self._n
        crr = self._srr - self._n * float(rm @ rm)   # sum |r - r_mean|^2 (m^2)
        cur = self._sur - self._n * float(um @ rm)   # sum (u - u_mean) . (r - r_mean)
        # the prior as pseudo-observations: prior_m2 of spread at 1 / D = 1 / prior
        inv = (cur + self.prior_m2 / self.prior) / (crr + self.prior_m2)
        lo, hi = self.prior * self.ratio, self.prior / self.ratio  # both negative, lo < hi
        d = 1.0 / inv if inv < 0 else lo  # 1/D >= 0: the scale is far beyond the bounds
        self.value = float(min(max(d, lo), hi))
        return ScaleEstimate(self.value, float(crr))
