"""Desired trajectories of the outputs: epipoles (eq. 4-6) and homography (eq. 10-12).

Each trajectory is planned once from the measurement at its start and then evaluated at any
time ``t`` (seconds on the controller's clock) as ``(value, time derivative)``; the derivative
is the feed-forward term of ``nu = dD/dt - k e`` (Table 1). Phase boundaries are absolute
times ``t0 <= t1 <= t2``; ``t1 == t0`` means the pre-phase was skipped.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace


def cosine_decay(t: float, t_a: float, t_b: float, y_a: float, y_b: float
                 ) -> tuple[float, float]:
    """Half-cosine from ``y_a`` at ``t_a`` to ``y_b`` at ``t_b`` (zero slope at both ends)."""
    if t <= t_a:
        return y_a, 0.0
    if t >= t_b or t_b <= t_a:
        return y_b, 0.0
    s = math.pi / (t_b - t_a)
    th = s * (t - t_a)
    return (y_a + y_b) / 2 + (y_a - y_b) / 2 * math.cos(th), -(y_a - y_b) / 2 * s * math.sin(th)


def epipolar_pre_phase_needed(e_cx0: float, e_tx0: float) -> bool:
    """Skip condition of section 3.3: ``e_cx(0) e_tx(0) <= 0  =>  T1 = 0``."""
    return e_cx0 * e_tx0 > 0.0


@dataclass(frozen=True)
class EpipolarTrajectory:
    """Desired (e_cx^d, e_tx^d): pre-phase eq. 6 on [t0, t1], eq. 4-5 on (t1, t2], 0 after."""

    t0: float
    t1: float
    t2: float
    e_cx0: float
    e_tx0: float
    increment: float = 0.1  # e_tx^d(T1/2) = (1 + increment) e_tx(0), the paper's 10 %

    @classmethod
    def plan(cls, t0: float, e_cx0: float, e_tx0: float, T1: float, T2: float,
             increment: float = 0.1, pre_phase: bool = True) -> 'EpipolarTrajectory':
        use_pre = pre_phase and T1 > 0 and epipolar_pre_phase_needed(e_cx0, e_tx0)
        t1 = t0 + T1 if use_pre else t0
        return cls(t0, t1, max(t0 + T2, t1 + 1e-3), e_cx0, e_tx0, increment)

    @property
    def has_pre_phase(self) -> bool:
        return self.t1 > self.t0

    @property
    def e_cx_T1(self) -> float:
        """Intermediate goal of the current epipole, ``-e_tx(0) / 2`` (section 3.3)."""
        return -self.e_tx0 / 2.0 if self.has_pre_phase else self.e_cx0

    def __call__(self, t: float) -> tuple[tuple[float, float], tuple[float, float]]:
        """((e_cx^d, e_tx^d), (de_cx^d/dt, de_tx^d/dt)) at time ``t``."""
        if self.has_pre_phase and t <= self.t1:
            T1 = self.t1 - self.t0
            tau = max(t - self.t0, 0.0)
            a = math.pi * tau / (2 * T1)
            ecx = self.e_cx0 + (self.e_cx_T1 - self.e_cx0) * math.sin(a)
            decx = (self.e_cx_T1 - self.e_cx0) * math.pi / (2 * T1) * math.cos(a)
            mid = (1.0 + self.increment) * self.e_tx0  # e_tx^d(T1 / 2)
            b = 2 * math.pi * tau / T1
            etx = (self.e_tx0 + mid) / 2 + (self.e_tx0 - mid) / 2 * math.cos(b)
            detx = -(self.e_tx0 - mid) / 2 * 2 * math.pi / T1 * math.sin(b)
            return (ecx, etx), (decx, detx)
        # eq. 4-5 start from the values at T1; the desired ones are used so that the
        # reference is continuous at T1 (they equal the measured ones under exact tracking).
        ecx1 = self.e_cx_T1
        etx1 = self.e_tx0
        ecx, decx = cosine_decay(t, self.t1, self.t2, ecx1, 0.0)
        etx, detx = cosine_decay(t, self.t1, self.t2, etx1, 0.0)
        return (ecx, etx), (decx, detx)


@dataclass(frozen=True)
class HomographyTrajectory:
    """Desired (h13^d, h33^d): eq. 11 for h33; eq. 12 pre-phase then eq. 10 for h13.

    Eq. 10, ``h13^d = h13(T1) psi(t) / psi(T1)``, needs psi(t) from the images; it is passed
    to ``__call__`` with its rate. When ``|psi(T1)|`` is below ``psi_min`` the ratio is noise,
    and a half-cosine to 0 at T2 replaces it (as eq. 11 does for h33).
    """

    t0: float
    t1: float
    t2: float
    h13_0: float
    h33_0: float
    h13_T1_ratio: float = -2.0 / 3.0
    psi_T1: float = float('nan')
    psi_min: float = math.radians(0.5)
    psi_gain_px: float = 0.0  # c alpha_x of eq. 10 when psi(T1) is too small (0: cosine)
    taper: bool = False       # fade eq. 10 out over the last taper_s before T2 (__call__)
    taper_s: float = 20.0
    min_gain: bool = False    # never let c = h13(T1) / (alpha psi(T1)) fall below psi_gain

    @classmethod
    def plan(cls, t0: float, h13_0: float, h33_0: float, psi0: float, T1: float, T2: float,
             pre_phase: bool = True, h13_T1_ratio: float = -2.0 / 3.0,
             psi_min: float = math.radians(0.5), goal: str = 'psi', psi_gain: float = 2.0,
             alpha_x: float = 1.0, taper: bool = False, min_gain: bool = False,
             taper_s: float = 20.0) -> 'HomographyTrajectory':
        """Plan from the first measurement.

        Under eq. 10 the ratio ``c = h13 / (alpha_x psi)`` stays at its value at T1, and for
        small angles ``phi ~ c psi`` near the target (eq. 9): the robot closes on the target's
        axis only if it heads past the line of sight, ``c > 1``. ``goal='paper'`` uses the
        paper's pre-phase test and goal ``h13^d(T1) = -2/3 h13(0)``; ``goal='psi'`` runs the
        pre-phase when ``c(0) < 1`` and aims at ``h13^d(T1) = psi_gain alpha_x psi(0)``, which
        reaches ``c = psi_gain`` whatever the plane distance (the -2/3 rule does not always:
        from (5, -15, 5 deg) with the plane 8 m ahead it gives c = 0.6 and diverges).
        """
        ratio = h13_T1_ratio
        if goal == 'paper':
            use_pre = math.isfinite(psi0) and h13_0 * psi0 < 0.0
        else:
            c0 = h13_0 / (alpha_x * psi0) if math.isfinite(psi0) and psi0 != 0 else math.inf
            use_pre = math.isfinite(psi0) and abs(psi0) >= psi_min and c0 < 1.0
            if use_pre:
                ratio = psi_gain * alpha_x * psi0 / h13_0 if h13_0 != 0 else 0.0
        use_pre = use_pre and pre_phase and T1 > 0
        t1 = t0 + T1 if use_pre else t0
        return cls(t0, t1, max(t0 + T2, t1 + 1e-3), h13_0, h33_0, ratio,
                   psi0 if not use_pre else float('nan'), psi_min,
                   psi_gain * alpha_x if goal == 'psi' else 0.0, taper, min_gain, taper_s)

    @property
    def has_pre_phase(self) -> bool:
        return self.t1 > self.t0

    @property
    def h13_T1(self) -> float:
        return self.h13_T1_ratio * self.h13_0 if self.has_pre_phase else self.h13_0

    def with_psi_T1(self, psi_T1: float) -> 'HomographyTrajectory':
        """The trajectory with psi(T1), measured when the pre-phase ends, recorded."""
        return replace(self, psi_T1=psi_T1)

    @property
    def needs_psi_T1(self) -> bool:
        return not math.isfinite(self.psi_T1)

    def __call__(self, t: float, psi: float = float('nan'), psi_dot: float = 0.0
                 ) -> tuple[tuple[float, float], tuple[float, float]]:
        """((h13^d, h33^d), (dh13^d/dt, dh33^d/dt)) at ``t`` given the measured psi(t)."""
        h33, dh33 = cosine_decay(t, self.t0, self.t2, self.h33_0, 1.0)
        if self.has_pre_phase and t <= self.t1:
            h13, dh13 = cosine_decay(t, self.t0, self.t1, self.h13_0, self.h13_T1)
            return (h13, h33), (dh13, dh33)
        if t >= self.t2:
            return (0.0, 1.0), (0.0, 0.0)
        psi1 = self.psi_T1
        if math.isfinite(psi):
            g = math.nan
            if math.isfinite(psi1) and abs(psi1) >= self.psi_min:
                g = self.h13_T1 / psi1
                if self.min_gain and self.psi_gain_px > 0 and g < self.psi_gain_px:
                    g = self.psi_gain_px  # c < psi_gain closes on the axis too slowly
            elif self.psi_gain_px > 0 and self.min_gain:
                g = self.psi_gain_px  # psi(T1) too small for the ratio of eq. 10
            if math.isfinite(g):
                if not self.taper:
                    return (g * psi, h33), (g * psi_dot, dh33)
                # psi = -atan(x / z) is singular at z = 0: fade eq. 10 out over the last
                # taper_s before T2 (a half-cosine r from 1 to 0), so h13^d reaches 0 at T2
                # with zero slope instead of following psi through the singularity.
                r, dr = cosine_decay(t, max(self.t1, self.t2 - self.taper_s), self.t2, 1.0, 0.0)
                return (g * psi * r, h33), (g * (psi_dot * r + psi * dr), dh33)
        h13, dh13 = cosine_decay(t, self.t1, self.t2, self.h13_T1, 0.0)
        return (h13, h33), (dh13, dh33)
