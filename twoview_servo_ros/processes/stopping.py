"""Ctrl-C and SIGTERM for the ``twoview-servo`` subcommands: stop cleanly, then at once.

:func:`install` (the CLI calls it before a subcommand runs) sets one handler for SIGINT and
SIGTERM:

- the FIRST signal records itself (:func:`requested`) and raises ``KeyboardInterrupt`` in
  the main thread, so the command's ``finally`` blocks stop its children and it writes what
  it has (``end_reason: interrupted``). Inside :func:`deferred` it only records itself: a
  loop that calls :func:`check` between steps raises there instead (the simulator run does
  this, so the interrupt never lands inside a ROS middleware call).
- a SECOND signal ends the process at once: every child registered with :func:`register`
  gets SIGKILL, one line goes to stderr, and the process exits with 130, no traceback.

Children are registered by the code that starts them (and unregistered once reaped), so a
second Ctrl-C during a slow shutdown leaves no orphan behind.
"""
from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
from typing import Any, Iterator, Optional

from ..core.outcome import EXIT_INTERRUPTED

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class _State:
    def __init__(self) -> None:
        self.signum = 0
        self.count = 0
        self.defer = 0
        self.children: list[subprocess.Popen] = []
        self.partial: dict[str, Any] = {}


_state = _State()


def _handler(signum: int, frame: Any) -> None:
    _state.count += 1
    if _state.count > 1:
        kill_children()
        try:
            os.write(2, b'\ninterrupted again: stopped at once\n')
        finally:
            os._exit(EXIT_INTERRUPTED)
    _state.signum = signum
    if not _state.defer:
        raise KeyboardInterrupt


def install() -> dict[int, Any]:
    """Take SIGINT and SIGTERM (main thread only; a no-op elsewhere); the handlers before."""
    previous: dict[int, Any] = {}
    try:
        for s in _SIGNALS:
            previous[s] = signal.signal(s, _handler)
    except ValueError:  # not the main thread
        return previous
    return previous


def restore(previous: dict[int, Any]) -> None:
    """Put back the handlers :func:`install` replaced."""
    for s, h in previous.items():
        signal.signal(s, h if h is not None else signal.SIG_DFL)


def reset() -> None:
    """Forget an earlier interrupt (a new command in the same process, a test)."""
    _state.signum = 0
    _state.count = 0
    _state.partial = {}


def requested() -> bool:
    """Whether SIGINT or SIGTERM arrived."""
    return bool(_state.signum)


def signal_name() -> str:
    return signal.Signals(_state.signum).name if _state.signum else ''


def check() -> None:
    """Raise ``KeyboardInterrupt`` if a stop was requested (for loops under ``deferred``)."""
    if _state.signum:
        raise KeyboardInterrupt


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Within the block the first signal only sets the flag; :func:`check` raises."""
    _state.defer += 1
    try:
        yield
    finally:
        _state.defer -= 1


def register(proc: subprocess.Popen) -> subprocess.Popen:
    """Kill ``proc`` too if a second signal ends this process at once."""
    _state.children.append(proc)
    return proc


def unregister(proc: Optional[subprocess.Popen]) -> None:
    if proc is not None and proc in _state.children:
        _state.children.remove(proc)


def kill_children() -> None:
    """SIGKILL every registered child still running (no wait: the kernel reaps them)."""
    for p in list(_state.children):
        try:
            if p.poll() is None:
                p.kill()
        except OSError:
            pass


def keep_partial(**items: Any) -> None:
    """What an interrupted command's JSON should hold (the CLI writes it on the way out)."""
    _state.partial.update(items)


def partial() -> dict[str, Any]:
    return dict(_state.partial)


def ignore_in_worker() -> None:
    """Pool initializer: a worker ignores SIGINT (a terminal sends it to the whole process
    group); the parent alone decides, and terminates the pool."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def exit_message() -> None:
    """The one line a command prints when it stops on a signal."""
    sys.stderr.write(f'\ninterrupted ({signal_name() or "SIGINT"}): stopped\n')
    sys.stderr.flush()
