"""The debug image's cost figure (experiments/bench/debug_view.py): it times real drawings."""
import json

import pytest

from twoview_servo_ros.experiments.bench import debug_view as B

pytestmark = pytest.mark.sim


def test_the_figure_times_drawings_of_the_rendered_pair(tmp_path):
    rep = B.debug_view_cost('mixed', 0, repeats=3, poses=[(0.3, -1.5, 5.0)])
    (pose,) = rep['poses']
    assert pose['matches'] >= 50 and pose['f_inliers'] > 0  # a real pair, really matched
    assert pose['image_shape'] == [480, 1280, 3]  # current | target, the camera's size
    for k in ('wall_ms', 'cpu_ms'):
        assert 0.0 < rep[k]['median'] <= rep[k]['p99'] < 1000.0
    out = tmp_path / 'dv.json'
    assert B.main(['--repeats', '2', '--json', str(out)]) == 0
    assert len(json.loads(out.read_text())['poses']) == len(B.POSES)
