"""Which frames' H are eq. 9's: a plane facing the target camera (``n_x = 0``).

The focal-length estimate and the learnt plane distance both read H's position as eq. 9
does, so both take only the frames whose plane faces the target camera as evidence, each to
its own limits (``focal.FOCAL_MAX_TILT``, ``plane.SCALE_MAX_TILT``).
"""
from __future__ import annotations

from ..controllers import Measurement
from ..models import plane_tilt


def facing(m: Measurement, limits: tuple[float, float]) -> bool:
    """H's plane faces the target camera as eq. 9 assumes, to within ``limits`` of
    :func:`core.models.plane_tilt`; True where F is degenerate (a planar scene: there H is
    the scene), False where the views cannot tell (NaN)."""
    return not m.f_valid or all(abs(q) <= lim for q, lim
                                in zip(plane_tilt(m.H, m.e_cx), limits))
