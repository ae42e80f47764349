"""The epipolar and homography controllers of Table 1 and the switching controller (section 5).

A controller maps measured outputs and time to (v, w); it knows the camera only through
``alpha_x`` and never sees a pose. The laws' outputs are unbounded: saturation to the robot's
limits happens once, in :class:`core.switching.SwitchingController` (:func:`core.p3dx.saturate`).

Velocity continuity at a switch (section 5): the inactive controller is kept aligned with the
active one. Given the active command (v, w), the inactive controller's ``nu = L (v, w)`` is the
input it would need, and the desired value ``D' = y + (nu - dD/dt) / k`` makes its own law
return exactly (v, w). The difference ``D' - D`` is an offset on its desired trajectory; once it
becomes active, the offset fades out with a half-cosine over ``blend_s`` (zero slope at the
switch, so (v, w) is continuous, and zero at the end, so the final values are the paper's).

The camera off the axle (``offset = (l, s)``, metres forward and left of the axle midpoint in
``base_link``, the camera level and looking along the heading; ``core.mount``): eq. 2 moves
the base, and the camera centre ``c = b + l h(phi) + s left(phi)``, with the heading
``h = (-sin phi, cos phi)`` and the left ``left = (-cos phi, -sin phi)`` of the paper frame,
moves with ``dc/dt = (v - s w) h + l w left`` (``dh/dphi = left``, ``dleft/dphi = -h``): a
forward speed ``v - s w`` and a sideways (left) speed ``l w``. The two-view models (eq. 3,
7-9) are the camera's, so each law's outputs obey ``dy/dt = L (v - s w, w) + J_left l w``,
``L`` Table 1's matrix and ``J_left`` the outputs' derivative for a sideways camera motion at
fixed heading: ``dy/dt = L N (v, w)`` with ``N = [[1, -s + l q0], [0, 1 + l q1]]`` and
``q = L^-1 J_left`` (the laws' docstrings). The target image was taken with the same mount
at the goal, so the goal base pose is ``(x, z) = (s, -l)``, heading 0, in the target
camera's frame, and reaching the taught camera pose is reaching the taught base pose.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .frames import wrap_angle
from .geometry_types import TwoViewGeometry
from .giveup import DEFAULT_GIVE_UP_S
from .models import focal_evidence, plane_tilt, pose_from_homography
from .ranges import range_errors
from .scale import PlaneScaleEstimator, ScaleEstimate
from .timeline import MAX_PREDICT_S, CommandTimeline, gain_for, noise_gain_for
from .trajectories import EpipolarTrajectory, HomographyTrajectory, cosine_decay

EPIPOLAR = 1   # delta = 1 in the paper
HOMOGRAPHY = 0  # delta = 0
NO_MODEL = -1


# The focal estimate (``focal_online``) is used once its evidence is this many times the
# configured value's weight (``focal_prior``): ten frames at 28 deg; an approach gathers
# hundreds.
FOCAL_LATCH_EVIDENCE = 10.0
# A frame is focal evidence when its plane's n_x puts at most these shares of its h31 and of
# its 1 - h11^2 (core.models.plane_tilt). Chosen on logged runs (docs/limitations.md): in the
# rendered general scene, where eq. 9 alone read a correct focal length 8-28 % off, they keep
# it within 5 % (one run 14 %), and they keep x0.8-x1.2 in the synthetic mixed scene.
FOCAL_MAX_TILT = (0.1, 0.2)
# The plane-distance estimate (``scale_band``, ``scale_online``) reads H's position as eq. 9
# does, so it takes the same frames as evidence: in the rendered general scene the rest left
# runs parked 2-3 cm off and timing out (docs/limitations.md).
SCALE_MAX_TILT = FOCAL_MAX_TILT
# The re-approach (PoseHomographyController._update_via): the back-off ends within this
# fraction of its distance from the point behind the goal (the rest of the way the law would
# close slowly, v = gamma e), or after this many time constants 1 / pose_gamma of the law.
REAPPROACH_REACHED = 0.3
REAPPROACH_TIMEOUT_GAINS = 4.0


Offset = tuple[float, float]
NO_OFFSET: Offset = (0.0, 0.0)


def check_offset(offset: Offset) -> Offset:
    """``(forward_m, left_m)`` as floats, checked finite."""
    l, s = (float(q) for q in offset)
    if not (math.isfinite(l) and math.isfinite(s)):
        raise ValueError(f'the camera offset must be finite, got {offset!r}')
    return l, s


def camera_to_goal_base(pose: tuple[float, float, float], offset: Offset
                        ) -> tuple[float, float, float]:
    """The camera pose ``(x, z, phi)`` in the target camera's frame -> the base pose in the
    goal-base frame (origin at the goal base pose ``(s, -l)``, heading 0; the axes are the
    target camera's, which looks along the goal heading), same units as ``offset`` (m).

    ``b = c - l h(phi) - s left(phi) - (s, -l)``: with ``h = (-sin, cos)`` and
    ``left = (-cos, -sin)``, ``xb = xc + l sin phi + s cos phi - s`` and
    ``zb = zc - l cos phi + s sin phi + l``; the heading is the camera's (a rigid mount).
    The zero offset returns the pose unchanged (bit for bit).
    """
    l, s = offset
    if l == 0.0 and s == 0.0:
        return pose
    x, z, phi = pose
    c, n = math.cos(phi), math.sin(phi)
    return x + l * n + s * c - s, z - l * c + s * n + l, phi


def goal_base_to_camera(pose: tuple[float, float, float], offset: Offset
                        ) -> tuple[float, float, float]:
    """The inverse of :func:`camera_to_goal_base`: the base pose in the goal-base frame ->
    the camera pose in the target camera's frame."""
    l, s = offset
    if l == 0.0 and s == 0.0:
        return pose
    x, z, phi = pose
    c, n = math.cos(phi), math.sin(phi)
    return x - l * n - s * c + s, z + l * c - s * n - l, phi


@dataclass(frozen=True)
class ControllerConfig:
    """Gains and timing of both controllers (one source: config/*.yaml, `controller` keys).

    ``rho`` is the magnitude of the constant that replaces the unknown distance of Table 1;
    it carries the sign of z, negative while the target is ahead, so ``-rho`` is used.
    ``rho_mode='homography'`` replaces it, while H is valid, by the distance measured from H
    (eq. 9 with ``n_x = 0``, scaled by ``d_over_nz``), at least ``rho_min``: a constant rho
    far larger than the real distance multiplies the loop gain, and with it the epipole noise,
    by rho / |z| near the target, where the robot then rushes past the goal.
    ``d_over_nz`` is the constant gain ``d_pi / n_z``: negative for a plane in front of the
    target camera that faces it.
    """

    T1: float = 40.0
    T2: float = 80.0
    k_c: float = 0.5
    k_t: float = 0.5
    k_13: float = 0.2
    k_33: float = 0.2
    rho: float = 10.0
    rho_mode: str = 'constant'
    rho_min: float = 0.3
    d_over_nz: float = -8.0
    epipolar_increment: float = 0.1
    h13_T1_ratio: float = -2.0 / 3.0
    h13_goal: str = 'psi'
    h13_psi_gain: float = 2.0
    h13_taper: bool = False
    pre_phase: bool = True
    psi_min_deg: float = 0.5
    psi_filter: float = 0.5
    blend_s: float = 8.0
    horizon_min_s: float = 20.0
    e_singular_px: float = 10.0
    output_filter: float = 1.0
    homography_law: str = 'pose'
    pose_gamma: float = 0.15
    pose_k: float = 0.6
    pose_h: float = 1.5
    pose_e0: float = 0.00875
    pose_fade: str = 'quartic'
    pose_blend_s: float = 2.0
    pose_filter_xz: float = 0.1
    pose_filter_phi: float = 0.3
    pose_phi_epipoles_m: float = 0.3
    pose_phi_h13: bool = True
    focal_online: bool = True
    focal_prior: float = 0.05
    focal_band: float = 0.15
    focal_margin: float = 0.06
    scale_online: bool = False
    scale_band: float = 0.5
    converge_pose_m: float = 0.04
    converge_phi_deg: float = 1.0
    converge_h13_px: float = 2.0
    converge_h33: float = 0.002
    converge_hold_s: float = 2.0
    reapproach_e0: float = 5.0
    reapproach_after_s: float = 10.0
    reapproach_max: int = 2
    give_up_s: float = DEFAULT_GIVE_UP_S

    def __post_init__(self) -> None:
        errs = validate_controller_config(self)
        if errs:
            raise ValueError('; '.join(errs))


def validate_controller_config(c: ControllerConfig) -> list[str]:
    """The reasons a configuration is rejected (empty if fine): the ranges of
    ``core.ranges.RANGES``, the choices of the string fields and the cross-field rules."""
    errs = range_errors('controller', c)  # the ranges: core/ranges.RANGES
    times = (c.T1, c.T2)
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
           for v in times) and not c.T1 < c.T2:
        errs.append(f'T1 ({c.T1}) must be smaller than T2 ({c.T2})')
    if c.pose_fade not in ('quartic', 'hold'):
        errs.append(f"pose_fade must be 'quartic' or 'hold', got {c.pose_fade!r}")
    if c.homography_law not in ('paper', 'pose'):
        errs.append(f"homography_law must be 'paper' or 'pose', got {c.homography_law!r}")
    if c.rho_mode not in ('constant', 'homography'):
        errs.append(f"rho_mode must be 'constant' or 'homography', got {c.rho_mode!r}")
    if c.h13_goal not in ('paper', 'psi'):
        errs.append(f"h13_goal must be 'paper' or 'psi', got {c.h13_goal!r}")
    for name in ('focal_online', 'pose_phi_h13', 'scale_online'):
        if not isinstance(getattr(c, name), (bool, np.bool_)):
            errs.append(f'{name} must be a bool, got {getattr(c, name)!r}')
    return errs


@dataclass
class Measurement:
    """Outputs measured in one frame (centred pixels), and their validity."""

    t: float
    e_cx: float = float('nan')
    e_tx: float = float('nan')
    h13: float = float('nan')
    h33: float = float('nan')
    H: np.ndarray = field(default_factory=lambda: np.full((3, 3), np.nan))
    f_valid: bool = False
    h_valid: bool = False

    @classmethod
    def from_geometry(cls, t: float, g: TwoViewGeometry) -> 'Measurement':
        f_ok = bool(g.f_valid and math.isfinite(g.e_cx) and math.isfinite(g.e_tx))
        h_ok = bool(g.h_valid and np.isfinite(g.H).all() and g.h33 > 0)
        return cls(t, g.e_cx, g.e_tx, g.h13, g.h33, np.asarray(g.H, float), f_ok, h_ok)


def _unicycle(pose: tuple[float, float, float], v: float, w: float, dt: float
              ) -> tuple[float, float, float]:
    """One Euler step of eq. 2 (the observer's prediction, as it always was)."""
    x, z, phi = pose
    return (x - math.sin(phi) * v * dt, z + math.cos(phi) * v * dt, phi + w * dt)


class _Tracker:
    """Shared machinery: nu = dD/dt - k (y - D) with an offset that keeps continuity.

    ``camera_offset``: the camera centre's ``(forward_m, left_m)`` on the base (the module
    docstring); it changes the laws' decoupling matrix, not the tracking.
    """

    def __init__(self, gains: tuple[float, float], blend_s: float,
                 camera_offset: Offset = NO_OFFSET):
        self.camera_offset = check_offset(camera_offset)
        self.k = np.array(gains, float)
        self.blend_s = blend_s
        self.offset = np.zeros(2)
        self.t_active: Optional[float] = None
        self.started = False
        self.last = {}

    def _blend(self, t: float) -> tuple[float, float]:
        if self.t_active is None:
            return 1.0, 0.0
        return cosine_decay(t, self.t_active, self.t_active + self.blend_s, 1.0, 0.0)

    def desired(self, t: float, m: Measurement) -> tuple[np.ndarray, np.ndarray]:
        D, dD = self.nominal(t, m)
        b, db = self._blend(t)
        return D + b * self.offset, dD + db * self.offset

    def nominal(self, t: float, m: Measurement) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def align(self, t: float, m: Measurement, v: float, w: float) -> None:
        """Set the offset so that this law would command (v, w) now (inactive controller)."""
        D, dD = self.nominal(t, m)
        # invert the law as compute() applies it (the damped epipolar inverse and the camera
        # offset's N^-1 included), so that compute() returns exactly (v, w) here
        nu, *_ = np.linalg.lstsq(self.Linv(m), np.array([v, w]), rcond=None)
        D_req = self.outputs(m) + (nu - dD) / self.k
        off = D_req - D
        if np.isfinite(off).all():
            self.offset = off
        self.t_active = None

    def activate(self, t: float) -> None:
        self.t_active = t

    def nu(self, t: float, m: Measurement) -> np.ndarray:
        D, dD = self.desired(t, m)
        y = self.outputs(m)
        self.last = {'y': y, 'D': D, 'dD': dD}
        return dD - self.k * (y - D)


class EpipolarController(_Tracker):
    """Table 1, left: outputs (e_cx, e_tx), v = -rho cos^2(psi) nu_t / (alpha sin(phi - psi)).

    With the camera off the axle (``camera_offset = (l, s)``, the module docstring) the
    outputs are the camera's: ``dy/dt = L (v - s w, w) + J_left l w`` (:meth:`L`)."""

    def __init__(self, config: ControllerConfig, alpha_x: float,
                 camera_offset: Offset = NO_OFFSET):
        super().__init__((config.k_c, config.k_t), config.blend_s, camera_offset)
        self.cfg = config
        self.alpha = alpha_x
        self.rho = -abs(config.rho)  # the sign of z: the target is ahead
        self.traj: Optional[EpipolarTrajectory] = None

    def start(self, t: float, m: Measurement) -> None:
        c = self.cfg
        self.traj = EpipolarTrajectory.plan(t, m.e_cx, m.e_tx, c.T1, c.T2,
                                            c.epipolar_increment, c.pre_phase)
        self.started = True

    def outputs(self, m: Measurement) -> np.ndarray:
        return np.array([m.e_cx, m.e_tx])

    def angles(self, m: Measurement) -> tuple[float, float]:
        """(phi - psi, psi) from the epipoles, principal branches (eq. 3)."""
        return math.atan(m.e_cx / self.alpha), -math.atan(m.e_tx / self.alpha)

    def L(self, m: Measurement) -> np.ndarray:
        """d(e_cx, e_tx)/dt = L (v, w): Table 1's L_F, times N for a camera off the axle.

        Table 1 (from eq. 2 and eq. 3, ``rho`` the signed distance, here the configured
        constant or H's, in place of the unknown one): a forward camera speed ``u`` turns
        the bearing at ``dpsi/dt = u sin(phi - psi) / rho``, and at fixed heading both
        outputs depend on the position only through ``psi`` (eq. 3). A sideways (left) speed
        ``q`` (the left direction ``(-cos phi, -sin phi)``, and ``x = -rho sin psi``,
        ``z = rho cos psi``) turns it at ``q cos(phi - psi) / rho``, so
        ``J_left = (-alpha / (rho cos(phi - psi)), -alpha cos(phi - psi) / (rho cos^2 psi))
        = cot(phi - psi) L[:, 0]``: ``q = L^-1 J_left = (cot(phi - psi), 0)``, free of
        ``rho``, and ``L_eff = L N`` with ``N = [[1, -s + l cot(phi - psi)], [0, 1]]``. The
        camera's sideways motion reads as forward motion to the epipoles; ``det N = 1``, so
        ``L_eff`` is singular where ``L_F`` is (``e_cx = 0``) and nowhere else.
        """
        a = self.alpha
        d, psi = self.angles(m)
        s, c2, cp2 = math.sin(d), math.cos(d) ** 2, math.cos(psi) ** 2
        L0 = np.array([[-a * s / (self.rho * c2), a / c2], [-a * s / (self.rho * cp2), 0.0]])
        l, off_s = self.camera_offset
        if l == 0.0 and off_s == 0.0:
            return L0
        return L0 @ np.array([[1.0, -off_s + l * math.cos(d) / s], [0.0, 1.0]])

    def nominal(self, t: float, m: Measurement) -> tuple[np.ndarray, np.ndarray]:
        D, dD = self.traj(t)
        return np.array(D), np.array(dD)

    def singular(self, m: Measurement) -> bool:
        return abs(m.e_cx) < self.cfg.e_singular_px

    def Linv(self, m: Measurement) -> np.ndarray:
        """L_F^-1 of Table 1 as applied, shape (2, 2).

        det L_F = 0 at e_cx = 0: a damped inverse 1/s -> s / (s^2 + eps^2) keeps v bounded
        and continuous through the crossing (it goes to 0 there instead of changing sign
        through infinity), with eps = sin(atan(e_singular_px / alpha_x)) applied while
        |sin(phi - psi)| < 10 eps (the damping also slows the approach along the line of sight
        at the end, where the epipoles degenerate); beyond, it is the exact law of Table 1.

        A camera off the axle (:meth:`L`): ``L_eff^-1 = N^-1 L_F^-1`` with
        ``N^-1 = [[1, s - l cot(phi - psi)], [0, 1]]``, so ``w`` is Table 1's and ``v`` gains
        ``(s - l cot(phi - psi)) w``; ``cot = cos(phi - psi) / sin(phi - psi)`` takes the same
        damped ``1 / sin``, so ``v`` stays bounded through ``e_cx = 0`` here too.
        """
        d, psi = self.angles(m)
        s = math.sin(d)
        eps = math.sin(math.atan(self.cfg.e_singular_px / self.alpha))
        inv_s = s / (s * s + eps * eps) if abs(s) < 10 * eps else 1.0 / s
        cp2 = math.cos(psi) ** 2
        Li = np.array([[0.0, -self.rho * cp2 * inv_s], [math.cos(d) ** 2, -cp2]]) / self.alpha
        l, off_s = self.camera_offset
        if l == 0.0 and off_s == 0.0:
            return Li
        return np.array([[1.0, off_s - l * math.cos(d) * inv_s], [0.0, 1.0]]) @ Li

    def compute(self, t: float, m: Measurement) -> tuple[float, float]:
        v, w = self.Linv(m) @ self.nu(t, m)
        return float(v), float(w)


class HomographyController(_Tracker):
    """Table 1, right: outputs (h13, h33), v = d/n_z (h13 nu_13 / (a^2 h33) + nu_33).

    With the camera off the axle (``camera_offset = (l, s)``, the module docstring) the
    outputs are the camera's: ``dy/dt = L (v - s w, w) + J_left l w`` (:meth:`L`)."""

    def __init__(self, config: ControllerConfig, alpha_x: float,
                 camera_offset: Offset = NO_OFFSET):
        super().__init__((config.k_13, config.k_33), config.blend_s, camera_offset)
        self.cfg = config
        self.alpha = alpha_x
        self.focal_scale = 1.0  # alpha_true / alpha_x in use (the paper's: 1); see law_alpha
        self.traj: Optional[HomographyTrajectory] = None
        self.psi = float('nan')
        self.psi_dot = 0.0
        self.psi_source = ''
        self._psi_t: Optional[float] = None

    def update_psi(self, t: float, psi: float, source: str = '') -> None:
        """Low-pass psi(t) (from the images) and its rate, the input of eq. 10.

        A change of source restarts the filter at the new value with zero rate.
        """
        if not math.isfinite(psi):
            return
        if (self._psi_t is None or not math.isfinite(self.psi)
                or source != self.psi_source):
            self.psi, self.psi_dot, self._psi_t = psi, 0.0, t
            self.psi_source = source
            return
        dt = t - self._psi_t
        if dt <= 0:
            return
        a = gain_for(self.cfg.psi_filter, dt)  # tuned per 10 Hz frame: the same per second
        new = self.psi + a * (psi - self.psi)
        self.psi_dot = self.psi_dot + a * ((new - self.psi) / dt - self.psi_dot)
        self.psi, self._psi_t = new, t

    def start(self, t: float, m: Measurement, T1: Optional[float] = None,
              T2: Optional[float] = None) -> None:
        c = self.cfg
        self.traj = HomographyTrajectory.plan(
            t, m.h13, m.h33, self.psi, c.T1 if T1 is None else T1, c.T2 if T2 is None else T2,
            c.pre_phase, c.h13_T1_ratio, math.radians(c.psi_min_deg),
            goal=c.h13_goal, psi_gain=c.h13_psi_gain, alpha_x=self.alpha,
            taper=c.h13_taper, min_gain=c.h13_goal == 'psi', taper_s=c.horizon_min_s)
        self.started = True

    def outputs(self, m: Measurement) -> np.ndarray:
        return np.array([m.h13, m.h33])

    def L(self, m: Measurement) -> np.ndarray:
        """d(h13, h33)/dt = L (v, w): Table 1's L_H, times N for a camera off the axle.

        Eq. 9 with ``k = n_z / d_pi`` (the configured ``1 / d_over_nz``): a sideways (left)
        camera motion ``q (-cos phi, -sin phi)`` at fixed heading changes
        ``x cos phi + z sin phi`` by ``-q`` and ``-x sin phi + z cos phi`` not at all, so
        ``J_left = (-alpha k, 0)``, ``q = L_H^-1 J_left = (-h13 / (alpha h33), -k / h33)``
        and ``L_eff = L_H N``, ``N = [[1, -s - l h13 / (alpha h33)], [0, 1 - l k / h33]]``:
        ``L_eff = [[0, alpha (h33 - l k)], [k, -h13 / alpha - s k]]``.
        """
        a, k = self.alpha, 1.0 / self.cfg.d_over_nz
        L0 = np.array([[0.0, a * m.h33], [k, -m.h13 / a]])
        l, s = self.camera_offset
        if l == 0.0 and s == 0.0:
            return L0
        return L0 @ np.array([[1.0, -s - l * m.h13 / (a * m.h33)], [0.0, 1.0 - l * k / m.h33]])

    def nominal(self, t: float, m: Measurement) -> tuple[np.ndarray, np.ndarray]:
        tr = self.traj
        if tr.needs_psi_T1 and t >= tr.t1 and math.isfinite(self.psi):
            self.traj = tr = tr.with_psi_T1(self.psi)
        D, dD = tr(t, self.psi, self.psi_dot)
        return np.array(D), np.array(dD)

    def observe(self, t: float, m: Measurement, v: float, w: float,
                structure: bool = False, timeline: Optional[CommandTimeline] = None) -> None:
        """Each frame, with the command in force; Table 1's law keeps no pose."""

    def lead(self, t: float, now: float, timeline: CommandTimeline) -> None:
        """The pose at ``now``, when the next command acts; Table 1's law keeps none."""

    def at_goal(self, tau: float, m: Measurement, scale: float = 1.0) -> bool:
        """At the goal by the images: past T2, h13 -> 0 and h33 -> 1 within the tolerances.
        One tier: ``scale`` (the pose law's inner band) does not apply to these."""
        c = self.cfg
        return bool(tau >= self.traj.t2 and abs(m.h13) < c.converge_h13_px
                    and abs(m.h33 - 1.0) < c.converge_h33)

    def Linv(self, m: Measurement) -> np.ndarray:
        """L_H^-1 of Table 1, shape (2, 2); ``N^-1 L_H^-1`` for a camera off the axle.

        ``N^-1 = [[1, -N01 / N11], [0, 1 / N11]]`` (:meth:`L`): ``w = nu_13 / (alpha (h33 -
        l k))`` and ``v = d/n_z nu_33 + (d/n_z h13 / alpha + s) w``. ``h33 - l k`` keeps the
        sign of ``h33 > 0`` for a camera ahead of the axle (``l >= 0``) and a plane ahead
        (``k < 0``); one behind the axle makes it vanish where ``h33 = l k``.
        """
        a, g = self.alpha, self.cfg.d_over_nz
        Li = np.array([[g * m.h13 / (a * a * m.h33), g], [1.0 / (a * m.h33), 0.0]])
        l, s = self.camera_offset
        if l == 0.0 and s == 0.0:
            return Li
        n01, n11 = -s - l * m.h13 / (a * m.h33), 1.0 - l / (g * m.h33)
        return np.array([[1.0, -n01 / n11], [0.0, 1.0 / n11]]) @ Li

    def compute(self, t: float, m: Measurement) -> tuple[float, float]:
        v, w = self.Linv(m) @ self.nu(t, m)
        return float(v), float(w)

    @property
    def pose_estimate(self) -> Optional[tuple[float, float, float]]:
        """The law's estimate of the robot pose (x, z, phi) in the target frame; None here:
        Table 1's law keeps none."""
        return None


class PoseHomographyController(HomographyController):
    """The homography law as a posture stabiliser on the pose that H measures.

    Under ``n_x = 0`` (eq. 9) H gives the whole planar pose, ``(x, z) n_z / d_pi`` and
    ``phi`` (:func:`core.models.pose_from_homography`), scaled to metres by the configured
    ``d_over_nz``. In the target frame the distance ``e``, the bearing ``theta`` of the goal
    seen from the robot and ``a = theta - phi`` obey ``de/dt = -v cos a``,
    ``da/dt = -w + v sin a / e``, ``dtheta/dt = v sin a / e``; the law of Aicardi et al.
    (1995),

        v = gamma e cos a,   w = k a + gamma (cos a sin a / a) (a + h theta),

    drives all three to zero (V = e^2/2 + (a^2 + h theta^2)/2 decreases), backing up when the
    goal is behind. Unlike Table 1's law it needs no time-indexed h13 goal from psi(t), which
    is noise near the target (psi = -atan(x / z) with x, z -> 0); h13 -> 0, h33 -> 1 alone
    leaves a one-parameter family of poses. An error in ``d_over_nz`` only rescales e, so it
    changes the speed, not the goal; one that slows it is corrected (:meth:`_use_scale`).
    Continuity at a switch: an offset on (v, w) fades out over ``blend_s`` like the offsets of
    the trackers.

    A camera off the axle (``camera_offset = (l, s)``, the module docstring): H gives the
    camera's pose in the target camera's frame, the law and the verdict are about the base,
    and only the base is a unicycle (the camera also moves sideways, ``l w``). So the
    observer's state is the BASE pose in the goal-base frame (origin at the goal base pose
    ``(s, -l)``, heading 0; :func:`camera_to_goal_base`): it predicts with eq. 2 and is
    corrected by H's camera pose converted to it, and the posture law and :meth:`at_goal` act
    on it. The conversion is in metres (``l``, ``s``), so H's position is in metres of the
    plane distance in use (:attr:`d`), and a new distance rescales the camera's position, not
    the base's (:meth:`observe`).
    """

    def __init__(self, config: ControllerConfig, alpha_x: float,
                 camera_offset: Offset = NO_OFFSET):
        super().__init__(config, alpha_x, camera_offset)
        self.u_offset = np.zeros(2)
        self._obs: Optional[tuple[float, float, float]] = None
        self._obs_t: Optional[float] = None
        self._reverse = False
        self.blend_s = config.pose_blend_s
        self._focal_num = self._focal_den = 0.0
        self._focal_latched = False
        # d_pi / n_z in use: the configured prior, then the estimate from the commanded motion
        # (core.scale): always with scale_online, else once it is scale_band farther (_use_scale)
        self.d = config.d_over_nz
        self._lead: Optional[tuple[float, float, float]] = None  # the pose at 'now'
        self.scale = PlaneScaleEstimator(config.d_over_nz, offset=self.camera_offset)
        self._scale_latched = config.scale_online
        # the re-approach (:meth:`_update_via`): the distance behind the goal of the point
        # the law drives to instead of the goal while backing off, None while the goal is
        self.via_m: Optional[float] = None
        self._via_since: Optional[float] = None
        self._parked_since: Optional[float] = None
        self.reapproaches = 0

    def observe(self, t: float, m: Measurement, v: float, w: float,
                structure: bool = False, timeline: Optional[CommandTimeline] = None) -> None:
        """Pose observer: predict with the command in force (eq. 2), correct with H's pose.

        ``structure``: the scene has depth off the plane (F explains clearly more matches
        than H), so the epipoles are meaningful; in a planar scene F is degenerate.

        The command is what the controller itself applied, not a measurement of motion, so
        no ground truth enters; the correction gains (``pose_filter_xz``, ``pose_filter_phi``)
        average the per-frame noise of the pose from H (a few cm laterally at sigma = 1 px)
        without lagging behind the motion. Without a valid H it only predicts.

        The state is the base pose in the goal-base frame (the class docstring): eq. 2 is the
        base's kinematics exactly, H's camera pose is converted to it, and the plane-distance
        estimate is fed the camera's position (what H measures) and the camera's
        dead-reckoned motion (``w`` too: :meth:`core.scale.PlaneScaleEstimator.predict`).

        ``timeline``: the commands with the times they act (``core.timeline``), where a
        command acts later than its frame's stamp (a robot's clock). The prediction then
        integrates each command from its own act time, not the last one over the whole frame
        interval. Without it, ``(v, w)`` is in force since the last frame (lockstep). The
        correction gains are per 10 Hz frame; at another rate they keep the balance between
        the per-frame noise of H's pose and the drift of the prediction per second
        (:func:`core.timeline.noise_gain_for`), not the decay per second (``gain_for``),
        which at 0.75 Hz took 75 % of one frame's H pose.
        """
        self._lead = None
        frame_dt = t - self._obs_t if self._obs_t is not None else math.nan
        bridged = self._obs_t is not None and 0.0 < frame_dt <= MAX_PREDICT_S
        if timeline is None:
            if bridged and self._obs is not None:
                self._obs = _unicycle(self._obs, v, w, frame_dt)
            self.scale.predict(t, v, self._obs[2] if self._obs is not None else math.nan, w)
        else:
            pieces = timeline.pieces(self._obs_t, t) if bridged else [(t, 0.0, v, w)]
            for t_end, dt, vi, wi in pieces:
                if bridged and self._obs is not None:
                    self._obs = _unicycle(self._obs, vi, wi, dt)
                self.scale.predict(t_end, vi, self._obs[2] if self._obs is not None
                                   else math.nan, wi)
        self._obs_t = t
        self._correct(t, m, structure, frame_dt)
        self._update_via(t)

    def _correct(self, t: float, m: Measurement, structure: bool, frame_dt: float) -> None:
        """The observer's correction by this frame's H (:meth:`observe`)."""
        c = self.cfg
        off = self.camera_offset
        if not m.h_valid:
            return
        self._update_focal(m)
        meas = self._measure_pose(m, structure)  # the camera's, in the target camera's frame
        if not all(math.isfinite(q) for q in meas):
            return
        if self._facing(m, SCALE_MAX_TILT):
            d = self._use_scale(self.scale.update(t, (meas[0] / self.d, meas[1] / self.d)))
            if d != self.d:  # the camera's position is in units of the scale in use
                k = d / self.d
                meas = (meas[0] * k, meas[1] * k, meas[2])
                if self._obs is not None:  # rescale the camera's position, not the offset
                    cx, cz, cp = goal_base_to_camera(self._obs, off)
                    self._obs = camera_to_goal_base((cx * k, cz * k, cp), off)
                self.d = d
        meas = camera_to_goal_base(meas, off)
        if self._obs is None:
            self._obs = meas
            return
        x, z, phi = self._obs
        dphi = wrap_angle(meas[2] - phi)
        kx = noise_gain_for(c.pose_filter_xz, frame_dt)
        kp = noise_gain_for(c.pose_filter_phi, frame_dt)
        self._obs = (x + kx * (meas[0] - x), z + kx * (meas[1] - z), phi + kp * dphi)

    def _update_via(self, t: float) -> None:
        """Back off and re-approach when parked beside the goal (``reapproach_*``).

        Inside the fade zone the posture law no longer steers toward the goal's bearing
        (:meth:`_aicardi`), so a lateral residual left there stays: the law closes the
        distance along the heading and stops beside the goal, the direction a nonholonomic
        base cannot move. Parked so (the goal's distance along the heading closed to half
        the position tolerance, within two fade distances, outside the tolerances) for
        ``reapproach_after_s``, the law's goal becomes the point ``reapproach_e0`` fade
        distances straight behind the goal (the goal heading): the robot backs to it, where
        the goal's bearing is well measured again, and once within ``REAPPROACH_REACHED`` of
        that distance from it (or after ``REAPPROACH_TIMEOUT_GAINS / pose_gamma`` seconds)
        drives at the goal anew, with the lateral residual now a bearing the law corrects.
        At most ``reapproach_max`` times a run. The verdict is on the goal throughout.
        """
        c = self.cfg
        if c.reapproach_e0 <= 0 or self._obs is None:
            return
        x, z, phi = self._obs
        if self.via_m is not None:
            b = self.via_m
            if (math.hypot(x, z + b) < REAPPROACH_REACHED * b
                    or t - self._via_since > REAPPROACH_TIMEOUT_GAINS / c.pose_gamma):
                self.via_m = self._via_since = self._parked_since = None
            return
        e = math.hypot(x, z)
        along = x * math.sin(phi) - z * math.cos(phi)  # the goal's distance along the heading
        outside = e >= c.converge_pose_m or abs(math.degrees(phi)) >= c.converge_phi_deg
        if (outside and e < 2.0 * self.fade_m and abs(along) < 0.5 * c.converge_pose_m
                and self.reapproaches < c.reapproach_max):
            if self._parked_since is None:
                self._parked_since = t
            elif t - self._parked_since >= c.reapproach_after_s:
                self.via_m = c.reapproach_e0 * self.fade_m
                self._via_since = t
                self.reapproaches += 1
        else:
            self._parked_since = None

    def lead(self, t: float, now: float, timeline: CommandTimeline) -> None:
        """The observed pose carried from the frame's stamp ``t`` to ``now``, when the next
        command acts, with the commands already sent (``timeline``): the law and the verdict
        act on it. On a robot that is the camera's delay plus the pipeline's compute; at
        200 ms the robot otherwise drove on a pose 200 ms old and stopped 6 cm off."""
        self._lead = None
        if self._obs is None or not 0.0 < now - t <= MAX_PREDICT_S:
            return
        pose = self._obs
        for _, dt, v, w in timeline.pieces(t, now):
            pose = _unicycle(pose, v, w, dt)
        self._lead = pose

    def _use_scale(self, est: ScaleEstimate) -> float:
        """The plane distance the observer uses, given the estimate from the commanded motion.

        The posture law's speed is ``gamma e`` with ``e`` in units of the distance in use, so
        a configured distance shorter than the truth slows the end phase by that factor, and
        runs time out still closing in; a longer one speeds it up, which the law tolerates.
        The estimate is used, then, once it puts the plane more than ``scale_band`` farther
        than configured, and from then on (latched); nearer, the configured value stays.
        Nearer is the side on which the learnt distance cost runs: in the rendered general
        scene it learns the nearest objects, short of the configured distance, and the slower
        end phase left runs parked beside the goal. ``scale_online`` uses the estimate on both
        sides from the start. Why: docs/limitations.md (the verdict trusts the plane distance).
        """
        if not self._scale_latched and (
                abs(est.d_over_nz) > (1.0 + self.cfg.scale_band) * abs(self.cfg.d_over_nz)):
            self._scale_latched = True
        return est.d_over_nz if self._scale_latched else self.d

    def _measure_pose(self, m: Measurement, structure: bool) -> tuple[float, float, float]:
        """This frame's pose from H, with the heading taken where it is best measured.

        H's own heading (``h31``, the perspective term) is its weakest element, and the lateral
        position inherits its error times ``d_pi`` (``x n_z / d_pi = h13 / alpha - sin phi``:
        1 deg is 14 cm at 8 m). So the heading comes instead from
        - the epipoles, ``phi = atan(e_cx / alpha) - atan(e_tx / alpha)`` (eq. 3), while F is
          valid, the scene has ``structure`` off the plane, and the goal is beyond
          ``pose_phi_epipoles_m`` (blended in over one more such distance; nearer, the short
          baseline makes the epipoles unstable, as the paper says);
        - ``h13`` near the goal (``pose_phi_h13``): there ``h13 = alpha (sin phi + (x cos phi +
          z sin phi) / (d_pi / n_z))`` is mostly rotation, the small translation term taken from
          the observer; weight ``e0^2 / (e^2 + e0^2)`` with ``e0`` the fade distance
          (:attr:`fade_m`).
        Both sources are better conditioned than ``h31`` where they are used, so the lateral
        position inherits a smaller heading error (docs/results.md: the synthetic sweep).

        Returns the CAMERA's pose in the target camera's frame (metres of the distance in
        use): the distances above are the camera's from the target camera, and the
        translation term of ``h13`` is the camera's position, so the observer's base pose is
        converted back to the camera's for it (:func:`goal_base_to_camera`).
        """
        c = self.cfg
        a = self.law_alpha
        x, z, phi = pose_from_homography(m.H, a, self.d)
        if c.pose_phi_epipoles_m > 0 and m.f_valid and structure:
            wgt = min(max(math.hypot(x, z) / c.pose_phi_epipoles_m - 1.0, 0.0), 1.0)
            if wgt > 0:
                phi += wgt * wrap_angle(math.atan(m.e_cx / a) - math.atan(m.e_tx / a) - phi)
        if c.pose_phi_h13 and self._obs is not None:
            ox, oz, op = goal_base_to_camera(self._obs, self.camera_offset)
            e2, e02 = ox * ox + oz * oz, self.fade_m ** 2
            s13 = m.h13 / a - (ox * math.cos(op) + oz * math.sin(op)) / self.d
            phi += e02 / (e2 + e02) * wrap_angle(math.asin(min(max(s13, -1.0), 1.0)) - phi)
        return pose_from_homography(m.H, a, self.d, phi=phi)

    @staticmethod
    def _facing(m: Measurement, limits: tuple[float, float]) -> bool:
        """H's plane faces the target camera as eq. 9 assumes, to within ``limits`` of
        :func:`core.models.plane_tilt`; True where F is degenerate (a planar scene: there H is
        the scene), False where the views cannot tell (NaN)."""
        return not m.f_valid or all(abs(q) <= lim for q, lim
                                    in zip(plane_tilt(m.H, m.e_cx), limits))

    def _update_focal(self, m: Measurement) -> None:
        """Least-squares focal length from the valid H so far that are eq. 9's (``focal_online``).

        The pose from H couples the lateral position to the heading through the focal length
        (``x n_z / d_pi = h13 / alpha_x - sin(phi)``, ``sin(phi) = -alpha_x h31``): with
        ``alpha_x`` 25 % off, a heading error reads as a lateral one and the posture law ends
        at the wrong place or oscillates. Eq. 9 determines the focal length wherever
        ``phi != 0`` (:func:`core.models.focal_evidence`), and the approach turns the robot
        through tens of degrees. Eq. 9 is a plane facing the target camera (``n_x = 0``);
        the H of a scene without one fits whichever surface the view holds, at an angle, and
        read as eq. 9 it put a correct focal length 16-20 % long (docs/limitations.md). So
        where F gives the epipole, a frame whose plane is seen turned away
        (:func:`core.models.plane_tilt`, beyond ``FOCAL_MAX_TILT``) is no evidence, nor one
        where the views cannot tell. A planar scene's F is degenerate: there H is the scene.
        ``focal_prior`` is the weight of the configured value, in
        units of ``g^4`` (one frame at ``phi`` = 28 deg weighs 0.05); the estimate stays
        within a factor of 2 of it (every frame it averages does).

        A frame that alone puts the focal length beyond a factor of 2 is skipped (a bad H
        weighs most: its weight grows with its ``h31``). Until the evidence is
        ``FOCAL_LATCH_EVIDENCE`` times the prior's weight, the configured value is used.

        Then the estimate is used on the side where it is safe to be wrong. A true focal length
        SHORTER than configured puts the observed pose's origin behind the robot and
        destabilises the posture law near the goal; a longer one puts it ahead, which costs
        little. Image noise alone biases the estimate by several per cent either way (the far
        frames at large |phi| weigh most and fit worst, and the target image's noise is frozen
        into every H). So a shorter estimate is used as it is (a correct camera read a little
        short then looks a little long: the harmless side), a longer one only once it is more
        than ``focal_band`` long, and from then on (latched). ``focal_band: 0`` always uses the
        estimate. An estimate in use is shortened by up to ``focal_margin``
        (:attr:`law_alpha`). The reasons behind these choices: docs/limitations.md.
        """
        if not self.cfg.focal_online:
            return
        if not self._facing(m, FOCAL_MAX_TILT):
            return  # H's plane is not eq. 9's, or the views cannot tell (NaN)
        num, den = focal_evidence(m.H, self.alpha)
        if not (math.isfinite(num) and math.isfinite(den) and den > 0):
            return
        if not 0.25 * den <= num <= 4.0 * den:
            return  # this frame alone puts the focal length beyond 2x: a bad H, not evidence
        self._focal_num += num
        self._focal_den += den
        p = self.cfg.focal_prior
        if self._focal_den < FOCAL_LATCH_EVIDENCE * p:
            return
        # a weighted mean of per-frame ratios in [1/4, 4] and the prior's 1: within 2x
        s = math.sqrt((self._focal_num + p) / (self._focal_den + p))
        if s > 1.0 + self.cfg.focal_band:
            self._focal_latched = True
        self.focal_scale = s if self._focal_latched else min(s, 1.0)

    @property
    def fade_m(self) -> float:
        """The distance (m, in the observer's units) within which the goal's bearing fades
        out: ``pose_e0`` times the plane distance, the configured ``|d_over_nz|`` or the
        learnt one in use (:meth:`_use_scale`) where that is farther.

        The bearing fades because near the goal it is mostly noise, the noise of H's
        translation ``t n_z / d_pi``, which the image sets. The observer's pose is in units
        of the distance in use, so a zone fixed in those metres would move in true metres
        with an error in it; relative to it the steering is the same whatever distance is
        configured, and a learnt distance that replaces a short prior leaves the zone where
        it was in true metres (relative to the prior, the zone halved at half the truth, and
        runs parked with the heading off). A learnt distance nearer than configured
        (``scale_online``) leaves the zone at the configured scene's: relative to it the zone
        shrank, and runs parked beside the goal with the heading off too
        (docs/limitations.md: near the goal).
        """
        return self.cfg.pose_e0 * max(abs(self.cfg.d_over_nz), abs(self.d))

    def pose(self, m: Measurement) -> tuple[float, float, float]:
        """The base pose in the goal-base frame: the observer's (carried to the time the
        command acts, :meth:`lead`), else this frame's from H."""
        if self._lead is not None:
            return self._lead
        if self._obs is not None:
            return self._obs
        return camera_to_goal_base(pose_from_homography(m.H, self.law_alpha, self.d),
                                   self.camera_offset)

    @property
    def law_alpha(self) -> float:
        """The focal length (pixels) the posture law reads H with: the value in use
        (``focal_scale`` times the configured one), shortened by its distance from the
        configured one, at most ``focal_margin``.

        The law is stable with a focal length shorter than the true one and not with a longer
        one (:meth:`_update_focal`), and an estimate's noise is a few per cent either way. An
        estimate that says the calibration is off is used, so its noise lands on the unstable
        side half the time; the margin keeps it on the stable side. The configured value, or
        an estimate that agrees with it, is used as it is: a shortened correct focal length
        slows the end phase and leaves lateral residuals of a few cm.
        """
        s = self.focal_scale
        return self.alpha * s * (1.0 - min(self.cfg.focal_margin, abs(s - 1.0)))

    def polar(self, m: Measurement) -> tuple[float, float, dict]:
        """(v, w) of the posture law at the observed pose, forward or reversing.

        With the goal behind the robot (past it, or backed away from), the law runs on the
        reversed robot: heading phi + pi, goal heading pi, i.e. the pose (-x, -z, phi) in the
        goal frame turned by pi, with v reversed; a hysteresis on the goal's side keeps the
        direction from chattering.
        """
        x, z, phi = self.pose(m)
        if self.via_m is not None:  # backing off to re-approach (_update_via)
            z += self.via_m
        along = -(x * -math.sin(phi) + z * math.cos(phi))  # goal's distance along the heading
        e = math.hypot(x, z)
        lim = 0.2 * e
        if self._reverse and along > lim:
            self._reverse = False
        elif not self._reverse and along < -lim:
            self._reverse = True
        if self._reverse:
            v, w, info = self._aicardi(-x, -z, phi)
            return -v, w, {**info, 'reverse': True}
        v, w, info = self._aicardi(x, z, phi)
        return v, w, {**info, 'reverse': False}

    def _aicardi(self, x: float, z: float, phi: float) -> tuple[float, float, dict]:
        c = self.cfg
        e = math.hypot(x, z)
        # unicycle frame: X = z (forward), Y = -x (left), heading phi; goal at the origin
        theta = math.atan2(x, -z) if e > 0 else 0.0  # bearing of the goal from the robot
        a = wrap_angle(theta - phi)
        # v = gamma e cos(a) is the goal's distance along the heading: well conditioned at
        # any e. The bearing is not: near the goal it is mostly noise, and a lateral residual
        # there asks for a heading the robot cannot use (the goal beside it), so the steering
        # fades it out (theta -> s theta): 'quartic' smoothly over about e0 (fade_m), 'hold'
        # between 2 e0 and e0, holding the heading inside while v closes the
        # distance along it (the rendered scene, whose H pose is noisier, needs the latter).
        # (Within the hysteresis band of the direction the goal can be up to ~100 deg off the
        # heading; the faded bearing is taken on the line through the goal, in (-pi/2, pi/2],
        # so that a direction flip near the goal does not swing the steering by pi s.)
        e0 = self.fade_m
        if c.pose_fade == 'hold':  # 0 within e0, 1 beyond twice that
            r = min(max(e / e0 - 1.0, 0.0), 1.0)
            sw = r * r * (3.0 - 2.0 * r)
        else:  # 'quartic': (e^2 / (e^2 + e0^2))^2
            sw = (e * e / (e * e + e0 * e0)) ** 2
        th_line = theta - math.pi if theta > math.pi / 2 else (
            theta + math.pi if theta <= -math.pi / 2 else theta)
        # The line's sign is undefined with the goal beside the robot (th_line -> +-pi/2):
        # a robot parked with a lateral residual, its camera swinging ahead of and behind the
        # goal as it turns, would flip th_s by pi sw and hunt in heading. Near the goal (sw
        # small) the bearing is weighted by cos^2 th_line, which vanishes there; far away
        # (sw -> 1) it is unchanged.
        side = 1.0 - (1.0 - math.cos(th_line) ** 2) * (1.0 - sw)
        th_s = sw * side * th_line
        a_s = wrap_angle(th_s - phi)
        sinc = math.sin(a_s) / a_s if abs(a_s) > 1e-9 else 1.0
        v = c.pose_gamma * e * math.cos(a)
        w = c.pose_k * a_s + c.pose_gamma * math.cos(a_s) * sinc * (a_s + c.pose_h * th_s)
        return v, w, {'e': e, 'a': a, 'theta': theta}

    def align(self, t: float, m: Measurement, v: float, w: float) -> None:
        pv, pw, _ = self.polar(m)
        off = np.array([v - pv, w - pw])
        if np.isfinite(off).all():
            self.u_offset = off
        self.t_active = None
        if self.traj is not None:
            super().align(t, m, v, w)  # the h13/h33 goals of servo/state stay continuous

    def compute(self, t: float, m: Measurement) -> tuple[float, float]:
        pv, pw, _ = self.polar(m)
        b, _ = self._blend(t)
        if self.traj is not None:
            self.nu(t, m)  # the Table 1 outputs and goals, reported on servo/state
        return float(pv + b * self.u_offset[0]), float(pw + b * self.u_offset[1])

    @property
    def pose_estimate(self) -> Optional[tuple[float, float, float]]:
        """The observer's pose (x, z, phi) of the BASE in the goal-base frame (m, m, rad):
        the target frame for a camera on the axle, else the frame at the goal base pose
        ``(s, -l)`` with the target camera's axes (the class docstring); None before H."""
        return self._obs

    def at_goal(self, tau: float, m: Measurement, scale: float = 1.0) -> bool:
        """The observed base pose (from the images) within the convergence tolerances (times
        ``scale``); the pose law needs no clock."""
        if self._obs is None:
            return False
        x, z, phi = self._lead if self._lead is not None else self._obs
        return bool(math.hypot(x, z) < scale * self.cfg.converge_pose_m
                    and abs(math.degrees(phi)) < scale * self.cfg.converge_phi_deg)
