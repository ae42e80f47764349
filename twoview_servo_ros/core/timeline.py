"""Time as a robot has it: the commands sent, from when each acts, and gains per second.

In lockstep a frame's command acts at the frame's own stamp, so "the command in force since
the last frame" is the last one sent. On a robot an image's stamp is its exposure, and the
command computed from it acts later (the camera's delay plus the pipeline's compute): between
two stamps the base ran on older commands, each from its own act time. The observer must
integrate those (:meth:`CommandTimeline.pieces`), and the law must act on the pose at the
time its command takes over, not at the exposure (the lead: ``core.controllers``).

The correction gains of the filters (the pose observer's, psi's) were tuned per frame at
10 Hz; :func:`gain_for` turns such a gain into the one for another frame period, so that a
15 Hz or 0.75 Hz camera is corrected as fast per second as the 10 Hz one (psi's rate).
The pose observer's gains average the noise of H's pose, which is per frame, not per
second: :func:`noise_gain_for` keeps the balance of that noise and the drift per second.
"""
from __future__ import annotations

import bisect
import math

#: the frame period the per-frame gains of ``ControllerConfig`` were tuned at (10 Hz)
REFERENCE_PERIOD_S = 0.1
# Frames further apart than this are not bridged by prediction: the robot was stopped from
# outside (the controller node's watchdog zeroes it and says so), or the clock jumped.
MAX_PREDICT_S = 5.0


def gain_for(gain: float, dt: float) -> float:
    """A correction gain tuned per :data:`REFERENCE_PERIOD_S` frame, for a frame ``dt``
    seconds after the last: ``1 - (1 - gain)^(dt / 0.1)``, the same decay per second. A
    frame period within a microsecond of the reference keeps the gain as it is (the 10 Hz
    runs stay bit for bit what they were)."""
    if abs(dt - REFERENCE_PERIOD_S) < 1e-6 or not (dt > 0.0 and math.isfinite(dt)):
        return gain
    if gain >= 1.0:
        return 1.0
    return 1.0 - (1.0 - gain) ** (dt / REFERENCE_PERIOD_S)


def noise_gain_for(gain: float, dt: float) -> float:
    """A correction gain of a filter that averages per-frame measurement noise, tuned per
    :data:`REFERENCE_PERIOD_S` frame, for a frame ``dt`` seconds after the last.

    :func:`gain_for` keeps the decay per second, which is right for a lag but not for
    noise: a 0.75 Hz frame then weighs what thirteen 10 Hz frames weighed together, and
    its noise is one frame's, not the thirteen's average (at 0.75 Hz the observer took 75 %
    of each frame's H pose and 99 % of its heading; one H of a rendered frame near the goal
    with its heading 3.5 deg off moved the observed lateral position by 40 cm). This is the
    steady-state gain ``K`` of a Kalman filter of a random walk measured with a fixed noise
    per frame: ``K^2 / (1 - K) = q dt / r``, the diffusion ``q`` per second and the
    measurement variance ``r`` per frame, their ratio read from the gain ``g`` tuned at the
    reference period (``q 0.1 / r = g^2 / (1 - g)``). Per frame it grows like ``sqrt(dt)``,
    not ``dt``: 0.1 -> 0.32 and 0.3 -> 0.71 at 0.75 Hz (``gain_for``: 0.75 and 0.99). A
    frame period within a microsecond of the reference keeps the gain as it is (the 10 Hz
    runs stay bit for bit what they were); ``gain >= 1`` (no filtering) stays 1."""
    if abs(dt - REFERENCE_PERIOD_S) < 1e-6 or not (dt > 0.0 and math.isfinite(dt)):
        return gain
    if gain >= 1.0:
        return 1.0
    if gain <= 0.0:
        return 0.0
    c = gain * gain / (1.0 - gain) * (dt / REFERENCE_PERIOD_S)  # q dt / r
    return 0.5 * (math.sqrt(c * c + 4.0 * c) - c)  # the root in (0, 1) of K^2 + c K - c


class CommandTimeline:
    """The commands sent, each ``(t_act, v, w)``: piecewise constant from its act time on.

    Times are on the image-stamp clock (s). A command added with an act time earlier than the
    last one replaces the later ones (a halt: the robot was stopped from then on).
    """

    def __init__(self) -> None:
        self._t: list[float] = []
        self._vw: list[tuple[float, float]] = []

    def __len__(self) -> int:
        return len(self._t)

    def add(self, t_act: float, v: float, w: float) -> None:
        i = bisect.bisect_left(self._t, t_act)
        del self._t[i:], self._vw[i:]
        self._t.append(float(t_act))
        self._vw.append((float(v), float(w)))

    def at(self, t: float) -> tuple[float, float]:
        """The command in force at ``t`` (zero before the first)."""
        i = bisect.bisect_right(self._t, t) - 1
        return self._vw[i] if i >= 0 else (0.0, 0.0)

    def pieces(self, t0: float, t1: float) -> list[tuple[float, float, float, float]]:
        """``(t_end, dt, v, w)`` of each constant piece over ``[t0, t1]``, in order."""
        out = []
        t = t0
        i = bisect.bisect_right(self._t, t0)
        while t < t1:
            t_next = min(self._t[i], t1) if i < len(self._t) else t1
            v, w = self.at(t)
            out.append((t_next, t_next - t, v, w))
            t = t_next
            i += 1
        return out

    def forget_before(self, t: float) -> None:
        """Drop what no later interval can need: every command superseded before ``t``."""
        i = bisect.bisect_right(self._t, t) - 1
        if i > 0:
            del self._t[:i], self._vw[:i]
