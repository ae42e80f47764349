"""Time as a real robot has it: a deterministic model of the camera's and the pipeline's delay.

On a robot an image's stamp is its exposure time, but the command that answers it acts later:
the image reaches the pipeline after the camera's latency, and the pipeline computes for a
while (a SIFT detection costs 80-200 ms on a 640x480 frame, a tracked frame a few ms). Frames
that arrive while the pipeline is busy are dropped, as the nodes' keep-last-1 sensor-data
queues drop them. A lockstep loop hides all of this; this module replays it exactly, without
a clock, so that a simulated run stays a function of its inputs.

Semantics (``LatencyModel`` + ``FrameClock``), for a camera of rate ``camera_hz``:

- Frame ``k`` (k = 0, 1, ...) is exposed at ``t_k = k * (1 / camera_hz)`` (the period is
  computed once and multiplied, as the lockstep loop did) and arrives at the pipeline's input
  at ``a_k = t_k + camera_s``.
- The pipeline processes one frame at a time. Frame ``k`` starts at ``s_k = max(a_k, free)``,
  where ``free`` is the act time of the frame processed before it (``-inf`` before the
  first), and its command acts at ``t_act_k = s_k + compute_k``: ``compute_k = detect_s``
  where the matcher ran a detection against the target in that frame, ``track_s`` where it
  tracked (``Matches.tracked``). Until ``t_act_k`` the pipeline is busy.
- After frame ``k`` the next frame processed is the newest ``j > k`` whose arrival
  ``a_j <= t_act_k`` (arrived while busy, or at the very instant it became free: the
  keep-last-1 queue holds it, a newer arrival replaces an older one); it starts at once, at
  ``t_act_k``. Where none arrived by then, it is ``k + 1``, started at its arrival. Frames
  between ``k`` and the next processed one are dropped (never processed, never rendered).
- The command of frame ``k`` is applied to the robot at ``t_act_k`` and holds until the next
  command's act time; the servo sees the stamp ``t_k`` (the image stamp clock) and may be told
  ``t_act_k`` (``Pipeline.step(..., now=...)``).

All zeros is the lockstep loop: every frame is processed, at its exposure, and acts at once.
Act times are not rounded here; a world that steps on a physics grid applies a command at its
first substep at or after the act time.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Optional


@dataclass(frozen=True)
class LatencyModel:
    """Delays in seconds: ``camera_s`` from exposure to the pipeline's input; the pipeline's
    compute per frame, ``detect_s`` on a detection frame and ``track_s`` on a tracked frame.
    Frozen and made of floats: picklable, for worker processes."""

    camera_s: float = 0.0
    detect_s: float = 0.0
    track_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ('camera_s', 'detect_s', 'track_s'):
            val = getattr(self, name)
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val >= 0.0):
                raise ValueError(f'latency {name} must be finite and >= 0 s, got {val!r}')
            object.__setattr__(self, name, float(val))

    @property
    def is_zero(self) -> bool:
        """No delay at all: the lockstep loop."""
        return self.camera_s == 0.0 and self.detect_s == 0.0 and self.track_s == 0.0

    def compute_s(self, tracked: bool) -> float:
        """The pipeline's compute on one frame: tracked or detected (``Matches.tracked``)."""
        return self.track_s if tracked else self.detect_s


@dataclass(frozen=True)
class Scheduled:
    """One processed frame: its exposure index and times (s), and the frames dropped just
    before it (since the frame processed before it)."""

    index: int
    t_exposure: float
    t_arrival: float
    t_start: float
    t_act: float
    dropped: int
    tracked: bool


class FrameClock:
    """The schedule of the module docstring, one processed frame at a time.

    The compute of a frame is known only once the matcher has run on it (detected or
    tracked), so the schedule is built online: ``act_time(k, tracked)`` says when frame
    ``k``'s command would act (without changing anything), ``processed(k, tracked)`` records
    that frame ``k`` was processed and returns its :class:`Scheduled`, and ``next_index``
    says which frame comes next.
    """

    def __init__(self, model: LatencyModel, camera_hz: float) -> None:
        if not (math.isfinite(camera_hz) and camera_hz > 0.0):
            raise ValueError(f'camera_hz must be positive and finite, got {camera_hz!r}')
        self.model = model
        self.period = 1.0 / float(camera_hz)
        self.free_at = -math.inf   # the act time of the last processed frame
        self.last: Optional[int] = None

    def exposure(self, k: int) -> float:
        """Frame ``k``'s exposure time (its stamp)."""
        return k * self.period

    def arrival(self, k: int) -> float:
        """Frame ``k``'s arrival at the pipeline's input."""
        return self.exposure(k) + self.model.camera_s

    def start_time(self, k: int) -> float:
        """When the pipeline starts on frame ``k``: its arrival, or the free time if later."""
        return max(self.arrival(k), self.free_at)

    def act_time(self, k: int, tracked: bool) -> float:
        """When frame ``k``'s command acts, were it processed now (nothing changes)."""
        return self.start_time(k) + self.model.compute_s(tracked)

    def next_index(self) -> int:
        """The next frame to process: the newest that arrived by the free time (keep-last-1),
        else the one after the last processed (0 before any)."""
        if self.last is None:
            return 0
        k = self.last
        # the newest j with arrival(j) <= free_at, from an estimate corrected on the exact
        # arrival expression (so that the test agrees with arrival() bit for bit)
        j = max(k, int(math.floor((self.free_at - self.model.camera_s) / self.period)))
        while self.arrival(j + 1) <= self.free_at:
            j += 1
        while j > k and self.arrival(j) > self.free_at:
            j -= 1
        return j if j > k else k + 1

    def processed(self, k: int, tracked: bool) -> Scheduled:
        """Record that frame ``k`` (which must be ``next_index()``) was processed."""
        want = self.next_index()
        if k != want:
            raise ValueError(f'frame {k} processed where the schedule says frame {want}')
        dropped = k - (self.last + 1 if self.last is not None else 0)
        rec = Scheduled(k, self.exposure(k), self.arrival(k), self.start_time(k),
                        self.act_time(k, tracked), dropped, bool(tracked))
        self.free_at = rec.t_act
        self.last = k
        return rec


def schedule(model: LatencyModel, camera_hz: float, tracked: Iterable[bool],
             n_frames: int) -> list[Scheduled]:
    """The processed frames among exposures ``0 .. n_frames - 1``, where the i-th processed
    frame is tracked or detected as ``tracked[i]`` says (the matcher's choice depends on the
    frames it has seen, not on the exposure index); stops when ``tracked`` runs out."""
    clock = FrameClock(model, camera_hz)
    out: list[Scheduled] = []
    for kind in tracked:
        k = clock.next_index()
        if k >= n_frames:
            break
        out.append(clock.processed(k, kind))
    return out
