"""The per-frame servo step shared by the controller node and the offline replay.

One place for what happens to each geometry: the servo clock is the geometry's source image
stamp (seconds), so a live run, a lockstep simulation and a replay of its bag compute the same
commands; saturation to the robot's limits happens inside :class:`SwitchingController` on that
clock. Before :meth:`ServoLoop.start` every frame is answered with zero velocity.
"""
from __future__ import annotations

import math
from typing import Any, Optional

from .controllers import NO_OFFSET, Offset, check_offset
from .geometry_types import TwoViewGeometry
from .giveup import GiveUp
from .p3dx import VelocityLimits
from .switching import ServoOutput, SwitchingController

# ServoOutput.phase -> the phase names of the servo/state layout (layouts.SERVO_PHASES)
PHASES = {'idle': 'idle', 'pre_phase': 'pre', 'main': 'tracking', 'final': 'final',
          'converged': 'final', 'stopped': 'stopped', 'reapproach': 'reapproach'}
REQUIRED_FINITE = ('stamp', 't_servo', 'v', 'w')


class ServoLoop:
    """A :class:`SwitchingController` with start/stop and the servo/state record.

    ``offset``: the camera's optical centre ``(forward_m, left_m)`` from the axle midpoint in
    ``base_link`` (REP 103: x forward, y left), the camera level and looking along the
    heading (a rotation is removed before the estimator); kept through :meth:`reconfigure`.
    """

    def __init__(self, controller_cfg: Any, policy_cfg: Any, alpha_x: float,
                 limits: VelocityLimits = VelocityLimits(),
                 offset: Offset = NO_OFFSET) -> None:
        self.controller_cfg = controller_cfg
        self.policy_cfg = policy_cfg
        self.alpha_x = float(alpha_x)
        self.limits = limits
        self.offset = check_offset(offset)
        self.ctrl = self._make()
        self.started = False
        self.end_reason = ''
        self._give_up = GiveUp(controller_cfg.give_up_s)

    def _make(self) -> SwitchingController:
        return SwitchingController(self.controller_cfg, self.alpha_x, self.policy_cfg,
                                   self.limits, offset=self.offset)

    def reconfigure(self, controller_cfg: Any, policy_cfg: Any,
                    offset: Optional[Offset] = None) -> None:
        """New gains restart the servo: its trajectories were planned with the old ones.
        The camera offset stays unless ``offset`` is given."""
        self.controller_cfg, self.policy_cfg = controller_cfg, policy_cfg
        if offset is not None:
            self.offset = check_offset(offset)
        self.ctrl = self._make()

    def set_offset(self, offset: Offset) -> bool:
        """Take a new camera offset before the start only, like :meth:`set_alpha`."""
        off = check_offset(offset)
        if self.started or off == self.offset:
            return False
        self.offset = off
        self.ctrl = self._make()
        return True

    def set_alpha(self, alpha_x: float) -> bool:
        """Take new intrinsics before the start only (a running servo keeps its gains)."""
        if self.started or float(alpha_x) == self.alpha_x:
            return False
        self.alpha_x = float(alpha_x)
        self.ctrl = self._make()
        return True

    def start(self) -> None:
        self.ctrl = self._make()
        self.started = True
        self.end_reason = ''
        self._give_up = GiveUp(self.controller_cfg.give_up_s)

    def stop(self) -> None:
        self.started = False
        self.halted()

    def abort(self, reason: str) -> None:
        """End the run now for ``reason`` (``core.outcome.END_REASONS``, e.g. ``bad_camera``):
        every later frame is answered with zero, and servo/state says why."""
        from .outcome import check_reason
        self.end_reason = check_reason(reason)
        self.halted()

    def halted(self) -> None:
        """The robot was stopped from outside (watchdog, stop service): ramp up from zero."""
        self.ctrl.last_cmd = (0.0, 0.0)
        self.ctrl._t_prev = None

    def pose_estimate(self) -> Optional[tuple[float, float, float]]:
        """The controller's estimate of the robot pose (x, z, phi) in the target frame (paper
        frame, m, m, rad), from the images only; None while it has none (before the start,
        before a valid H, or with Table 1's law, which keeps no pose). With a camera
        ``offset`` it is the BASE pose in the goal-base frame: origin at the goal base pose,
        the target camera's axes (``core.controllers.camera_to_goal_base``)."""
        if not self.started:
            return None
        return self.ctrl.pose_estimate

    def step(self, g: TwoViewGeometry, now: Optional[float] = None
             ) -> tuple[float, float, dict, Optional[ServoOutput]]:
        """(v, w, servo-state dict, controller output or None before the start).

        ``now``: when the command will act, on the image-stamp clock (the camera's delay and
        the compute after ``g.stamp``); None: at the stamp (lockstep). See
        ``SwitchingController.step``."""
        if not self.started or self.end_reason:
            return 0.0, 0.0, self.state(g.stamp, None, 0.0, 0.0), None
        out = self.ctrl.step(g.stamp, g, now)
        v, w = (0.0, 0.0) if out.converged else (out.v, out.w)
        lost = self._give_up.update(g.stamp, out.delta >= 0)  # it counts from its own first frame
        if out.converged:
            self.end_reason = 'converged'
        elif lost:
            self.end_reason = lost
            v = w = 0.0
            self.halted()
        return v, w, self.state(g.stamp, out, v, w), out

    def tick(self, now: float) -> Optional[tuple[float, float]]:
        """A command between two frames from the observer's prediction, or None
        (``SwitchingController.tick``); nothing before the start or after the end."""
        if not self.started or self.end_reason:
            return None
        return self.ctrl.tick(now)

    def state(self, stamp: float, out: Optional[ServoOutput], v: float, w: float) -> dict:
        t0 = self.ctrl.t0
        s = {'stamp': stamp, 't_servo': 0.0 if t0 is None else stamp - t0, 'v': v, 'w': w,
             'converged': self.end_reason == 'converged', 'delta': -1, 'phase': 'idle',
             'end_reason': self.end_reason}
        if out is not None:
            s.update(out.measured)
            s.update(out.desired)
            s.update(out.estimates)
            s['delta'] = int(out.delta)
            s['phase'] = PHASES.get(out.phase, 'tracking')
            s['converged'] = bool(out.converged)
        else:
            # after the end (or a stop) the run's estimates stay on view; NaN before a start
            s.update(self.ctrl.estimates)
            if self.end_reason or (not self.started and t0 is not None):
                s['phase'] = 'final' if self.end_reason == 'converged' else 'stopped'
        return {k: (math.nan if isinstance(x, float) and not math.isfinite(x)
                    and k not in REQUIRED_FINITE else x) for k, x in s.items()}
