"""Pioneer P3-DX facts (one place) and velocity saturation outside the controllers."""
from __future__ import annotations

from dataclasses import dataclass

WHEEL_DIAMETER_M = 0.195
WHEEL_RADIUS_M = WHEEL_DIAMETER_M / 2.0
TRACK_M = 0.33
BODY_LENGTH_M = 0.455
BODY_WIDTH_M = 0.381
BODY_HEIGHT_M = 0.237
MASS_KG = 9.0
MAX_V_MPS = 1.2
MAX_W_RADPS = 5.2  # 300 deg/s, the P3-DX firmware's default rotational limit


@dataclass(frozen=True)
class VelocityLimits:
    """Bounds on the commanded velocities and accelerations (P3-DX by default)."""

    v_max: float = MAX_V_MPS
    w_max: float = MAX_W_RADPS
    a_max: float = 0.3
    alpha_max: float = 1.0

    def __post_init__(self) -> None:
        for name in ('v_max', 'w_max', 'a_max', 'alpha_max'):
            val = getattr(self, name)
            if not (val > 0.0 and val < float('inf')):
                raise ValueError(f'{name} must be a positive finite number, got {val!r}')


def clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def saturate(v: float, w: float, prev_v: float, prev_w: float, dt: float,
             limits: VelocityLimits) -> tuple[float, float]:
    """Bound (v, w) by the speed limits and the change from (prev_v, prev_w) by acc * dt.

    Non-finite commands become zero: a NaN must never reach the wheels.
    The curvature w / v is kept when the speed bound scales the pair down.
    """
    if not (v == v and w == w) or abs(v) == float('inf') or abs(w) == float('inf'):
        v, w = 0.0, 0.0
    scale = 1.0
    if abs(v) > limits.v_max:
        scale = min(scale, limits.v_max / abs(v))
    if abs(w) > limits.w_max:
        scale = min(scale, limits.w_max / abs(w))
    v, w = v * scale, w * scale
    if dt > 0.0:
        dv, dw = limits.a_max * dt, limits.alpha_max * dt
        v = clamp(v, prev_v - dv, prev_v + dv)
        w = clamp(w, prev_w - dw, prev_w + dw)
    v = clamp(v, -limits.v_max, limits.v_max)
    w = clamp(w, -limits.w_max, limits.w_max)
    return v, w
