"""The ``twoview-servo`` console script: :func:`twoview_servo_ros.cli.main`, where a Ctrl-C at
any moment ends with exit code 130 and no traceback.

The command's imports (numpy, OpenCV, the experiments' modules) take a second or more, and
``cli.main`` installs its signal handling only once they are done and the command line is
parsed: a Ctrl-C before that raised KeyboardInterrupt out of the import, with a traceback.
This module imports nothing but ``sys`` at its top (and the package's ``__init__``, which
imports nothing heavy), and imports the command inside the ``try``.
"""
from __future__ import annotations

import sys

#: ``core.outcome.EXIT_INTERRUPTED``, not imported from there: that import is what a
#: Ctrl-C may interrupt
EXIT_INTERRUPTED = 130


def main(argv: list[str] | None = None) -> int:
    try:
        from .cli import main as cli_main
        return cli_main(argv)
    except KeyboardInterrupt:  # before cli.main took over (it returns 130 itself after)
        return interrupted()


def interrupted() -> int:
    """Exit 130 with one line, quietly even if a second Ctrl-C comes while it is written."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # a second Ctrl-C ends the process at once
    try:
        sys.stderr.write('twoview-servo: interrupted while starting\n')
        sys.stderr.flush()
    except (OSError, ValueError):  # stderr closed: the exit code says it
        pass
    return EXIT_INTERRUPTED


if __name__ == '__main__':
    sys.exit(main())
