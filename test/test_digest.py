"""The run digests of ``devtools.digest``: blind to the wall clock, not to the run."""
from twoview_servo_ros.devtools.digest import digest

ROWS = [{'t': 0.1, 'x': -1.2, 'z': -5.0, 'v': 0.3, 'compute_ms': 12.5},
        {'t': 0.2, 'x': -1.19, 'z': -4.97, 'v': 0.31, 'compute_ms': 80.0}]


def test_a_wall_time_changes_no_digest():
    other = [dict(r, compute_ms=r['compute_ms'] * 3) for r in ROWS]
    assert digest(ROWS) == digest(other)
    assert digest({'frames': 10, 'wall_s': 1.0}) == digest({'frames': 10, 'wall_s': 9.0})


def test_a_changed_step_changes_the_digest():
    other = [ROWS[0], dict(ROWS[1], x=-1.1900001)]
    assert digest(ROWS) != digest(other)
    assert digest({'frames': 10}) != digest({'frames': 11})
