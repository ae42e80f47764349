"""Switching model-based control (section 5) and the selection policies for delta.

``delta = 1`` selects the epipolar controller, ``delta = 0`` the homography controller.
Degeneracies override any policy: an invalid model is never selected, the epipolar law is left
near its singularity ``e_cx = 0`` (det L_F = 0), and the end of the motion is always homography
(Prop. 6.3). With neither model valid the robot is stopped.
"""
from __future__ import annotations

import functools
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence

import numpy as np

from .controllers import (EPIPOLAR, HOMOGRAPHY, NO_MODEL, NO_OFFSET, ControllerConfig,
                          EpipolarController, HomographyController, Measurement, Offset,
                          check_offset, goal_base_to_camera)
from .endphase import PoseEndPhase
from .geometry_types import TwoViewGeometry
from .frames import Pose2D
from .models import (epipoles, homography_elements, pose_from_homography,
                     psi_phi_from_homography)
from .p3dx import VelocityLimits, saturate
from .ranges import range_errors
from .timeline import CommandTimeline

POLICIES = ('inliers', 'parallax', 'epipole_jump', 'schedule', 'epipolar', 'homography')
# The 'inliers' policy compares the inlier counts of F and H averaged over about this long:
# from 5 m and more a rendered frame has a few dozen inliers, whose per-frame count jumps by
# 20 %, so raw counts around (1 + inlier_margin) switched the law every min_dwell_s.
SUPPORT_SMOOTH_S = 1.0
# The verdict's tiers: (fraction of the tolerances, multiple of converge_hold_s to stay inside,
# whether the robot must also be at rest). A quarter of them briefly: a run closing in stops
# there. Half of them for longer: a run hovering in image noise. The whole tolerances only
# once the law itself has parked the robot: the posture law cannot remove a lateral residual
# near the goal (it fades the goal's bearing out within a fraction pose_e0 of the plane
# distance), and the rendered world's pose from H reads such a residual about 1 cm long
# (docs/limitations.md), so runs parked 1.5-3 cm beside the goal timed out under the two
# tiers of half the tolerances and less.
VERDICT_TIERS = ((0.25, 1.0, False), (0.5, 5.0, False), (1.0, 5.0, True))
# At rest: the mean command of the last REST_S seconds would move the robot by less than
# REST_FRACTION of the tolerances in REST_S (for the default tolerances, 1 cm and 0.25 deg: a
# mean of 1 mm/s and 0.025 deg/s), whatever converge_hold_s is. The mean, not each frame: a
# parked robot's heading law answers image noise with a w of a few hundredths of a deg/s of
# either sign, which goes nowhere but crossed a per-frame bound (runs parked inside the
# tolerances then timed out).
REST_FRACTION = 0.25
REST_S = 10.0
# And every tier holds for at least this many frames: a hold in seconds alone is 21 frames
# of a 10 Hz camera but two of the paper's 0.75 Hz one, whose verdict then rested on two
# H poses (a run parked 5.3 cm off said converged). At 10 Hz, and down to 5 Hz (the harsh
# rig: 11 frames in 2 s), the seconds are the longer condition and nothing changes.
VERDICT_MIN_FRAMES = 10


@dataclass(frozen=True)
class PolicyConfig:
    """Settings of the delta selection (config/*.yaml, `policy` keys)."""

    name: str = 'inliers'
    inlier_margin: float = 0.25      # epipolar from F inliers >= (1 + margin) * H inliers
    #                                  on, homography again below (1 + margin / 2) * H inliers
    parallax_px: float = 3.0         # epipolar while off-plane parallax >= this
    epipole_jump_px: float = 40.0    # latch homography once the epipoles jump more than this
    schedule_s: tuple = ()           # switch times of the fixed schedule (Fig. 8)
    schedule_start: int = EPIPOLAR
    min_dwell_s: float = 1.0         # hysteresis between policy switches
    final_homography_s: float = -1.0  # latch homography from this time (< 0: final_fraction T2)
    final_fraction: float = 0.9
    force_degeneracies: bool = True

    def __post_init__(self) -> None:
        if self.name not in POLICIES:
            raise ValueError(f'policy {self.name!r} not in {POLICIES}')
        errs = range_errors('policy', self)  # the ranges: core/ranges.RANGES
        if errs:
            raise ValueError('; '.join(errs))
        if list(self.schedule_s) != sorted(self.schedule_s):
            raise ValueError(f'schedule_s must be increasing, got {self.schedule_s!r}')


@dataclass
class ServoOutput:
    """One control step: the command (saturated to the limits, when the controller has
    them) and the state for servo/state; ``estimates``: what the end phase has learnt
    (:attr:`SwitchingController.estimates`)."""

    v: float
    w: float
    delta: int
    phase: str
    converged: bool
    t: float
    measured: dict = field(default_factory=dict)
    desired: dict = field(default_factory=dict)
    reason: str = ''
    estimates: dict = field(default_factory=dict)


def explains_more(f_inliers: float, h_inliers: float, margin: float) -> bool:
    """F explains clearly more matches than H: ``f >= (1 + margin) h``, and some at all."""
    return f_inliers > 0 and f_inliers >= (1 + margin) * h_inliers


class SelectionRule:
    """A selection policy (``PolicyConfig.name``): which law it prefers in a frame, before
    the degeneracies and the models' validity have their say (``SwitchingController``).

    Each policy answers for itself:

    - ``switching``: False for one law alone (no switching, no degeneracy rules);
    - ``dwell``: its preference is held for ``min_dwell_s`` (hysteresis between switches);
    - ``latches_on_jumps``: the epipole jump is the policy's own criterion, so the
      controller's generic latch on unstable epipoles stands aside;
    - ``observe(t, m, g)`` every frame, ``choose(tau, g, m, ctl)`` the preferred law.
    """

    switching = True
    dwell = True
    latches_on_jumps = False

    def __init__(self, policy: PolicyConfig) -> None:
        self.p = policy

    def observe(self, t: float, m: Measurement, g: TwoViewGeometry) -> None:
        """Every frame, before ``choose``."""

    def choose(self, tau: float, g: TwoViewGeometry, m: Measurement,
               ctl: 'SwitchingController') -> int:
        raise NotImplementedError


class OneLaw(SelectionRule):
    """``epipolar`` or ``homography``: that law alone."""

    switching = False

    def __init__(self, policy: PolicyConfig, law: int) -> None:
        super().__init__(policy)
        self.law = law

    def choose(self, tau, g, m, ctl) -> int:
        return self.law


class ScheduleRule(SelectionRule):
    """``schedule``: switch at the times ``schedule_s`` (Fig. 8), from ``schedule_start``."""

    dwell = False  # the schedule's times are the switches

    def choose(self, tau, g, m, ctl) -> int:
        n = sum(1 for ts in self.p.schedule_s if tau >= ts)
        return self.p.schedule_start if n % 2 == 0 else 1 - self.p.schedule_start


class InlierRule(SelectionRule):
    """``inliers``: the epipolar law while F explains clearly more of the matches than H.

    The counts of the valid models (0 for an invalid one) are low-passed with time constant
    ``SUPPORT_SMOOTH_S``. The epipolar law is entered at ``(1 + inlier_margin)`` times H's
    support and left below ``(1 + inlier_margin / 2)`` times: a hysteresis band, so that
    counts hovering at one threshold do not chatter.
    """

    def __init__(self, policy: PolicyConfig) -> None:
        super().__init__(policy)
        self.support: Optional[tuple[float, float, float]] = None  # (F, H, t), smoothed

    def observe(self, t, m, g) -> None:
        f = float(g.f_inliers) if m.f_valid else 0.0
        h = float(g.h_inliers) if m.h_valid else 0.0
        prev = self.support
        if prev is None or not 0.0 < t - prev[2] <= 1.0:
            self.support = (f, h, t)
            return
        a = min((t - prev[2]) / SUPPORT_SMOOTH_S, 1.0)
        self.support = (prev[0] + a * (f - prev[0]), prev[1] + a * (h - prev[1]), t)

    def choose(self, tau, g, m, ctl) -> int:
        f, h, _ = self.support if self.support is not None else (0.0, 0.0, 0.0)
        margin = self.p.inlier_margin * (0.5 if ctl.delta == EPIPOLAR else 1.0)
        return EPIPOLAR if explains_more(f, h, margin) else HOMOGRAPHY


class ParallaxRule(SelectionRule):
    """``parallax``: the epipolar law while the off-plane parallax is at least
    ``parallax_px``."""

    def choose(self, tau, g, m, ctl) -> int:
        return EPIPOLAR if g.parallax_px >= self.p.parallax_px else HOMOGRAPHY


class EpipoleJumpRule(SelectionRule):
    """``epipole_jump`` (the paper's real experiment): the epipolar law until the epipoles
    jump by more than ``epipole_jump_px``, then the homography law for good."""

    latches_on_jumps = True

    def choose(self, tau, g, m, ctl) -> int:
        if math.isfinite(g.epipole_jump_px) and g.epipole_jump_px > self.p.epipole_jump_px:
            ctl.latched_homography = True  # shared with the end-of-motion latch
        return HOMOGRAPHY if ctl.latched_homography else EPIPOLAR


#: ``PolicyConfig.name`` -> the rule's factory
RULES = {'inliers': InlierRule, 'parallax': ParallaxRule, 'epipole_jump': EpipoleJumpRule,
         'schedule': ScheduleRule, 'epipolar': functools.partial(OneLaw, law=EPIPOLAR),
         'homography': functools.partial(OneLaw, law=HOMOGRAPHY)}
assert set(RULES) == set(POLICIES)


class TieredVerdict:
    """The converged verdict, in the tiers of ``VERDICT_TIERS``, on a law's measure and the
    command (v, w) of each step: within a quarter of the tolerances for ``converge_hold_s``,
    within half of them for 5 times that, or within the whole tolerances for 5 times that
    while at rest (the mean command of the last ``REST_S``: ``REST_FRACTION``), each for at
    least ``VERDICT_MIN_FRAMES`` frames (a slow camera's). A noise-free run stops at the
    first tier; no tier needs ground truth. Once given, the verdict stays."""

    def __init__(self, config: ControllerConfig) -> None:
        self.cfg = config
        self.converged = False
        # since when the measure has been inside each of VERDICT_TIERS
        self._inside_since: list[Optional[float]] = [None] * len(VERDICT_TIERS)
        self._inside_frames = [0] * len(VERDICT_TIERS)  # frames inside since then
        self._rest: deque = deque()  # (tau, dt, v dt, w dt) of the last REST_S: the rest test

    def update(self, tau: float, v: float, w: float, live: bool,
               at_goal: Callable[[float], bool]) -> bool:
        """One step at servo time ``tau`` with the command (v, w); ``live``: the measure is
        there to judge (the law in force, its model valid); ``at_goal(scale)``: the measure
        within ``scale`` times the tolerances, asked only where a tier could count it. The
        verdict so far."""
        c = self.cfg
        dt = 0.0 if not self._rest else min(max(tau - self._rest[-1][0], 0.0), 1.0)
        self._rest.append((tau, dt, v * dt, w * dt))
        while self._rest and self._rest[0][0] <= tau - REST_S:
            self._rest.popleft()
        # the mean command of the window (its first frame carries no interval) over REST_S
        span = sum(q[1] for q in self._rest)
        at_rest = span > 0 and (
            abs(sum(q[2] for q in self._rest)) * REST_S / span
            < REST_FRACTION * c.converge_pose_m
            and abs(math.degrees(sum(q[3] for q in self._rest))) * REST_S / span
            < REST_FRACTION * c.converge_phi_deg)
        for i, (scale, holds, needs_rest) in enumerate(VERDICT_TIERS):
            if live and (at_rest or not needs_rest) and at_goal(scale):
                if self._inside_since[i] is None:
                    self._inside_since[i] = tau
                    self._inside_frames[i] = 0
                self._inside_frames[i] += 1
                if (tau - self._inside_since[i] >= holds * c.converge_hold_s
                        and self._inside_frames[i] >= VERDICT_MIN_FRAMES):
                    self.converged = True
            elif not self.converged:
                self._inside_since[i] = None
        return self.converged


class SwitchingController:
    """The two controllers of Table 1 combined by delta, continuous at every switch.

    ``step(t, geometry)`` is the whole interface: the time on the servo clock (seconds, any
    origin) and the estimated two-view geometry of the current frame.

    ``offset``: the camera's optical centre ``(forward_m, left_m)`` from the axle midpoint in
    ``base_link`` (the camera level and looking along the heading); both laws take it
    (``core.controllers``), and the pose law's estimate and verdict are the base's.
    """

    def __init__(self, config: ControllerConfig, alpha_x: float,
                 policy: PolicyConfig = PolicyConfig(),
                 limits: Optional[VelocityLimits] = VelocityLimits(),
                 offset: Offset = NO_OFFSET):
        if not (math.isfinite(alpha_x) and alpha_x > 0):
            raise ValueError(f'alpha_x must be positive, got {alpha_x!r}')
        self.offset = check_offset(offset)
        self.cfg = config
        self.policy = policy
        self.alpha = alpha_x
        # The command in force is the saturated one: a law aligned at a switch must take over
        # the velocities the robot really has, not an unbounded raw output.
        self.limits = limits
        self.reset()

    def reset(self) -> None:
        self.epi = EpipolarController(self.cfg, self.alpha, self.offset)
        # homography_law 'pose': the end phase commands the robot while delta = 0, and Table
        # 1's law beside it plans the h13/h33 goals of servo/state; 'paper': Table 1's alone
        pose = self.cfg.homography_law == 'pose'
        self.end_phase: Optional[PoseEndPhase] = (
            PoseEndPhase(self.cfg, self.alpha, self.offset) if pose else None)
        self.hom = HomographyController(self.cfg, self.alpha, self.offset,
                                        blend_s=self.cfg.pose_blend_s if pose else None)
        self.delta = NO_MODEL
        self.t0: Optional[float] = None
        self.last_switch = -math.inf
        self.latched_homography = False
        self._in_singular = False
        self.last_cmd = (0.0, 0.0)
        self._t_prev: Optional[float] = None
        self._frame_dt = 0.1
        # the commands with their act times, once a caller says when they act (step's now)
        self.timeline: Optional[CommandTimeline] = None
        self._act_prev: Optional[float] = None
        self._act: Optional[float] = None
        self._last_m: Optional[Measurement] = None  # the last frame's, for tick()
        self._mf: Optional[dict] = None  # alpha-beta state per output: (value, rate, t)
        self.verdict = TieredVerdict(self.cfg)
        self.switch_times: list[float] = []
        self._rule = RULES[self.policy.name](self.policy)  # the policy's rule, with its state

    # ----------------------------------------------------------------- the laws in force
    def _compute(self, delta: int, tau: float, m: Measurement) -> tuple[float, float]:
        """(v, w) of the law ``delta`` (unsaturated): the end phase's where it stands in for
        Table 1's homography law, whose outputs and goals are still brought to ``tau`` for
        servo/state (its goals may re-plan on the way: ``HomographyController.nominal``)."""
        if delta == EPIPOLAR:
            return self.epi.compute(tau, m)
        if self.end_phase is None:
            return self.hom.compute(tau, m)
        v, w = self.end_phase.compute(tau, m)
        if self.hom.traj is not None:
            self.hom.nu(tau, m)
        return v, w

    def _align(self, delta: int, tau: float, m: Measurement, v: float, w: float) -> None:
        """Align the law ``delta`` to the command (v, w) in force (section 5's feedback);
        beside the end phase Table 1's law too, so that the h13/h33 goals of servo/state
        stay continuous."""
        if delta == EPIPOLAR:
            self.epi.align(tau, m, v, w)
            return
        if self.end_phase is not None:
            self.end_phase.align(tau, m, v, w)
            if self.hom.traj is None:
                return
        self.hom.align(tau, m, v, w)

    @property
    def converged(self) -> bool:
        """The verdict (:class:`TieredVerdict`): given once, it stays."""
        return self.verdict.converged

    @property
    def pose_estimate(self) -> Optional[tuple[float, float, float]]:
        """The end phase's observed base pose (x, z, phi) in the goal-base frame (m, m, rad;
        :attr:`core.endphase.PoseEndPhase.pose_estimate`); None before a valid H and with
        Table 1's law, which keeps no pose."""
        return self.end_phase.pose_estimate if self.end_phase is not None else None

    @property
    def reapproaches(self) -> int:
        """The end phase's back-offs from beside the goal so far (0 with Table 1's law)."""
        return self.end_phase.posture.reapproaches if self.end_phase is not None else 0

    @property
    def reapproaching(self) -> bool:
        """The end phase is backing off to a point behind the goal (``reapproach_*``)."""
        return self.end_phase is not None and self.end_phase.posture.via_m is not None

    @property
    def plane_d_over_nz(self) -> float:
        """``d_pi / n_z`` in use (m): the end phase's (configured, or learnt once taken),
        the configured one with Table 1's law."""
        return self.end_phase.plane.d if self.end_phase is not None else self.cfg.d_over_nz

    @property
    def estimates(self) -> dict:
        """What the end phase has learnt, for servo/state (``wire.layouts``, version 3):
        ``d_over_nz_est``, the plane distance from the commanded motion (m), whether in use
        or not, and ``alpha_x_est``, the focal-length estimate (px); NaN where unknown (no
        evidence yet, ``focal_online`` off, or Table 1's law, which learns neither)."""
        e = self.end_phase
        if e is None:
            return {'d_over_nz_est': math.nan, 'alpha_x_est': math.nan}
        return {'d_over_nz_est': e.plane.learnt, 'alpha_x_est': self.alpha * e.focal.estimate}

    @property
    def focal_scale(self) -> float:
        """``alpha_true / alpha_x`` in use by the end phase (1 with Table 1's law, the
        paper's)."""
        return self.end_phase.focal.scale if self.end_phase is not None else 1.0

    # ----------------------------------------------------------------- measurement of psi
    def _psi(self, m: Measurement, delta: int) -> tuple[float, str]:
        """psi(t) for eq. 10 from the images, and its source.

        While the epipolar law is active (or H is invalid) it is the target epipole's
        ``-atan(e_tx / alpha_x)`` (eq. 3); while the homography law is active it comes from H
        under ``n_x = 0``: near the target the epipoles are ill-conditioned (short baseline)
        while H is at its best, and one source per active law keeps psi from flickering.
        """
        if m.h_valid and (delta == HOMOGRAPHY or not m.f_valid):
            return psi_phi_from_homography(m.H, self.alpha)[0], 'H'
        if m.f_valid:
            return -math.atan(m.e_tx / self.alpha), 'F'
        return float('nan'), ''

    # ----------------------------------------------------------------- selection policy
    def _f_explains_more(self, g: TwoViewGeometry) -> bool:
        """F explains clearly more matches than H (``inlier_margin``): depth off the plane."""
        return explains_more(g.f_inliers, g.h_inliers, self.policy.inlier_margin)

    def _select(self, tau: float, g: TwoViewGeometry, m: Measurement) -> tuple[int, str]:
        p, rule = self.policy, self._rule
        want = rule.choose(tau, g, m, self)
        why = f'policy {p.name}'
        if not rule.switching:  # one law alone
            ok = m.f_valid if want == EPIPOLAR else m.h_valid
            return (want, why) if ok else (NO_MODEL, f'{p.name} model invalid')
        if p.force_degeneracies:
            final_t = (p.final_homography_s if p.final_homography_s >= 0
                       else p.final_fraction * self.cfg.T2)
            if m.h_valid and tau >= final_t:
                self.latched_homography = True
            if self.latched_homography and m.h_valid:
                return HOMOGRAPHY, 'end of motion: homography (Prop. 6.3)'
            # hysteresis: enter at e_singular_px, leave at 3 e_singular_px
            lim = self.cfg.e_singular_px * (3.0 if self._in_singular else 1.0)
            self._in_singular = m.f_valid and abs(m.e_cx) < lim
            if want == EPIPOLAR and self._in_singular and m.h_valid:
                return HOMOGRAPHY, f'L_F near singular (|e_cx| < {lim:g} px)'
        preferred = True  # the law is the policy's own preference, not a fallback
        if want == EPIPOLAR and not m.f_valid:
            want, why = (HOMOGRAPHY, 'F invalid') if m.h_valid else (NO_MODEL, 'no valid model')
            preferred = False
        elif want == HOMOGRAPHY and not m.h_valid:
            want, why = (EPIPOLAR, 'H invalid') if m.f_valid else (NO_MODEL, 'no valid model')
            preferred = False
        # hysteresis only on the policy's own preference; degeneracies switch at once
        if (preferred and rule.dwell and self.delta in (EPIPOLAR, HOMOGRAPHY)
                and want != self.delta and tau - self.last_switch < p.min_dwell_s):
            cur_ok = m.f_valid if self.delta == EPIPOLAR else m.h_valid
            if cur_ok:
                return self.delta, 'dwell'
        return want, why

    # ----------------------------------------------------------------- the loop step
    def step(self, t: float, g: TwoViewGeometry, now: Optional[float] = None) -> ServoOutput:
        """The command for the frame exposed at ``t``. ``now``: when that command will act
        (a robot's clock: the camera's delay and the compute after the exposure); None, or
        ``t`` itself, is lockstep. Once a ``now`` is given the commands are kept with their
        act times (``core.timeline``): the observer integrates each from when it acted, and
        the posture law and the verdict act on the pose carried to ``now``."""
        if now is not None and self.timeline is None:
            self.timeline = CommandTimeline()
            if self._t_prev is not None:
                self.timeline.add(self._t_prev, *self.last_cmd)
        act = t if now is None else max(float(now), t)
        self._act = act
        m = self._filter(Measurement.from_geometry(t, g))
        self._last_m = m if (m.f_valid or m.h_valid) else None
        self._rule.observe(t, m, g)
        self._update_rho(m)
        if self.end_phase is not None:
            # the epipoles mean something where the scene has depth off the plane; in a planar
            # scene F is degenerate (observe() reads it only with H valid, so h_inliers > 0)
            self.end_phase.observe(t, m, *self.last_cmd, structure=self._f_explains_more(g),
                                   timeline=self.timeline)
            if self.timeline is not None:
                self.end_phase.lead(t, act, self.timeline)
        # psi is measured with the source of the law in force (re-read after a switch below)
        self.hom.update_psi(t, *self._psi(m, self.delta))
        if self.t0 is None:
            if not (m.f_valid or m.h_valid):
                return self._stop(t, m, 'waiting for a valid model: ' + (g.reason or 'none'))
            self.t0 = t
        tau = t - self.t0
        # start each controller at its first valid measurement; a late homography start
        # (general scene) re-plans so that it still has time to finish
        if m.f_valid and not self.epi.started:
            self.epi.start(tau, m)
        if m.h_valid and not self.hom.started:
            self._start_homography(tau, m)
        delta, why = self._select(tau, g, m)
        if delta == NO_MODEL:
            return self._stop(t, m, why + (': ' + g.reason if g.reason else ''))
        if delta != self.delta:
            self.hom.update_psi(t, *self._psi(m, delta))
            new = self.epi if delta == EPIPOLAR else self.hom
            if new is self.hom and self.hom.traj.t2 - tau < 0.5 * self.cfg.horizon_min_s:
                self._start_homography(tau, m)
            if self.delta in (EPIPOLAR, HOMOGRAPHY):
                # the new law is aligned to the command in force, then fades its offset
                self._align(delta, tau, m, *self.last_cmd)
                self.switch_times.append(t)
            new.activate(tau)
            if new is self.hom and self.end_phase is not None:
                self.end_phase.activate(tau)
            self.delta = delta
            self.last_switch = tau
        active = self.epi if delta == EPIPOLAR else self.hom
        v, w = self._compute(delta, tau, m)
        if not (math.isfinite(v) and math.isfinite(w)):
            return self._stop(t, m, 'non-finite command from the active law')
        if self.limits is not None:
            # dt between frames on the servo clock; the first frame after a start or a halt
            # takes the last frame interval, so it ramps up like any other
            # (with act times: between the acts of the last command and this one)
            prev = self._act_prev if self.timeline is not None else self._t_prev
            now_t = act if self.timeline is not None else t
            if prev is not None and now_t > prev:
                self._frame_dt = min(now_t - prev, 1.0)
            v, w = saturate(v, w, *self.last_cmd, self._frame_dt, self.limits)
        self._t_prev = t
        # the inactive law follows the active command (feedback of section 5)
        other = self.hom if delta == EPIPOLAR else self.epi
        other_ok = m.h_valid if delta == EPIPOLAR else m.f_valid
        if other.started and other_ok:
            self._align(HOMOGRAPHY if delta == EPIPOLAR else EPIPOLAR, tau, m, v, w)
        self._update_convergence(tau, m, v, w)
        phase = self._phase(tau, delta, active)
        if self.converged:
            v, w, phase = 0.0, 0.0, 'converged'
        if (self.policy.force_degeneracies and not self._rule.latches_on_jumps
                and delta == EPIPOLAR and math.isfinite(g.epipole_jump_px)
                and g.epipole_jump_px > self.policy.epipole_jump_px and m.h_valid
                and tau > self.cfg.T1):
            # unstable epipoles (short baseline): the paper's real-experiment criterion
            self.latched_homography = True
        self._sent(t, act, v, w)
        return ServoOutput(v, w, delta, phase, self.converged, t, self._measured(m),
                           self._desired(tau, m), why, self.estimates)

    def tick(self, now: float) -> Optional[tuple[float, float]]:
        """A command between two frames, at ``now``, from the observer's prediction: for a
        camera slower than the control loop (the paper's robot closed its loop at 0.75 Hz).

        The pose observer carries the base pose from the last frame to ``now`` with the
        commands sent (``core.timeline``); the outputs of the law in force are the last
        frame's measured ones moved on by what that motion changes in them: eq. 3's epipoles
        and eq. 9's h13, h33 at the carried pose less the same at the observer's pose at the
        frame's stamp (the epipoles do not depend on the plane distance, h13 and h33 only
        through ``d_pi / n_z`` in use). The outputs at the observer's pose itself, as before,
        carry the observer's error: one degree of heading is 7 px of epipole, and near the
        goal Table 1's ``L_F^-1`` turns a few pixels into metres per second (its ``rho / sin``),
        so at 0.75 Hz the command jumped at every frame, from the prediction's outputs to the
        measured ones, by up to 1 m/s before saturation. The increment is exact for a correct
        observer and leaves ``now -> stamp`` at the measurement. The law answers them at
        ``now`` on its own trajectory, saturated like a frame's command. None where
        there is nothing to predict from: no frame with act times yet (lockstep), no pose
        observer or no pose yet, no model in force, or the verdict already given. The next
        frame's correction sees these commands from when they acted."""
        if (self.timeline is None or self._last_m is None or self.converged
                or self.delta == NO_MODEL or self.t0 is None
                or self.end_phase is None
                or self.end_phase.pose_estimate is None or self._t_prev is None
                or not now > (self._act_prev if self._act_prev is not None else self._t_prev)):
            return None
        ref = Pose2D(*goal_base_to_camera(self.end_phase.pose_estimate, self.offset))
        self.end_phase.lead(self._t_prev, now, self.timeline)
        pose = self.end_phase.pose(self._last_m)
        cam = Pose2D(*goal_base_to_camera(pose, self.offset))
        m = Measurement(now, **{k: getattr(self._last_m, k)
                                for k in ('e_cx', 'e_tx', 'h13', 'h33', 'H', 'f_valid',
                                          'h_valid')})
        m.H = np.array(m.H, float)
        # the frame's measurement moved on by the motion the observer predicts since its
        # stamp: the observer's own pose is off by its error (a degree of heading is 7 px
        # of epipole), and read as the outputs it jumped the command at every frame
        if m.f_valid:
            (ec, et), (ec0, et0) = epipoles(cam, self.alpha), epipoles(ref, self.alpha)
            m.e_cx, m.e_tx = m.e_cx + ec - ec0, m.e_tx + et - et0
        if m.h_valid:
            d = self.plane_d_over_nz
            (h13, h33) = homography_elements(cam, d, self.alpha)
            (h130, h330) = homography_elements(ref, d, self.alpha)
            m.h13, m.h33 = m.h13 + h13 - h130, m.h33 + h33 - h330
        tau = now - self.t0
        v, w = self._compute(self.delta, tau, m)
        if not (math.isfinite(v) and math.isfinite(w)):
            return None
        if self.limits is not None:
            dt = min(now - self._act_prev, 1.0) if self._act_prev is not None else 0.1
            v, w = saturate(v, w, *self.last_cmd, dt, self.limits)
        self._sent(self._t_prev, now, v, w)
        return v, w

    def _sent(self, t: float, act: float, v: float, w: float) -> None:
        """The command in force from ``act`` on (``t``: its frame's stamp)."""
        self.last_cmd = (v, w)
        if self.timeline is not None:
            self.timeline.add(act, v, w)
            self.timeline.forget_before(t)  # the next frame integrates from this stamp on
            self._act_prev = act

    def _filter(self, m: Measurement) -> Measurement:
        """Alpha-beta tracking of the measured outputs (``output_filter`` = 1: none).

        Each output (e_cx, e_tx and the entries of H) keeps a value and a rate; a frame
        predicts ``y + dy dt`` and corrects by ``alpha`` (``output_filter``) and
        ``beta = alpha^2 / (2 - alpha)`` (critically damped). Unlike a plain low-pass it does
        not lag behind the ramps the desired trajectories ask for, so the noise goes down
        (by about 3x at alpha = 0.15) without the loop slowing. A model restarts from the raw
        value after a frame where it was invalid.
        """
        a = self.cfg.output_filter
        if a >= 1.0:
            return m
        b = a * a / (2.0 - a)
        prev = self._mf

        def track(key, z):
            st = prev.get(key) if prev is not None else None
            dt = m.t - st[2] if st is not None else 0.0
            if st is None or not (0.0 < dt <= 1.0):
                self._mf_next[key] = (z, np.zeros_like(z), m.t)
                return z
            y, dy, _ = st
            pred = y + dy * dt
            r = z - pred
            y, dy = pred + a * r, dy + (b / dt) * r
            self._mf_next[key] = (y, dy, m.t)
            return y

        self._mf_next = {}
        if m.f_valid:
            e = track('e', np.array([m.e_cx, m.e_tx]))
            m.e_cx, m.e_tx = float(e[0]), float(e[1])
        if m.h_valid:
            H = track('H', np.asarray(m.H, float))
            m.H = H
            m.h13, m.h33 = float(H[0, 2]), float(H[2, 2])
        self._mf = self._mf_next
        return m

    def _update_rho(self, m: Measurement) -> None:
        """The distance of the epipolar law (``rho_mode``): measured from H while valid (the
        camera's distance from the target camera, which is what eq. 3's rho is)."""
        c = self.cfg
        if c.rho_mode == 'homography' and m.h_valid:  # 'constant': the law's own -rho
            z = pose_from_homography(m.H, self.alpha, self.plane_d_over_nz)[1]
            if math.isfinite(z):
                self.epi.rho = -max(abs(z), c.rho_min)

    def _start_homography(self, tau: float, m: Measurement) -> None:
        c = self.cfg
        remaining = c.T2 - tau
        if remaining >= c.horizon_min_s:
            self.hom.start(tau, m, T1=max(c.T1 - tau, 0.0) if tau < c.T1 else 0.0,
                           T2=remaining)
        else:
            self.hom.start(tau, m, T1=0.0, T2=c.horizon_min_s)

    def _update_convergence(self, tau: float, m: Measurement, v: float, w: float) -> None:
        """The verdict (:class:`TieredVerdict`) on the homography law's own measure: the end
        phase's observed pose, or h13 and h33 for Table 1's law; live only while that law is
        in force with a valid H."""
        law = self.end_phase if self.end_phase is not None else self.hom
        self.verdict.update(tau, v, w, self.delta == HOMOGRAPHY and m.h_valid,
                            lambda scale: law.at_goal(tau, m, scale))

    def _phase(self, tau: float, delta: int, active) -> str:
        tr = active.traj
        if tr is None:
            return 'idle'
        if delta == HOMOGRAPHY and self.reapproaching:
            return 'reapproach'  # backing off to re-approach (core.endphase.posture)
        if tr.has_pre_phase and tau <= tr.t1:
            return 'pre_phase'
        return 'main' if tau <= tr.t2 else 'final'

    def _measured(self, m: Measurement) -> dict:
        return {'e_cx': m.e_cx, 'e_tx': m.e_tx, 'h13': m.h13, 'h33': m.h33,
                'psi': self.hom.psi, 'focal_scale': self.focal_scale}

    def _desired(self, tau: float, m: Measurement) -> dict:
        out = {'e_cx_d': math.nan, 'e_tx_d': math.nan, 'h13_d': math.nan, 'h33_d': math.nan}
        if self.epi.started:
            D, _ = self.epi.desired(tau, m)
            out['e_cx_d'], out['e_tx_d'] = float(D[0]), float(D[1])
        if self.hom.started:
            D, _ = self.hom.desired(tau, m)
            out['h13_d'], out['h33_d'] = float(D[0]), float(D[1])
        return out

    def _stop(self, t: float, m: Measurement, reason: str) -> ServoOutput:
        self._sent(t, self._act if self._act is not None else t, 0.0, 0.0)
        self._t_prev = t
        phase = 'converged' if self.converged else 'stopped'
        return ServoOutput(0.0, 0.0, NO_MODEL, phase, self.converged, t, self._measured(m),
                           {}, reason, self.estimates)


def schedule_policy(times: Sequence[float], start: int = EPIPOLAR) -> PolicyConfig:
    """Fixed switching schedule (Fig. 8) with degeneracy overrides still in force."""
    return PolicyConfig(name='schedule', schedule_s=tuple(times), schedule_start=start)
