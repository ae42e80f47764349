"""The give-up rule (core.giveup) and when progress bars are drawn (report), no ROS."""
import dataclasses
import fcntl
import io
import os
import pty
import select
import struct
import sys
import termios
from types import SimpleNamespace

import pytest

from twoview_servo_ros.cli import report
from twoview_servo_ros.core.geometry_types import TwoViewGeometry
from twoview_servo_ros.core.giveup import GiveUp
from twoview_servo_ros.core.outcome import END_REASONS, exit_code
from twoview_servo_ros.core.params import configs_from_flat
from twoview_servo_ros.core.servo import ServoLoop

DEFAULTS = configs_from_flat({})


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


def servo_run(frames, give_up_s=1.0, abort_at=None):
    """A ServoLoop fed one frame per 0.1 s whose controller answers ``(has_model,
    converged)`` from ``frames``; the run's end reason after each frame."""
    loop = ServoLoop(dataclasses.replace(DEFAULTS['controller'], give_up_s=give_up_s),
                     DEFAULTS['policy'], 500.0)
    loop.start()
    answers = iter(frames)

    def step(stamp, g, now):
        has_model, converged = next(answers)
        return SimpleNamespace(converged=converged, v=0.1, w=0.0, delta=0 if has_model else -1,
                               measured={}, desired={}, estimates={}, phase='main')

    loop.ctrl.step = step
    reasons = []
    for k in range(len(frames)):
        if k == abort_at:
            loop.abort('bad_camera')
        v, w, state, _ = loop.step(TwoViewGeometry(stamp=k * 0.1, n_matches=0))
        reasons.append(loop.end_reason)
        assert state['end_reason'] == loop.end_reason
        if loop.end_reason:
            assert (v, w) == (0.0, 0.0)  # an ended run commands nothing
    return reasons


def test_the_verdict_beats_the_give_up_on_the_same_frame():
    # frame 10 (1.0 s without a model) is where the give-up fires; the verdict comes with it
    assert servo_run([(False, False)] * 10 + [(False, True)])[-1] == 'converged'
    assert servo_run([(False, False)] * 11)[-1] == 'no_model'
    assert servo_run([(True, False)] * 3 + [(False, False)] * 11)[-1] == 'target_lost'


def test_a_run_keeps_its_first_end_reason():
    """Once a run has ended, later frames change nothing: a model found again after
    no_model, a verdict after target_lost, a give-up after an abort; a run that never ends
    leaves no reason (the caller's timed_out at its duration)."""
    after_no_model = servo_run([(False, False)] * 11 + [(True, True)] * 5)
    assert after_no_model[10:] == ['no_model'] * 6 and set(after_no_model[:10]) == {''}
    assert servo_run([(True, False)] * 3 + [(False, False)] * 11 + [(True, True)] * 3
                     )[-1] == 'target_lost'
    aborted = servo_run([(False, False)] * 30, abort_at=2)
    assert aborted[2:] == ['bad_camera'] * 28
    assert servo_run([(True, False)] * 30)[-1] == ''
    for reason in ('no_model', 'target_lost', 'timed_out'):  # all three: not converged
        assert reason in END_REASONS and exit_code(reason) == 3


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
