"""When a run that cannot progress gives up: ``no_model`` or ``target_lost`` (core.outcome).

A frame "has a model" when the controller had a valid two-view model for it (servo/state
``delta`` >= 0; -1 means none). With ``give_up_s`` of servo time (simulated seconds, the
image stamps) in a row without one, the run ends:

- ``no_model`` if no frame since the start had a model;
- ``target_lost`` if one had, and then none for ``give_up_s`` (the scene left the view, or
  the matches fell away).

The same rule, :class:`GiveUp`, runs in the controller (``core.servo.ServoLoop``), the
synthetic loop, the sim evaluator and both sweeps, so a run ends for the same named reason
everywhere.
"""
from __future__ import annotations

import math
from typing import Optional

from .outcome import check_reason

DEFAULT_GIVE_UP_S = 5.0


class GiveUp:
    """Feed it every frame (``update(t, has_model)``); it answers the reason once it fires."""

    def __init__(self, give_up_s: float = DEFAULT_GIVE_UP_S) -> None:
        if not (give_up_s > 0 and math.isfinite(give_up_s)):
            raise ValueError(f'give_up_s must be a positive number of seconds, got {give_up_s}')
        self.give_up_s = float(give_up_s)
        self.ever_valid = False
        self.since: Optional[float] = None  # first frame of the current run without a model
        self.reason: Optional[str] = None
        self._last = 0.0

    def update(self, t: float, has_model: bool) -> Optional[str]:
        """``t`` in seconds (monotone); the end reason once the rule fires, else None."""
        if self.reason is not None:
            return self.reason
        self._last = t
        if has_model:
            self.ever_valid = True
            self.since = None
            return None
        if self.since is None:
            self.since = t
        if t - self.since >= self.give_up_s - 1e-9:
            self.reason = check_reason('target_lost' if self.ever_valid else 'no_model')
        return self.reason

    @property
    def without_model_s(self) -> float:
        """How long the current stretch without a model has lasted (0 with a model)."""
        return 0.0 if self.since is None else self._last - self.since
