"""The give-up rule (core.giveup) and when progress bars are drawn (report), no ROS."""
import fcntl
import io
import os
import pty
import select
import struct
import sys
import termios

import pytest

from twoview_servo_ros import report
from twoview_servo_ros.core.giveup import GiveUp, end_reason
from twoview_servo_ros.core.outcome import END_REASONS


def rows(deltas, dt=0.1):
    return [{'t': k * dt, 'delta': d} for k, d in enumerate(deltas)]


def test_no_model_from_the_start_gives_up_after_give_up_s():
    g = GiveUp(2.0)
    reasons = [g.update(k * 0.1, False) for k in range(25)]
    first = reasons.index('no_model')
    assert first == 20  # 2.0 s after the first frame without a model, not before
    assert set(reasons[first:]) == {'no_model'} and set(reasons[:first]) == {None}


def test_model_lost_after_one_was_had_is_target_lost():
    assert end_reason(rows([-1] * 10 + [1] * 30 + [-1] * 31), False, 3.0) == 'target_lost'
    # a gap shorter than give_up_s is not an end
    assert end_reason(rows([1] * 10 + [-1] * 29 + [0] * 10), False, 3.0) == 'timed_out'


def test_end_reason_vocabulary_and_precedence():
    assert end_reason(rows([-1] * 100), True, 1.0) == 'converged'
    assert end_reason(rows([-1] * 100), False, 1.0) == 'no_model'
    assert end_reason(rows([0] * 100), False, 1.0) == 'timed_out'
    for r in ('converged', 'no_model', 'timed_out', 'target_lost'):
        assert r in END_REASONS


@pytest.mark.parametrize('bad', [0.0, -1.0, float('nan'), float('inf')])
def test_give_up_s_must_be_positive(bad):
    with pytest.raises(ValueError):
        GiveUp(bad)


def test_no_bar_when_stderr_is_not_a_terminal(monkeypatch):
    buf = io.StringIO()
    monkeypatch.setattr(sys, 'stderr', buf)
    assert not report.progress_enabled()
    with report.bar(3, 'x') as b:
        for _ in range(3):
            b.update()
    assert buf.getvalue() == ''


def test_bar_on_a_terminal_and_not_with_quiet(monkeypatch):
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack('HHHH', 24, 120, 0, 0))
    tty = os.fdopen(slave, 'w')
    try:
        monkeypatch.setattr(sys, 'stderr', tty)
        assert report.progress_enabled()
        assert not report.progress_enabled(quiet=True)
        with report.bar(3, 'sweep') as b:
            for _ in range(3):
                b.update()
        tty.flush()
        drawn = ''
        while select.select([master], [], [], 0.5)[0]:
            drawn += os.read(master, 65536).decode()
    finally:
        tty.close()
        os.close(master)
    assert 'sweep' in drawn and '3/3' in drawn and 'run/s' in drawn
