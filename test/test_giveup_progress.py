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

from twoview_servo_ros.cli import report
from twoview_servo_ros.core.giveup import GiveUp
from twoview_servo_ros.core.outcome import END_REASONS


def first_reason(deltas, give_up_s, dt=0.1):
    """The rule fed one frame per servo-state delta (-1: no model); its first answer."""
    g = GiveUp(give_up_s)
    return next((r for k, d in enumerate(deltas) if (r := g.update(k * dt, d >= 0))), None)


def test_no_model_from_the_start_gives_up_after_give_up_s():
    g = GiveUp(2.0)
    reasons = [g.update(k * 0.1, False) for k in range(25)]
    first = reasons.index('no_model')
    assert first == 20  # 2.0 s after the first frame without a model, not before
    assert set(reasons[first:]) == {'no_model'} and set(reasons[:first]) == {None}


def test_model_lost_after_one_was_had_is_target_lost():
    assert first_reason([-1] * 10 + [1] * 30 + [-1] * 31, 3.0) == 'target_lost'
    # a gap shorter than give_up_s is not an end
    assert first_reason([1] * 10 + [-1] * 29 + [0] * 10, 3.0) is None


def test_end_reason_vocabulary_and_precedence():
    assert first_reason([-1] * 100, 1.0) == 'no_model'
    assert first_reason([0] * 100, 1.0) is None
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
        # the CLI's last -q in this process (another test's in-process run) must not decide
        monkeypatch.setitem(report._progress, 'on', None)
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
