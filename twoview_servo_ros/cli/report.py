"""How the ``twoview-servo`` commands report: ``logging`` for messages, tqdm for progress.

The library logs through ``logging`` (logger ``twoview_servo_ros.*``); only the CLI decides
the verbosity (:func:`setup_logging`: ``-q`` warnings only, default info, ``-v`` debug). The
final results (a table, a JSON) are output on stdout, not logging.

Progress bars are tqdm's (rate, ETA and a status field for free; kept up on PyPI and in the
distributions). :func:`progress_enabled` turns them off when stderr is not a terminal or
with ``--quiet``, so logs and pipes get no carriage-return litter; the JSON and exit codes
never depend on it. Log lines go through ``tqdm.write`` so they do not tear a bar.
"""
from __future__ import annotations

import logging
import sys
from typing import Any, Iterable, Optional

from tqdm import tqdm

ROOT_LOGGER = 'twoview_servo_ros'
_progress = {'on': None}  # None: decide from the terminal


class _TqdmHandler(logging.Handler):
    """Writes records above any live bar, on stderr."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            tqdm.write(self.format(record), file=sys.stderr)
        except Exception:  # logging must never break the command
            self.handleError(record)


def setup_logging(verbose: int = 0, quiet: bool = False) -> None:
    """The CLI's choice: WARNING with ``quiet``, INFO by default, DEBUG with ``-v``."""
    level = logging.WARNING if quiet else (logging.DEBUG if verbose else logging.INFO)
    log = logging.getLogger(ROOT_LOGGER)
    for h in list(log.handlers):
        if isinstance(h, _TqdmHandler):
            log.removeHandler(h)
    h = _TqdmHandler()
    h.setFormatter(logging.Formatter('[%(name_short)s] %(message)s'))
    h.addFilter(_short_name)
    log.addHandler(h)
    log.setLevel(level)
    log.propagate = False
    _progress['on'] = False if quiet else None


def _short_name(record: logging.LogRecord) -> bool:
    record.name_short = record.name.rsplit('.', 1)[-1]
    return True


def progress_enabled(quiet: bool = False) -> bool:
    """Bars only on a terminal, and not with ``--quiet``."""
    if quiet or _progress['on'] is False:
        return False
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


def bar(total: Optional[float] = None, desc: str = '', unit: str = 'run',
        quiet: bool = False, iterable: Optional[Iterable[Any]] = None, **kw: Any) -> tqdm:
    """A tqdm bar on stderr, disabled when :func:`progress_enabled` says so."""
    return tqdm(iterable=iterable, total=total, desc=desc, unit=unit, file=sys.stderr,
                disable=not progress_enabled(quiet), dynamic_ncols=True, leave=True, **kw)
