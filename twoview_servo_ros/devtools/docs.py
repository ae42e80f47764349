"""Write the parameter table and the package params file from the schema (core/schema.py).

``python -m twoview_servo_ros.devtools.docs`` rewrites both in the source tree;
``--check`` only compares and exits 1 naming the file that differs (``make docs`` /
``test/test_schema.py``). Both files are written whole: ``docs/parameters.md``
(``schema.params_page``) and ``config/twoview_servo.yaml`` (``schema.params_yaml``).
The README's table, if it still has one, is not written here any more: the table's page
is docs/parameters.md.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Callable

from ..core import schema

ROOT = Path(__file__).resolve().parents[2]
#: file under the source tree -> what it must hold
TARGETS: dict[str, Callable[[], str]] = {
    'docs/parameters.md': schema.params_page,
    'config/twoview_servo.yaml': schema.params_yaml,
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--check', action='store_true', help='compare only; exit 1 on a difference')
    args = ap.parse_args(argv)
    stale = []
    for rel, render in TARGETS.items():
        path = ROOT / rel
        new = render()
        old = path.read_text() if path.is_file() else None
        if new != old:
            stale.append(rel)
            if not args.check:
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(new)
    if args.check and stale:
        print(f'out of date with core/schema.py: {", ".join(stale)} (run python -m '
              'twoview_servo_ros.devtools.docs)', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
