"""Digests of a sweep's runs, to show that a restructuring changed no run.

``python -m twoview_servo_ros.devtools.digest synthetic|sim [--n N] [--seed S] [--workers W]``
runs the sweep that ``twoview-servo sweep`` runs with the package defaults (synthetic: the
random starts of ``cli.synth_sweep_jobs``; sim: the mixed scene's rendered lockstep runs of
``experiments.sweep.jobs_for``) and prints, for each run, a digest of its rows (every control
step) and one of its summary, then one digest of all. Wall times and per-frame compute times
are left out: they differ from run to run while the run itself does not. Two checkouts that
print the same lines drove the robot the same way from every start.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
from typing import Any, Optional, Sequence


def _on_the_wall_clock(key: str) -> bool:
    """Summary and row keys measured on the wall clock (left out of the digests)."""
    return 'wall' in key or key.endswith('_ms') or key in ('fps', 'elapsed_s')


def _clean(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in sorted(obj.items())
                if not _on_the_wall_clock(k)}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, float):
        # repr of the float rounded to 12 digits: the same run gives the same text
        return repr(round(obj, 12)) if math.isfinite(obj) else repr(obj)
    return obj


def digest(obj: Any) -> str:
    """16 hex digits of the SHA-256 of ``obj`` without its wall-clock entries."""
    text = json.dumps(_clean(obj), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def synthetic_runs(n: int, seed: int) -> list[tuple[str, str]]:
    from .. import cli
    from ..core.synthetic import run_synthetic
    args = cli.build_parser().parse_args(['sweep', '--n', str(n), '--seed', str(seed)])
    out = []
    for job in cli.synth_sweep_jobs(args, cli.load_configs(None)):
        r = run_synthetic(job)
        out.append((digest(r.rows), digest(r.summary)))
    return out


def rendered_runs(n: int, seed: int, workers: int) -> list[tuple[str, str]]:
    from ..experiments import sweep
    jobs = sweep.jobs_for(n, seed, 'mixed', None, None)
    for j in jobs:
        j.keep_rows = True
    return [(digest(s['rows']), digest({k: v for k, v in s.items() if k != 'rows'}))
            for s in sweep.run_sweep(jobs, workers)]


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog='python -m twoview_servo_ros.devtools.digest',
                                 description=__doc__.split('\n\n')[0])
    ap.add_argument('world', choices=('synthetic', 'sim'), help='which sweep')
    ap.add_argument('--n', type=int, default=None,
                    help='runs (default 200 synthetic, 10 sim: the issue\'s checks)')
    ap.add_argument('--seed', type=int, default=0, help='the starts\' seed')
    ap.add_argument('--workers', type=int, default=2, help='sim: worker processes')
    a = ap.parse_args(argv)
    if a.world == 'synthetic':
        runs = synthetic_runs(a.n or 200, a.seed)
    else:
        runs = rendered_runs(a.n or 10, a.seed, a.workers)
    for i, (rows, summary) in enumerate(runs):
        print(i, rows, summary)
    print('all', digest(runs))
    return 0


if __name__ == '__main__':
    sys.exit(main())
