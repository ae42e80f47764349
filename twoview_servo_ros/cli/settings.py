"""``--set KEY=VALUE``: any parameter of the schema on the command line, over the params file.

Every subcommand that reads a params file (``--params``) takes ``--set`` too (repeatable; a
later one wins). ``KEY`` is a parameter's dotted name as in the params YAML
(``controller.k_c``, ``policy.name``, ``limits.v_max``, ``camera_rate_hz``, ...); ``VALUE``
is read as YAML (``2``, ``0.5``, ``true``, ``[0.1, 0.0]``; a string parameter takes the
text as given). Checked as a params file is (``core.params``): an unknown name, naming the
nearest one, a value of the wrong type or out of range is exit 2 with argparse's message,
before anything runs.

The settings reach everything a run starts: :func:`overlay` writes the ``--params`` file
(the package defaults when none) with the settings in the section of each node that
declares them, so that they beat both the file's ``/**`` and its node sections (ROS 2's
precedence), and the command reads that file instead; the node processes of ``sim`` and
``bench`` and the workers of a sweep get it the same way. A command's own option for a
value (``--rho``, ``--give-up-s``, ``sim --scene``) still wins over ``--set``.
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import Any, Callable, Optional

#: the options whose params file the settings go over (bench's closed loop has its own)
PARAMS_OPTIONS = ('params', 'loop_params')


def parse_setting(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` -> ``(key, value)`` of the parameter's type, range-checked."""
    import yaml

    from ..core import params as P
    key, sep, raw = text.partition('=')
    key = key.strip()
    if not sep or not key:
        raise argparse.ArgumentTypeError(f'{text!r}: need KEY=VALUE, e.g. controller.k_c=0.5')
    known = P.known_names()
    if key not in known:
        heads = sorted({k.split('.', 1)[0] for k in known if '.' in k})
        head = key.split('.', 1)[0]
        if '.' in key and head not in heads:
            raise argparse.ArgumentTypeError(f"unknown section '{head}' in {key!r}"
                                             f'{P.nearest(head, heads)}')
        raise argparse.ArgumentTypeError(f"unknown parameter '{key}'{P.nearest(key, known)}")
    default = known[key]
    try:
        value = yaml.safe_load(raw) if raw.strip() else ''
    except yaml.YAMLError:
        value = raw
    if isinstance(default, str) and not isinstance(value, str):
        value = raw  # a string parameter takes the text as written ('true', '1')
    if isinstance(default, list) and default and isinstance(default[0], float) \
            and isinstance(value, list) and all(isinstance(v, (int, float))
                                                and not isinstance(v, bool) for v in value):
        value = [float(v) for v in value]  # [0.1, 0] is a list of numbers, as in Python
    try:
        value = P.coerce(key, value, default, from_file=False)
    except P.ParamsError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    lo_hi = P.range_of(key)
    if lo_hi is not None and isinstance(value, (int, float)) and not isinstance(value, bool) \
            and not (lo_hi[0] <= value <= lo_hi[1]):
        raise argparse.ArgumentTypeError(f'{key} = {value!r} outside [{lo_hi[0]:g}, '
                                         f'{lo_hi[1]:g}]')
    return key, value


def add_set_arg(p: argparse.ArgumentParser) -> None:
    """``--set`` on a subcommand that reads a params file (and has no ``--set`` of its own)."""
    if '--params' not in p._option_string_actions or '--set' in p._option_string_actions:
        return
    p.add_argument('--set', dest='param_sets', metavar='KEY=VALUE', action='append',
                   type=parse_setting, default=[],
                   help='set one parameter of the params file (repeatable; a later one '
                   'wins), e.g. --set controller.k_c=0.5 --set policy.name=inliers: any '
                   "name of the parameter table, checked as in a params file; the command's "
                   'own options win over it')


def overlay_document(path: Optional[str], sets: list[tuple[str, Any]]) -> dict[str, Any]:
    """The params document of ``path`` (checked; empty when None) with ``sets`` in the node
    section of every node that declares each name."""
    from ..core import params as P
    doc = P.read_params_document(path) if path else {}
    for key, value in sets:
        for node in P.NODES:
            if key in P.node_defaults(node):
                doc.setdefault(node, {})[key] = value
    return {(name if name == P.WILDCARD else '/' + name):
            {P.ROS_PARAMETERS: P.unflatten(flat)} for name, flat in doc.items()}


def _no_aliases_dumper() -> type:
    import yaml

    class NoAliases(yaml.SafeDumper):
        """rcl's params parser refuses YAML aliases (a list set on two nodes would be one)."""

        def ignore_aliases(self, data: Any) -> bool:
            return True
    return NoAliases


def overlay(args: argparse.Namespace) -> Callable[[], None]:
    """Point ``args.params`` (and a given ``args.loop_params``) at a file with the
    ``--set`` settings over it; returns what removes that file again (a no-op without
    settings). A bad params file is a ``ParamsError`` (exit 2)."""
    import yaml
    sets = list(getattr(args, 'param_sets', None) or ())
    if not sets:
        return lambda: None
    _NoAliases = _no_aliases_dumper()
    tmp = tempfile.TemporaryDirectory(prefix='twoview-servo-set-')
    try:
        for attr in PARAMS_OPTIONS:
            if not hasattr(args, attr) or (attr != 'params' and not getattr(args, attr)):
                continue
            given = getattr(args, attr)
            out = Path(tmp.name) / f'{attr}.yaml'
            out.write_text(f'# {Path(given).name if given else "the package defaults"} with '
                           f'--set ' + ' '.join(f'{k}={v!r}' for k, v in sets) + '\n'
                           + yaml.dump(overlay_document(given, sets), Dumper=_NoAliases,
                                       sort_keys=False))
            setattr(args, attr, str(out))
    except BaseException:
        tmp.cleanup()
        raise
    return tmp.cleanup
