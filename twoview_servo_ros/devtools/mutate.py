"""Mutation check: seed known bugs into the core, one at a time, and see the tests fail.

``python -m twoview_servo_ros.devtools.mutate [--only NAME ...] [--json FILE]`` (``make
mutate``). For each mutant in ``MUTANTS`` the package and its tests are copied to a temporary
directory, one line of the core is replaced there (the checkout is never touched), and the
fast core tests (``TESTS``: no ROS, no simulator) run on the copy with ``pytest -x``. A mutant
is *killed* when a test fails; the first failing test is reported. A *survivor* names a bug
the suite does not catch. The unmutated copy runs first: it must pass, or nothing is known.

Exit code 0 when every mutant was killed, 3 when one survived, 1 when the unmutated suite
fails (or a mutation no longer applies: the line it targets has changed).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

from ..core.outcome import EXIT_NOT_CONVERGED, EXIT_OK, EXIT_RUNTIME

ROOT = Path(__file__).resolve().parents[2]
TESTS = ('test/test_core_models.py', 'test/test_core_estimation.py',
         'test/test_core_control.py', 'test/test_features.py')
# the long synthetic loops (noise, focal and principal-point errors, other scenes) and the
# 300-example fuzz test are left out, so a pass takes minutes; the noise-free loops from the
# four paper starts, the posture-law and the property tests stay (``--keyword ''``: all)
KEYWORD = ('not with_pixel_noise and not other_scenes and not focal and not principal_point'
           ' and not rho_changes and not paper_homography_law and not fixed_schedule'
           ' and not general_scene and not planar_scene_is and not same_seed'
           ' and not never_raises')


@dataclass(frozen=True)
class Mutant:
    name: str
    path: str          # relative to the package directory
    old: str           # must occur exactly once
    new: str
    bug: str           # what a user would see


MUTANTS: tuple[Mutant, ...] = (
    Mutant('epipole_sign_estimated', 'core/estimation.py',
           'return float(e_c[0] / e_c[2]), float(e_t[0] / e_t[2])',
           'return float(-e_c[0] / e_c[2]), float(e_t[0] / e_t[2])',
           'the current epipole e_cx measured from F with the wrong sign'),
    Mutant('epipole_sign_model', 'core/models.py',
           'return alpha_x * math.tan(phi - psi), -alpha_x * math.tan(psi)',
           'return alpha_x * math.tan(phi - psi), alpha_x * math.tan(psi)',
           'the target epipole e_tx of eq. 3 with the wrong sign'),
    Mutant('gain_sign_k_c', 'core/controllers.py',
           'super().__init__((config.k_c, config.k_t), config.blend_s, camera_offset)',
           'super().__init__((-config.k_c, config.k_t), config.blend_s, camera_offset)',
           'the epipolar tracking gain k_c with the wrong sign (unstable e_cx error)'),
    Mutant('gain_sign_pose_k', 'core/endphase/posture.py',
           'w = c.pose_k * a_s + ',
           'w = -c.pose_k * a_s + ',
           "the posture law's bearing gain k with the wrong sign"),
    Mutant('accel_limit_ignored', 'core/p3dx.py',
           '    if dt > 0.0:\n        dv, dw = limits.a_max * dt, limits.alpha_max * dt',
           '    if False:\n        dv, dw = limits.a_max * dt, limits.alpha_max * dt',
           'saturate() ignores the acceleration limits'),
    Mutant('h13_sign_model', 'core/models.py',
           'h13 = alpha_x * (math.sin(phi) +',
           'h13 = -alpha_x * (math.sin(phi) +',
           'h13 of eq. 9 with the wrong sign'),
    Mutant('kinematics_sign', 'core/frames.py',
           'return Pose2D(x - math.sin(mid) * chord',
           'return Pose2D(x + math.sin(mid) * chord',
           'the unicycle moves x the wrong way (eq. 2: dx = -sin(phi) v)'),
    Mutant('track_stale_points', 'core/features.py',
           'return Matches(p1[keep].astype(np.float32), last.target_px[keep],',
           'return Matches(last.current_px[keep], last.target_px[keep],',
           'tracked frames repeat the last points: the matches stop following the image'),
    Mutant('track_no_forward_backward', 'core/features.py',
           '& np.isfinite(fb) & (fb < _FB_PX)',
           '& np.isfinite(fb)',
           'tracks that the backward flow does not confirm are kept (a new view is "tracked")'),
    Mutant('verdict_rest_ignored', 'core/switching.py',
           'if live and (at_rest or not needs_rest) and',
           'if live and (True or not needs_rest) and',
           'the verdict accepts the whole tolerances while the law still drives the robot'),
)

_FAILED = re.compile(r'^(?:FAILED|ERROR) (\S+)', re.M)


def copy_tree(dst: Path) -> None:
    """The package, its tests and config into ``dst`` (no build outputs, no caches)."""
    ignore = shutil.ignore_patterns('__pycache__', '*.pyc', '.pytest_cache', '.hypothesis')
    for name in ('twoview_servo_ros', 'test', 'config'):
        shutil.copytree(ROOT / name, dst / name, ignore=ignore)
    for name in ('setup.cfg', 'setup.py', 'package.xml'):
        if (ROOT / name).is_file():
            shutil.copy2(ROOT / name, dst / name)


def apply(m: Mutant, tree: Path) -> None:
    f = tree / 'twoview_servo_ros' / m.path
    text = f.read_text()
    n = text.count(m.old)
    if n != 1:
        raise RuntimeError(f'mutant {m.name}: {m.path} has {n} copies of its target line')
    f.write_text(text.replace(m.old, m.new))


def run_tests(tree: Path, tests: Sequence[str], keyword: str, timeout_s: float) -> dict:
    """pytest -x on the copy; the first failing test (None when all passed)."""
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONDONTWRITEBYTECODE='1')
    cmd = [sys.executable, '-m', 'pytest', '-x', '-q', '-rfE', '-p', 'no:cacheprovider',
           '-o', 'addopts=', *tests] + (['-k', keyword] if keyword else [])
    t0 = time.monotonic()
    try:
        proc = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True,
                              timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return {'passed': False, 'killed_by': f'timeout after {timeout_s:g} s',
                'seconds': time.monotonic() - t0}
    failed = _FAILED.findall(proc.stdout)
    if failed:
        killed_by: Optional[str] = failed[0]
    else:
        killed_by = None if proc.returncode == 0 else f'pytest exit {proc.returncode}'
    return {'passed': proc.returncode == 0, 'rc': proc.returncode, 'killed_by': killed_by,
            'seconds': time.monotonic() - t0,
            'tail': '' if proc.returncode in (0, 1) else proc.stdout[-2000:]}


def one(m: Optional[Mutant], tests: Sequence[str], keyword: str, timeout_s: float) -> dict:
    with tempfile.TemporaryDirectory(prefix='mutant_') as tmp:
        tree = Path(tmp)
        copy_tree(tree)
        if m is not None:
            apply(m, tree)
        return run_tests(tree, tests, keyword, timeout_s)


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog='python -m twoview_servo_ros.devtools.mutate',
                                 description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--only', nargs='+', metavar='NAME', choices=[m.name for m in MUTANTS],
                    help='these mutants only')
    ap.add_argument('--tests', nargs='+', default=list(TESTS), help='test files to run')
    ap.add_argument('--keyword', default=KEYWORD, help="pytest -k expression ('' for all)")
    ap.add_argument('--timeout', type=float, default=1800.0, help='seconds per mutant')
    ap.add_argument('--json', help='write the results here')
    ap.add_argument('--list', action='store_true', help='list the mutants and exit')
    args = ap.parse_args(argv)
    mutants = [m for m in MUTANTS if not args.only or m.name in args.only]
    if args.list:
        for m in mutants:
            print(f'{m.name:<26}{m.path:<22}{m.bug}')
        return EXIT_OK
    base = one(None, args.tests, args.keyword, args.timeout)
    print(f"unmutated: {'pass' if base['passed'] else 'FAIL'} ({base['seconds']:.0f} s)",
          flush=True)
    if not base['passed']:
        print(f"the unmutated suite fails ({base['killed_by']}): nothing to learn",
              file=sys.stderr)
        return EXIT_RUNTIME
    rows = []
    for m in mutants:
        try:
            r = one(m, args.tests, args.keyword, args.timeout)
        except RuntimeError as exc:
            print(str(exc), file=sys.stderr)
            return EXIT_RUNTIME
        row = {'mutant': m.name, 'file': m.path, 'bug': m.bug, 'killed': not r['passed'],
               'killed_by': r['killed_by'], 'seconds': round(r['seconds'], 1)}
        rows.append(row)
        print(f"{m.name:<26}{'killed' if row['killed'] else 'SURVIVED':<10}"
              f"{row['seconds']:6.0f} s  {row['killed_by'] or '-'}", flush=True)
    survivors = [r['mutant'] for r in rows if not r['killed']]
    print(f'{len(rows) - len(survivors)} of {len(rows)} mutants killed'
          + (f'; survived: {", ".join(survivors)}' if survivors else ''))
    if args.json:
        Path(args.json).write_text(json.dumps({'tests': list(args.tests),
                                               'keyword': args.keyword, 'unmutated': base,
                                               'mutants': rows}, indent=1))
    return EXIT_NOT_CONVERGED if survivors else EXIT_OK


if __name__ == '__main__':
    raise SystemExit(main())
