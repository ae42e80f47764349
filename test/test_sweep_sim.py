"""The rendered sweep (tools/sweep_sim.py): its starts, its report and its runs' endings."""
import math

import numpy as np
import pytest

from twoview_servo_ros.core.frames import Pose2D
from twoview_servo_ros.tools import sweep_sim as S


def test_starts_keep_the_scene_in_view():
    """Every start sees the aim point within the 60 deg view, and the draw is seeded."""
    starts = S.sample_starts(200, seed=4)
    assert starts == S.sample_starts(200, seed=4)
    assert starts != S.sample_starts(200, seed=5)
    for s in starts:
        assert S.Z_RANGE_M[0] <= s.z <= S.Z_RANGE_M[1]
        assert abs(s.x) <= S.LATERAL_FRACTION * abs(s.z) + 1e-12
        # bearing of the aim point in the camera: within half the field of view
        aim = math.atan2(s.x, S.AIM_Z_M - s.z)
        assert abs(math.degrees(s.phi - aim)) <= S.HEADING_SPREAD_DEG + 1e-9 < 30.0
    zs = np.array([s.z for s in starts])
    assert zs.min() < -9.0 and zs.max() > -2.5  # the whole depth range is drawn


def run(x, z, phi, e_pos, e_phi, converged, reason='converged'):
    return {'start': {'x': x, 'z': z, 'phi_deg': phi}, 'converged': converged,
            'final_error': {'position_m': e_pos, 'x_m': e_pos, 'z_m': 0.0, 'phi_deg': e_phi},
            'end_reason': reason}


def test_report_precision_and_recall():
    runs = [run(0, -3, 0, 0.01, 0.1, True),             # claims it, is there
            run(0, -4, 0, 0.11, 1.2, True),             # claims it, is not (false verdict)
            run(0, -5, 0, 0.02, 0.3, False, 'timed_out'),  # there, does not say so
            run(0, -6, 0, 0.60, 40.0, False, 'target_lost')]
    rep = S.report(runs, scene='mixed')
    assert rep['n'] == 4 and rep['success_rate'] == 0.5
    assert rep['verdict_precision'] == 0.5 and rep['verdict_recall'] == 0.5
    assert rep['end_reasons'] == {'converged': 2, 'timed_out': 1, 'target_lost': 1}
    assert rep['position_m']['max'] == 0.60 and rep['scene'] == 'mixed'


def test_success_map_is_drawn(tmp_path):
    runs = [run(0.5, -3, 5, 0.01, 0.1, True), run(-1, -8, -5, 0.3, 4.0, False, 'no_model')]
    path = tmp_path / 'map.png'
    S.plot_success_map(runs, str(path), 'test')
    assert path.stat().st_size > 10_000 and path.read_bytes()[:4] == b'\x89PNG'


def test_a_start_facing_away_ends_with_no_model():
    """Heading 180 deg: the scene is behind the camera, the servo gives up by itself (the
    controller's give_up_s) and the run names why, in seconds of servo time."""
    s = S.run_rendered(S.RenderedRun(start=Pose2D(0.0, -4.0, math.pi), give_up_s=1.0))
    assert s['end_reason'] == 'no_model', s.get('error')
    assert s['converged'] is False and s['duration_s'] <= 1.2
    assert s['final_error']['phi_deg'] == pytest.approx(180.0, abs=0.5)
