"""Write the README's parameter table and the params file's ``/**`` block from the schema.

``python -m twoview_servo_ros.devtools.docs`` rewrites both in the source tree;
``--check`` only compares and exits 1 naming the file that differs (``make docs`` /
``test/test_schema.py``). The table sits in README.md between :data:`BEGIN` and :data:`END`;
the block is everything of ``config/twoview_servo.yaml`` before :data:`NODE_SECTIONS`.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..core import schema

ROOT = Path(__file__).resolve().parents[2]
BEGIN = '<!-- parameter table: written by devtools/docs.py -->'
END = '<!-- end of parameter table -->'
NODE_SECTIONS = '# Per-node settings'


def readme_text(old: str) -> str:
    """``old`` README text with the table between the markers replaced."""
    head, sep, rest = old.partition(BEGIN)
    if not sep or END not in rest:
        raise ValueError(f'README.md has no {BEGIN!r} ... {END!r} block')
    tail = rest.partition(END)[2]
    return f'{head}{BEGIN}\n{schema.params_table()}{END}{tail}'


def yaml_text(old: str) -> str:
    """``old`` params file with its ``/**`` block (all before the node sections) replaced."""
    idx = old.find(NODE_SECTIONS)
    if idx < 0:
        raise ValueError(f'the params file has no {NODE_SECTIONS!r} line')
    return schema.wildcard_yaml() + '\n' + old[idx:]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--check', action='store_true', help='compare only; exit 1 on a difference')
    args = ap.parse_args(argv)
    targets = ((ROOT / 'README.md', readme_text),
               (ROOT / 'config' / 'twoview_servo.yaml', yaml_text))
    stale = []
    for path, render in targets:
        old = path.read_text()
        new = render(old)
        if new != old:
            stale.append(path.name)
            if not args.check:
                path.write_text(new)
    if args.check and stale:
        print(f'out of date with core/schema.py: {", ".join(stale)} (run python -m '
              'twoview_servo_ros.devtools.docs)', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
