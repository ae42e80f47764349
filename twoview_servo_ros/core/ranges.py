"""The closed range of every numeric pipeline parameter: the one table.

Keys are the dotted parameter names of the params YAML (``section.field``). The same table
gives the ROS ParameterDescriptors their ``floating_point_range`` / ``integer_range`` (so
rclpy rejects an out-of-range ``ros2 param set`` itself), the strict loader its check of a
params file, and the config dataclasses' ``__post_init__`` their per-field check
(:func:`range_errors`). Cross-field rules (``T1 < T2``, ``min_target_features <=
n_features``) and the choices of string fields stay with their dataclass.

Bounds are closed, as rclpy's ranges are: an open bound of the model (``d_over_nz < 0``,
``0 < output_filter``) is written as the nearest value that still makes sense.

No imports from the rest of the package, so every core module can use it.
"""
from __future__ import annotations

import math
from typing import Any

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
    'controller.pose_h': (1e-3, 10.0), 'controller.pose_e0': (1e-4, 1.0),
    'controller.pose_blend_s': (0.01, 100.0), 'controller.pose_filter_xz': (0.01, 1.0),
    'controller.pose_filter_phi': (0.01, 1.0), 'controller.focal_prior': (1e-6, 1e6),
    'controller.pose_phi_epipoles_m': (0.0, 100.0), 'controller.focal_band': (0.0, 1.0),
    'controller.scale_band': (0.0, 3.0),
    'controller.focal_margin': (0.0, 0.5),
    'controller.converge_pose_m': (1e-4, 10.0),
    'controller.converge_phi_deg': (1e-3, 45.0),
    'controller.converge_h13_px': (1e-3, 100.0), 'controller.converge_h33': (1e-5, 1.0),
    'controller.converge_hold_s': (0.0, 60.0),
    'controller.reapproach_e0': (0.0, 100.0), 'controller.reapproach_after_s': (0.0, 600.0),
    'controller.reapproach_max': (0, 100), 'controller.give_up_s': (0.1, 3600.0),
    'policy.inlier_margin': (0.0, 10.0), 'policy.parallax_px': (0.0, 1000.0),
    'policy.epipole_jump_px': (0.0, 1e5), 'policy.min_dwell_s': (0.0, 100.0),
    'policy.final_homography_s': (-1.0, 1e4), 'policy.final_fraction': (0.0, 1.0),
    'policy.schedule_start': (0, 1),
    'estimator.f_threshold_px': (0.01, 100.0), 'estimator.h_threshold_px': (0.01, 100.0),
    'estimator.confidence': (0.5, 0.999999), 'estimator.max_iters': (1, 100000),
    'estimator.min_matches': (8, 100000), 'estimator.min_inliers': (4, 100000),
    'estimator.planar_ratio': (0.01, 1.0), 'estimator.h_prior_keep': (0.0, 1.0),
    'estimator.seed': (0, 2**31 - 1),
    'matcher.n_features': (1, 1000000), 'matcher.ratio': (0.01, 1.0),
    'matcher.max_matches': (0, 1000000), 'matcher.grid_rows': (1, 256),
    'matcher.grid_cols': (1, 256), 'matcher.min_target_features': (2, 1000000),
    'matcher.orb_scale_factor': (1.01, 4.0), 'matcher.orb_n_levels': (1, 32),
    'matcher.orb_fast_threshold': (1, 255),
    'matcher.sift_contrast_threshold': (1e-4, 0.99),
    'matcher.track_frames': (0, 100000), 'matcher.track_min_fraction': (0.0, 1.0),
    # the camera on the base (core.mount): a mount beyond these is not a wheeled robot's
    'mount.forward_m': (-2.0, 2.0), 'mount.left_m': (-1.0, 1.0),
    'mount.height_m': (0.01, 5.0), 'mount.roll_deg': (-45.0, 45.0),
    'mount.pitch_deg': (-60.0, 60.0), 'mount.yaw_deg': (-45.0, 45.0),
}


def range_errors(section: str, config: Any) -> list[str]:
    """Reasons the numeric fields of ``config`` (a ``section`` dataclass) leave their range.

    A bool in a numeric field is an error too (``k_c: true`` is not 1.0).
    """
    errs = []
    prefix = section + '.'
    for key, (lo, hi) in RANGES.items():
        if not key.startswith(prefix):
            continue
        name = key[len(prefix):]
        val = getattr(config, name)
        if isinstance(val, bool) or not isinstance(val, (int, float)) and not hasattr(
                val, '__float__'):
            errs.append(f'{name} must be a number in [{lo:g}, {hi:g}], got {val!r}')
            continue
        if not (math.isfinite(float(val)) and lo <= val <= hi):
            errs.append(f'{name} must be in [{lo:g}, {hi:g}], got {val!r}')
    return errs
