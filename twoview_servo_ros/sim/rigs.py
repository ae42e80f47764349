"""Rigs: a robot's camera, clock and base as the simulator makes them, by name or file.

A rig is the TRUTH of a simulated run: where the camera sits on the base and how it is
turned (``mount``, ``core.mount.MountConfig``), its image size, field of view and lens
(``camera``), when its frames are exposed and how late their commands act (``clock``, the
latency model of ``core.latency``), how the base follows ``cmd_vel`` (``base``: a first-order
lag and wheel slip), the image profile (``sim.image_profiles``) and, where its rate needs it,
the servo's timing (``servo``: T1, T2, duration).

What the nodes BELIEVE comes from their parameters and ``camera_info``, never from here. By
default the belief matches the rig: :meth:`Rig.belief` is the params overlay (``mount.*``
and the servo's timing) that a run lays under the user's own params file, and the
simulator's ``camera_info`` carries the lens. A sweep option can make the belief wrong on
purpose (``belief_error``), as the paper's Fig. 10 does for the intrinsics.

Named rigs (``assets/rigs/<name>.yaml``, the same keys as a user's rig file):

- ``ideal``: the paper's camera on the axle, level, pinhole, 10 Hz in lockstep, a base that
  follows every command at once (today's figures stay comparable);
- ``typical``: a robot of today: 0.20 m ahead of the axle, 0.35 m high, pitched 8 deg down,
  a 90 deg lens with barrel distortion, 15 Hz, 100 ms late, the realistic image profile, a
  base lag of 0.15 s;
- ``harsh``: 0.30 m ahead and 3 cm aside, pitched 15 deg and rolled 1.5 deg, a 120 deg
  fisheye, 5 Hz, 250 ms late, the harsh profile, a 0.3 s lag and 5 % wheel slip;
- ``paper``: the paper's Pioneer (section 7.2): 480x240 images, 60 deg, the camera level on
  top (0.5 m), a 0.75 Hz loop, 100 ms late.

A rig file with an unknown key or a value out of range is refused by name (``ValueError``;
exit 2 from the command line), as a params file is.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional, Union

import yaml

from ..core.lens import Lens, lens_error
from ..core.mount import MountConfig
from .image_profiles import PROFILES

RIG_DIR = Path(__file__).resolve().parent / 'assets' / 'rigs'
RIG_NAMES = ('ideal', 'typical', 'harsh', 'paper')


@dataclass(frozen=True)
class CameraRig:
    """The delivered image: size (px), horizontal field of view (deg) and lens."""

    width: int = 640
    height: int = 480
    hfov_deg: float = 60.0
    distortion_model: str = ''
    d: tuple[float, ...] = ()

    @property
    def lens(self) -> Lens:
        return Lens.from_camera_info(self.distortion_model, self.d)


@dataclass(frozen=True)
class ClockRig:
    """``camera_hz``: the exposure rate; ``latency_s``: exposure to the pipeline's input;
    ``detect_s``, ``track_s``: the pipeline's compute on a detection and a tracked frame
    (``core.latency.LatencyModel``); all zero is lockstep."""

    camera_hz: float = 10.0
    latency_s: float = 0.0
    detect_s: float = 0.0
    track_s: float = 0.0


@dataclass(frozen=True)
class BaseRig:
    """The base's first-order lag (s) and wheel slip (sigma of the speed factor, held
    ``slip_hold_s``)."""

    time_constant_s: float = 0.0
    slip_sigma: float = 0.0
    slip_hold_s: float = 0.5


@dataclass(frozen=True)
class ServoRig:
    """The servo's timing for the rig's rate (None: the params file's); ``duration_s``: how
    long a run may take (None: 1.5 T2)."""

    T1: Optional[float] = None
    T2: Optional[float] = None
    duration_s: Optional[float] = None


#: (section, field) -> closed range
RANGES: dict[tuple[str, str], tuple[float, float]] = {
    ('camera', 'width'): (16, 4096), ('camera', 'height'): (16, 4096),
    ('camera', 'hfov_deg'): (10.0, 170.0),
    ('clock', 'camera_hz'): (0.5, 60.0), ('clock', 'latency_s'): (0.0, 2.0),
    ('clock', 'detect_s'): (0.0, 2.0), ('clock', 'track_s'): (0.0, 2.0),
    ('base', 'time_constant_s'): (0.0, 2.0), ('base', 'slip_sigma'): (0.0, 0.5),
    ('base', 'slip_hold_s'): (0.01, 60.0),
    ('servo', 'T1'): (0.0, 1000.0), ('servo', 'T2'): (0.1, 2000.0),
    ('servo', 'duration_s'): (1.0, 10000.0),
}


@dataclass(frozen=True)
class Rig:
    """A named set of camera, mount, clock, base, image profile and servo timing."""

    name: str = 'ideal'
    camera: CameraRig = field(default_factory=CameraRig)
    mount: MountConfig = field(default_factory=MountConfig)
    clock: ClockRig = field(default_factory=ClockRig)
    base: BaseRig = field(default_factory=BaseRig)
    image_profile: str = 'clean'
    servo: ServoRig = field(default_factory=ServoRig)

    @property
    def lockstep(self) -> bool:
        c = self.clock
        return c.latency_s == 0.0 and c.detect_s == 0.0 and c.track_s == 0.0

    def belief(self, error: Optional[dict[str, float]] = None) -> dict:
        """The params overlay (a ``/**`` document) that makes the nodes believe this rig:
        its mount and, where set, its servo timing. ``error``: ``{'mount.pitch_deg': 1.0,
        ...}`` added to the believed values (a calibration error on purpose)."""
        flat: dict[str, Any] = {f'mount.{f.name}': float(getattr(self.mount, f.name))
                                for f in dataclasses.fields(MountConfig)}
        for key in ('T1', 'T2'):
            val = getattr(self.servo, key)
            if val is not None:
                flat[f'controller.{key}'] = float(val)
        for key, delta in (error or {}).items():
            if key not in flat:
                raise ValueError(f'belief error on {key!r}: not a believed value '
                                 f'{_nearest(key, flat)}')
            flat[key] = flat[key] + float(delta)
        nested: dict[str, Any] = {}
        for key, val in flat.items():
            sec, name = key.split('.', 1)
            nested.setdefault(sec, {})[name] = val
        return {'/**': {'ros__parameters': nested}}

    def params_document(self, error: Optional[dict[str, float]] = None) -> dict:
        """The params file of a node graph on this rig: the nodes' belief (``/**``,
        :meth:`belief`) and the simulator's truth (``/p3dx_sim``: the camera, its mount,
        lens, rate and delay, the base, the image profile). The camera's compute is the
        nodes' own there; its delay is ``camera_latency_s``."""
        doc = self.belief(error)
        cam = self.camera
        doc['/p3dx_sim'] = {'ros__parameters': {
            'camera': {'width': int(cam.width), 'height': int(cam.height),
                       'hfov_deg': float(cam.hfov_deg),
                       'distortion_model': cam.distortion_model,
                       'd': [float(v) for v in cam.d] or [0.0]},
            'mount': {f.name: float(getattr(self.mount, f.name))
                      for f in dataclasses.fields(MountConfig)},
            'base': {'time_constant_s': float(self.base.time_constant_s),
                     'slip_sigma': float(self.base.slip_sigma)},
            'camera_rate_hz': float(self.clock.camera_hz),
            'camera_latency_s': float(self.clock.latency_s),
            'image_profile': self.image_profile}}
        return doc


_SECTIONS = {'camera': CameraRig, 'mount': MountConfig, 'clock': ClockRig, 'base': BaseRig,
             'servo': ServoRig}
_TOP = ('name', 'image_profile', *_SECTIONS)


def _nearest(name: str, names) -> str:
    close = difflib.get_close_matches(name, list(names), n=1)
    return f"(did you mean '{close[0]}'?)" if close else ''


def _number(where: str, val: Any, want_int: bool) -> Union[int, float]:
    if isinstance(val, bool) or not isinstance(val, (int, float)):
        raise ValueError(f'{where} must be a number, got {val!r}')
    if want_int and not float(val).is_integer():
        raise ValueError(f'{where} must be an integer, got {val!r}')
    return int(val) if want_int else float(val)


def rig_from_dict(doc: dict, where: str = 'rig') -> Rig:
    """A rig from its YAML document (every key checked, by name)."""
    if not isinstance(doc, dict):
        raise ValueError(f'{where}: the top level must be a mapping')
    errs: list[str] = []
    for key in doc:
        if key not in _TOP:
            errs.append(f"unknown key '{key}' in {where} {_nearest(str(key), _TOP)}".rstrip())
    kwargs: dict[str, Any] = {}
    for sec, cls in _SECTIONS.items():
        body = doc.get(sec, {}) or {}
        if not isinstance(body, dict):
            errs.append(f'{where}: {sec} must be a mapping')
            continue
        fields = {f.name: f for f in dataclasses.fields(cls)}
        vals: dict[str, Any] = {}
        for key, val in body.items():
            name = f'{sec}.{key}'
            if key not in fields:
                errs.append(f"unknown key '{name}' in {where} "
                            f"{_nearest(name, [f'{sec}.{k}' for k in fields])}".rstrip())
                continue
            try:
                if key == 'distortion_model':
                    vals[key] = str(val or '')
                elif key == 'd':
                    if not isinstance(val, (list, tuple)):
                        raise ValueError(f'{name} must be a list of numbers, got {val!r}')
                    vals[key] = tuple(_number(name, v, False) for v in val)
                elif val is None and sec == 'servo':
                    vals[key] = None
                else:
                    default = fields[key].default
                    vals[key] = _number(name, val, isinstance(default, int)
                                        and not isinstance(default, bool))
                    lo_hi = RANGES.get((sec, key))
                    if lo_hi and not (math.isfinite(vals[key])
                                      and lo_hi[0] <= vals[key] <= lo_hi[1]):
                        raise ValueError(f'{name} must be in [{lo_hi[0]:g}, {lo_hi[1]:g}], '
                                         f'got {val!r}')
            except ValueError as exc:
                errs.append(f'{exc} (in {where})')
        try:
            kwargs[sec] = cls(**vals)
        except (TypeError, ValueError) as exc:
            errs.append(f'{sec}: {exc} (in {where})')
    cam = kwargs.get('camera')
    if cam is not None:
        err = lens_error(cam.distortion_model, cam.d)
        if err:
            errs.append(f'camera: {err} (in {where})')
    servo = kwargs.get('servo')
    if servo is not None and servo.T1 is not None and servo.T2 is not None \
            and not servo.T1 < servo.T2:
        errs.append(f'servo: T1 ({servo.T1}) must be smaller than T2 ({servo.T2}) (in {where})')
    profile = doc.get('image_profile', 'clean')
    if profile not in PROFILES:
        errs.append(f"image_profile {profile!r} in {where}: one of {sorted(PROFILES)}")
    if errs:
        raise ValueError('; '.join(errs))
    return Rig(name=str(doc.get('name', where)), image_profile=str(profile), **kwargs)


def load_rig(name_or_path: Union[str, Path, Rig]) -> Rig:
    """A named rig (:data:`RIG_NAMES`) or a rig YAML file."""
    if isinstance(name_or_path, Rig):
        return name_or_path
    text = str(name_or_path)
    path = RIG_DIR / f'{text}.yaml' if text in RIG_NAMES else Path(text)
    if not path.is_file():
        raise ValueError(f"unknown rig {text!r}: one of {', '.join(RIG_NAMES)} or a rig "
                         f"YAML file {_nearest(text, RIG_NAMES)}".rstrip())
    try:
        doc = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f'cannot read rig file {path}: {exc}') from exc
    doc.setdefault('name', text if text in RIG_NAMES else path.stem)
    return rig_from_dict(doc, where=f'rig {text}')
