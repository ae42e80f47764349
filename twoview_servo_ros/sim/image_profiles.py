"""Camera realism for rendered images: sensor noise, blur, JPEG, a lighting change.

TinyRenderer's frames are clean: no noise, no blur, no compression, and the light never
changes between teaching (the target capture) and homing. Those are what break homing on a
real robot, so a profile degrades each frame the way a camera would, in this order:

1. exposure and lighting, per ``phase``: the ``target`` phase is the reference; in the
   ``homing`` phase a gain, a gamma and a horizontal light gradient (a window on one side)
   change the brightness, as the light changes between teaching and homing;
2. optical blur (Gaussian, ``blur_sigma_px``);
3. sensor noise: Gaussian read noise plus shot noise growing with the brightness (8-bit
   levels);
4. a JPEG round trip at ``jpeg_quality`` (what a compressed camera stream carries).

The one entry point is :func:`apply_profile`; its ``rng`` draws the noise, so a frame is
reproducible from (seed, frame index) with :func:`frame_rng`. No rclpy, no pybullet.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Union

import cv2
import numpy as np

PHASES = ('target', 'homing')


@dataclass(frozen=True)
class ImageProfile:
    """What a profile does to a frame (8-bit levels, pixels)."""

    name: str
    noise_sigma: float = 0.0       # Gaussian read noise, levels
    shot_noise: float = 0.0        # extra sigma at full brightness, levels (sqrt law)
    blur_sigma_px: float = 0.0
    jpeg_quality: int = 0          # 0: no JPEG round trip
    homing_gain: float = 1.0       # exposure of the homing phase relative to the target's
    homing_gamma: float = 1.0
    homing_gradient: float = 0.0   # brightness change from the left to the right edge


PROFILES: dict[str, ImageProfile] = {
    'clean': ImageProfile('clean'),
    'realistic': ImageProfile('realistic', noise_sigma=2.0, shot_noise=2.0, blur_sigma_px=0.6,
                              jpeg_quality=85, homing_gain=0.85, homing_gamma=1.1,
                              homing_gradient=0.15),
    'harsh': ImageProfile('harsh', noise_sigma=5.0, shot_noise=5.0, blur_sigma_px=1.2,
                          jpeg_quality=40, homing_gain=0.65, homing_gamma=1.3,
                          homing_gradient=0.35),
}


def get_profile(profile: Union[str, ImageProfile]) -> ImageProfile:
    """A profile by name (``clean``, ``realistic``, ``harsh``) or itself."""
    if isinstance(profile, ImageProfile):
        return profile
    try:
        return PROFILES[profile]
    except KeyError:
        raise ValueError(f'unknown image profile {profile!r} (one of {sorted(PROFILES)})'
                         ) from None


def frame_rng(seed: int, frame: int, run: Optional[int] = None) -> np.random.Generator:
    """The noise generator of frame ``frame`` of a run seeded ``seed``.

    ``run`` tells apart the runs of one seed (the rendered sweep's run index), whose noise
    then differs; None is the simulator node's single run.
    """
    key = [int(seed), int(frame)] if run is None else [int(seed), int(run), int(frame)]
    return np.random.default_rng(key)


def _lighting(img: np.ndarray, p: ImageProfile) -> np.ndarray:
    w = img.shape[1]
    ramp = 1.0 + p.homing_gradient * (np.linspace(-0.5, 0.5, w, dtype=np.float32))
    shape = (1, w) + (1,) * (img.ndim - 2)
    x = np.clip(img / 255.0, 0.0, 1.0) ** p.homing_gamma
    return x * (255.0 * p.homing_gain) * ramp.reshape(shape)


def apply_profile(rgb: np.ndarray, profile: Union[str, ImageProfile],
                  rng: np.random.Generator, phase: str = 'homing') -> np.ndarray:
    """A camera-like copy of ``rgb`` (H, W, 3) or (H, W) uint8, same shape and dtype.

    ``phase``: ``target`` (the teaching capture, the reference exposure) or ``homing``
    (the lighting of the profile's homing phase). ``rng`` draws the noise (see
    :func:`frame_rng`); the same rng state gives the same image. ``clean`` returns ``rgb``.
    """
    p = get_profile(profile)
    if phase not in PHASES:
        raise ValueError(f'phase must be one of {PHASES}, got {phase!r}')
    img = np.asarray(rgb)
    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise ValueError(f'expected a uint8 (H, W) or (H, W, C) image, got {img.dtype} '
                         f'{img.shape}')
    if p == PROFILES['clean']:
        return img
    x = img.astype(np.float32)
    if phase == 'homing' and (p.homing_gain != 1.0 or p.homing_gamma != 1.0
                              or p.homing_gradient != 0.0):
        x = _lighting(x, p)
    if p.blur_sigma_px > 0:
        x = cv2.GaussianBlur(x, (0, 0), p.blur_sigma_px)
    if p.noise_sigma > 0 or p.shot_noise > 0:
        sigma = p.noise_sigma + p.shot_noise * np.sqrt(np.clip(x, 0.0, 255.0) / 255.0)
        x = x + sigma * rng.standard_normal(x.shape, dtype=np.float32)
    out = np.clip(np.rint(x), 0, 255).astype(np.uint8)
    if p.jpeg_quality > 0:
        out = jpeg_round_trip(out, p.jpeg_quality)
    return out


def jpeg_round_trip(img: np.ndarray, quality: int) -> np.ndarray:
    """Encode ``img`` (RGB or grey uint8) as JPEG at ``quality`` and decode it again."""
    rgb = img.ndim == 3
    bgr = cv2.cvtColor(img, cv2.COLOR_RGB2BGR) if rgb else img
    ok, buf = cv2.imencode('.jpg', bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError('JPEG encoding failed')
    dec = cv2.imdecode(buf, cv2.IMREAD_COLOR if rgb else cv2.IMREAD_GRAYSCALE)
    return cv2.cvtColor(dec, cv2.COLOR_BGR2RGB) if rgb else dec
