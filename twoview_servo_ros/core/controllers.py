"""The epipolar and homography controllers of Table 1, with what keeps them continuous at a
switch (section 5); the switching itself is ``core.switching``, and the pose-based end phase
that commands the robot in the homography law's place (``homography_law: pose``) is
``core.endphase``.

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

from .geometry_types import TwoViewGeometry
from .giveup import DEFAULT_GIVE_UP_S
from .ranges import range_errors
from .timeline import gain_for
from .trajectories import EpipolarTrajectory, HomographyTrajectory, cosine_decay

EPIPOLAR = 1   # delta = 1 in the paper
HOMOGRAPHY = 0  # delta = 0
NO_MODEL = -1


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
    outputs are the camera's: ``dy/dt = L (v - s w, w) + J_left l w`` (:meth:`L`).

    ``blend_s``: how long the offset of a switch takes to fade (``config.blend_s`` unless
    given): beside the pose-based end phase (``core.endphase``), which commands the robot
    in its place, the law plans the h13/h33 goals of servo/state, and they fade with the
    end phase's offset (``pose_blend_s``)."""

    def __init__(self, config: ControllerConfig, alpha_x: float,
                 camera_offset: Offset = NO_OFFSET, blend_s: Optional[float] = None):
        super().__init__((config.k_13, config.k_33),
                         config.blend_s if blend_s is None else blend_s, camera_offset)
        self.cfg = config
        self.alpha = alpha_x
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
