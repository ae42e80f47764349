"""Parameters: one source of truth for the nodes and the non-ROS tools.

The params YAML under config/ is a ROS 2 params file (``/**: ros__parameters: {...}``). Its
sections map onto the core's config dataclasses by field name: ``controller.*`` ->
:class:`ControllerConfig`, ``policy.*`` -> :class:`PolicyConfig`, ``estimator.*`` ->
:class:`EstimatorConfig`, ``matcher.*`` -> :class:`MatcherConfig`. The nodes declare exactly
these names (with the ranges below), and `twoview-servo synth/sweep/replay` read the same file,
so a value tuned in the synthetic loop carries over unchanged.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, Iterable

import yaml

from .controllers import ControllerConfig
from .estimation import EstimatorConfig
from .switching import PolicyConfig

# (lo, hi) ranges for numeric fields; rclpy enforces them through ParameterDescriptor.
RANGES: dict[str, tuple[float, float]] = {
    'controller.T1': (0.0, 1000.0), 'controller.T2': (0.1, 2000.0),
    'controller.k_c': (1e-3, 10.0), 'controller.k_t': (1e-3, 10.0),
    'controller.k_13': (1e-3, 10.0), 'controller.k_33': (1e-3, 10.0),
    'controller.rho': (0.01, 1000.0), 'controller.d_over_nz': (-1000.0, -0.01),
    'controller.epipolar_increment': (0.0, 1.0), 'controller.h13_T1_ratio': (-10.0, 10.0),
    'controller.h13_psi_gain': (1.01, 10.0), 'controller.psi_min_deg': (0.0, 45.0),
    'controller.psi_filter': (0.01, 1.0), 'controller.blend_s': (0.01, 100.0),
    'controller.horizon_min_s': (0.1, 1000.0), 'controller.e_singular_px': (0.0, 100.0),
    'controller.output_filter': (0.01, 1.0), 'controller.rho_min': (0.01, 100.0),
    'controller.pose_gamma': (1e-3, 5.0), 'controller.pose_k': (1e-3, 10.0),
    'controller.pose_h': (1e-3, 10.0), 'controller.pose_e0_m': (1e-3, 10.0),
    'controller.pose_blend_s': (0.01, 100.0), 'controller.pose_filter_xz': (0.01, 1.0),
    'controller.pose_filter_phi': (0.01, 1.0), 'controller.focal_prior': (1e-6, 1e6),
    'controller.pose_phi_epipoles_m': (0.0, 100.0), 'controller.focal_band': (0.0, 1.0),
    'controller.converge_pose_m': (1e-4, 10.0),
    'controller.converge_phi_deg': (1e-3, 45.0),
    'controller.converge_h13_px': (1e-3, 100.0), 'controller.converge_h33': (1e-5, 1.0),
    'controller.converge_hold_s': (0.0, 60.0), 'controller.give_up_s': (0.1, 3600.0),
    'policy.inlier_margin': (0.0, 10.0), 'policy.parallax_px': (0.0, 1000.0),
    'policy.epipole_jump_px': (0.0, 1e5), 'policy.min_dwell_s': (0.0, 100.0),
    'policy.final_homography_s': (-1.0, 1e4), 'policy.final_fraction': (0.0, 1.0),
    'estimator.f_threshold_px': (0.01, 100.0), 'estimator.h_threshold_px': (0.01, 100.0),
    'estimator.confidence': (0.5, 0.999999), 'estimator.max_iters': (1, 100000),
    'estimator.min_matches': (8, 100000), 'estimator.min_inliers': (4, 100000),
    'estimator.planar_ratio': (0.01, 1.0), 'estimator.h_prior_keep': (0.0, 1.0),
    'estimator.seed': (0, 2**31 - 1),
}

PARAMS_FILE = 'twoview_servo.yaml'


def config_path(name: str) -> Path | None:
    """config/<name> of the source tree, else of the installed share/ directory."""
    src = Path(__file__).resolve().parents[2] / 'config' / name
    if src.is_file():
        return src
    try:
        from ament_index_python.packages import get_package_share_directory
        path = Path(get_package_share_directory('twoview_servo_ros')) / 'config' / name
    except Exception:  # noqa: BLE001 - no ament index outside a ROS install
        return None
    return path if path.is_file() else None


def default_params_path() -> Path | None:
    """config/twoview_servo.yaml of the source tree, else of the installed share/ directory."""
    return config_path(PARAMS_FILE)


SECTIONS = {'controller': ControllerConfig, 'policy': PolicyConfig,
            'estimator': EstimatorConfig}


def _register_matcher() -> None:
    try:
        from .features import MatcherConfig
    except ImportError:  # pragma: no cover - features is part of the core
        return
    SECTIONS['matcher'] = MatcherConfig


_register_matcher()


def flatten(d: dict, prefix: str = '') -> dict[str, Any]:
    """Nested dict -> dotted names, as ROS 2 flattens a params file."""
    out = {}
    for k, v in d.items():
        name = f'{prefix}{k}'
        if isinstance(v, dict):
            out.update(flatten(v, name + '.'))
        else:
            out[name] = v
    return out


def load_params_file(path: str | Path, node_name: str | None = None) -> dict[str, Any]:
    """Flat parameters from a ROS 2 params YAML: the ``/**`` section, then ``node_name``'s."""
    try:
        with open(path) as f:
            doc = yaml.safe_load(f) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f'cannot read params file {path}: {exc}') from exc
    if not isinstance(doc, dict):
        raise ValueError(f'params file {path}: top level must be a mapping')
    flat: dict[str, Any] = {}
    keys = ['/**'] + ([node_name, '/' + node_name] if node_name else [])
    for key in keys:
        sec = doc.get(key)
        if isinstance(sec, dict) and isinstance(sec.get('ros__parameters'), dict):
            flat.update(flatten(sec['ros__parameters']))
    return flat


def field_defaults(section: str) -> dict[str, Any]:
    """Dotted name -> default for each field of a section's dataclass."""
    cls = SECTIONS[section]
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            val = f.default
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            val = f.default_factory()  # type: ignore[misc]
        else:
            continue
        if isinstance(val, tuple):
            val = list(val)
        out[f'{section}.{f.name}'] = val
    return out


def all_defaults(sections: Iterable[str] = tuple(SECTIONS)) -> dict[str, Any]:
    out = {}
    for s in sections:
        out.update(field_defaults(s))
    return out


def build(section: str, flat: dict[str, Any]):
    """The section's config dataclass from flat parameters (unknown keys are rejected)."""
    cls = SECTIONS[section]
    names = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, val in flat.items():
        if not key.startswith(section + '.'):
            continue
        name = key[len(section) + 1:]
        if name not in names:
            raise ValueError(f'unknown parameter {key!r}')
        lo_hi = RANGES.get(key)
        if lo_hi is not None and isinstance(val, (int, float)) and not isinstance(val, bool):
            if not (math.isfinite(val) and lo_hi[0] <= val <= lo_hi[1]):
                raise ValueError(f'{key} = {val!r} outside [{lo_hi[0]}, {lo_hi[1]}]')
        default = names[name].default
        if isinstance(default, tuple) or name == 'schedule_s':
            val = tuple(val or ())
        elif isinstance(default, float) and isinstance(val, int) and not isinstance(val, bool):
            val = float(val)
        kwargs[name] = val
    return cls(**kwargs)


def configs_from_flat(flat: dict[str, Any]) -> dict[str, Any]:
    """All section configs; raises ValueError naming the first bad parameter."""
    return {s: build(s, flat) for s in SECTIONS}


def validate_flat(flat: dict[str, Any]) -> str:
    """'' if the parameters build valid configs, else the reason (for SetParametersResult)."""
    try:
        configs_from_flat(flat)
    except (ValueError, TypeError) as exc:
        return str(exc)
    return ''
