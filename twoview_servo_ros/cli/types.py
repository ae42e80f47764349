"""argparse ``type=`` functions shared by every ``twoview-servo`` subcommand.

A bad value fails at parse time with exit code 2 and a message naming the option
(argparse prefixes ``argument --noise-px:`` to the ``ArgumentTypeError`` raised here), before
any run starts. ``nan`` and ``inf`` are refused everywhere: ``float('nan')`` parses, and would
otherwise travel into a run and come out as "nan cm".
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any, Callable, Mapping, Optional, Sequence

from ..core.outcome import EXIT_CODES_HELP

EPILOG = EXIT_CODES_HELP + ' (2 also for an option out of range, a missing file or bag).'

#: the simulator's worlds (``sim.scenes.SCENES``, pinned by a test; named here so that parsing
#: a command line does not load pybullet): the synthetic worlds' three names, procedurally
#: textured, and ``photo``, the mixed layout textured with photographs
RENDERED_SCENES = ('planar', 'general', 'mixed', 'photo')
#: the camera realism profiles of ``sim.image_profiles.PROFILES`` (pinned by a test)
IMAGE_PROFILES = ('clean', 'realistic', 'harsh')
#: the front ends a rendered sweep can put before the servo
#: (``experiments.bench.fronts.FRONT_NAMES``, pinned by a test): ours, bench's tutorial
#: baseline and its strong baseline
FRONTS = ('ours', 'tutorial', 'strong')


def _num(x: float) -> str:
    return str(x) if isinstance(x, int) else f'{x:g}'


def _bounds_text(lo: Optional[float], hi: Optional[float], lo_open: bool,
                 hi_open: bool) -> str:
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {_num(lo)}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {_num(hi)}")
    return ' and '.join(parts)


def number(lo: Optional[float] = None, hi: Optional[float] = None, *, lo_open: bool = False,
           hi_open: bool = False, integer: bool = False) -> Callable[[str], float]:
    """A ``type=`` that parses a finite number in ``[lo, hi]`` (open ends when asked).

    ``integer``: an int (``3``, not ``3.5``). The returned function is named after the range,
    which argparse shows in its own messages.
    """
    bounds = _bounds_text(lo, hi, lo_open, hi_open)
    kind = 'an integer' if integer else 'a finite number'
    want = f'{kind} {bounds}'.strip()

    def parse(text: str) -> float:
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not {want}') from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f'{text!r} is not {want}')
        if lo is not None and (value < lo or (lo_open and value == lo)):
            raise argparse.ArgumentTypeError(f'{text} is out of range: need {want}')
        if hi is not None and (value > hi or (hi_open and value == hi)):
            raise argparse.ArgumentTypeError(f'{text} is out of range: need {want}')
        return value

    parse.__name__ = want
    return parse


finite_float = number()
positive_float = number(0.0, lo_open=True)
non_negative_float = number(0.0)
positive_int = number(1, integer=True)
non_negative_int = number(0, integer=True)
seed = number(0, 2 ** 32 - 1, integer=True)         # numpy's SeedSequence takes non-negatives
domain_id = number(0, 232, integer=True)             # the ROS 2 / DDS domain id range


def image_size(text: str) -> str:
    """``WxH`` (e.g. ``1920x1080``), width and height in [16, 8192]; returned as given."""
    try:
        w, h = (int(v) for v in text.lower().split('x'))
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not WxH, e.g. 1920x1080') from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise argparse.ArgumentTypeError(f'{text}: width and height must be in [16, 8192]')
    return text


def cpu_spec(text: str) -> str:
    """``all``, ``same`` or a comma-separated list of core numbers (checked against the
    allowed cores when used)."""
    if text in ('all', 'same'):
        return text
    parts = [c.strip() for c in text.split(',')]
    if not parts or not all(c.isdigit() for c in parts):
        raise argparse.ArgumentTypeError(
            f"{text!r}: need 'all', 'same' or a list of core numbers like 0,1")
    return text


def existing_path(text: str) -> str:
    """A file or directory that exists (a bag, a params file, an image)."""
    if not Path(text).exists():
        raise argparse.ArgumentTypeError(f'{text} does not exist')
    return text


def rig(text: str) -> str:
    """A named rig (``sim.rigs.RIG_NAMES``) or a rig file that loads (its keys checked)."""
    from ..sim.rigs import load_rig
    try:
        load_rig(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc
    return text


def belief_error(text: str) -> tuple[str, float]:
    """``mount.pitch_deg=1.0``: a believed value off by this much (``--belief-error``)."""
    key, sep, val = text.partition('=')
    try:
        delta = float(val)
    except ValueError:
        delta = math.nan
    if not sep or not key or not math.isfinite(delta):
        raise argparse.ArgumentTypeError(f'{text!r}: need KEY=DELTA with a finite number, '
                                         'e.g. mount.pitch_deg=1.0')
    return key, delta


def choice(option: str, names: Sequence[str], old: Optional[Mapping[str, str]] = None,
           value: Optional[Mapping[str, str]] = None) -> Callable[[str], str]:
    """A ``type=`` for one of ``names`` (give ``metavar=choices_metavar(names)``).

    ``old``: earlier spellings -> the name they stand for; one is taken with a note on
    stderr that says the name to write (one spelling for one choice across the
    subcommands: ``--world synthetic`` and ``bench --loop synthetic``). ``value``: what the
    command receives for a name, where its code still uses another word (default the name).
    """
    old, value = dict(old or {}), dict(value or {})

    def parse(text: str) -> str:
        if text in old:
            print(f'twoview-servo: {option} {text} is the old spelling of {option} '
                  f'{old[text]}; write {old[text]}', file=sys.stderr)
            text = old[text]
        if text not in names:
            raise argparse.ArgumentTypeError(f'invalid choice: {text!r} (choose from '
                                             f'{", ".join(names)})')
        return value.get(text, text)

    parse.__name__ = f'{option} choice'
    parse.names = tuple(names)  # type: ignore[attr-defined]
    parse.old = old  # type: ignore[attr-defined]
    return parse


def choices_metavar(names: Sequence[str]) -> str:
    return '{' + ','.join(names) + '}'


def subcommand(sub: Any, name: str, help: str, doc: Optional[str],
               add_arguments: Optional[Callable[[argparse.ArgumentParser], None]] = None,
               func: Optional[Callable[[argparse.Namespace], int]] = None
               ) -> argparse.ArgumentParser:
    """A subcommand's parser: ``doc`` (its module's docstring) as the description, laid out
    as written, the exit codes at the end of ``--help``, then ``add_arguments`` and ``func``
    (what the command runs) when given."""
    p = add_epilog(sub.add_parser(name, help=help, description=doc,
                                  formatter_class=argparse.RawDescriptionHelpFormatter))
    if add_arguments is not None:
        add_arguments(p)
    if func is not None:
        p.set_defaults(func=func)
    return p


def add_epilog(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The exit codes at the end of ``--help`` (the same text for every subcommand)."""
    p.epilog = f'{p.epilog}\n\n{EPILOG}' if p.epilog else EPILOG
    return p
