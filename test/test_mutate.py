"""The mutation check (devtools/mutate.py) still seeds its bugs: each mutant's target line is in
the core exactly once, and applying it changes only the copy."""
from pathlib import Path

import pytest

from twoview_servo_ros.devtools import mutate

PKG = Path(mutate.__file__).resolve().parents[1]


def test_the_issue_s_mutants_are_there():
    names = {m.name for m in mutate.MUTANTS}
    assert {'epipole_sign_estimated', 'gain_sign_k_c', 'accel_limit_ignored'} <= names
    assert all(m.path.startswith('core/') for m in mutate.MUTANTS)
    # the fast core tests: none of them needs ROS or the simulator
    root = PKG.parent
    for t in mutate.TESTS:
        text = (root / t).read_text()
        assert 'rclpy' not in text and 'pybullet' not in text and '.sim' not in text, t


@pytest.mark.parametrize('m', mutate.MUTANTS, ids=lambda m: m.name)
def test_each_mutant_applies_once_to_a_copy(m, tmp_path):
    src = (PKG / m.path).read_text()
    assert src.count(m.old) == 1 and m.old != m.new
    copy = tmp_path / 'twoview_servo_ros' / m.path
    copy.parent.mkdir(parents=True)
    copy.write_text(src)
    mutate.apply(m, tmp_path)
    assert copy.read_text() == src.replace(m.old, m.new)
    assert (PKG / m.path).read_text() == src  # the checkout is untouched
