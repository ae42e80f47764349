"""`twoview-servo`: experiments outside ROS (synth, paper, sweep) and the simulator loop."""
from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from . import one_blas_thread
from .core.frames import Pose2D
from .core.metrics import success
from .core.params import node_configs

PAPER_STARTS = ((-2.0, -10.0, -20.0), (-8.0, -20.0, -10.0), (5.0, -15.0, 5.0))
REAL_START = (1.0, -3.0, 0.0)
CONTROLLERS = {'switching': None, 'epipolar': 'epipolar', 'homography': 'homography'}


def load_configs(path: Optional[str]) -> dict:
    """The section configs of the package defaults with ``path`` (an overlay) on top.

    Strict: an unknown section, node or key, or a wrong type, is a ``ParamsError`` (a
    ValueError: exit 2) naming it and the nearest valid name.
    """
    return node_configs(path)[0]


def progress(i: int, n: int, label: str = '') -> None:
    """A one-line progress bar on stderr."""
    width = 30
    k = int(width * i / max(n, 1))
    sys.stderr.write(f'\r[{"#" * k}{"." * (width - k)}] {i}/{n} {label:<30}')
    if i >= n:
        sys.stderr.write('\n')
    sys.stderr.flush()


def synth_config(args, configs: dict, **over):
    from .core.synthetic import SynthConfig
    policy = configs['policy']
    name = CONTROLLERS[args.controller]
    if name:
        policy = dataclasses.replace(policy, name=name)
    elif getattr(args, 'policy', None):
        policy = dataclasses.replace(policy, name=args.policy)
    controller = configs['controller']
    if getattr(args, 'rho', None) is not None:
        controller = dataclasses.replace(controller, rho=args.rho)
    kw = dict(start=Pose2D(args.start[0], args.start[1], math.radians(args.start[2])),
              scene=args.scene, noise_px=args.noise_px, seed=args.seed,
              duration=args.duration, focal_scale=args.focal_scale,
              principal_offset_px=args.principal_offset_px, controller=controller,
              policy=policy, estimator=configs['estimator'])
    kw.update(over)
    return SynthConfig(**kw)


def cmd_synth(args) -> int:
    from .core.synthetic import run_synthetic
    from .tools.plots import plot_run
    configs = load_configs(args.params)
    result = run_synthetic(synth_config(args, configs))
    s = result.summary
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(s, indent=2))
    if args.plot:
        Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
        plot_run(result.rows, args.plot, f'synth {args.scene} start {tuple(args.start)}')
    e = s['final_error']
    print(f"final error: {e['position_m'] * 100:.2f} cm (x {e['x_m'] * 100:.2f}, "
          f"z {e['z_m'] * 100:.2f}), phi {e['phi_deg']:.3f} deg; converged={s['converged']}; "
          f"switches at {[round(x, 1) for x in s['switch_times_s']]}; "
          f"duration {s['duration_s']:.1f} s")
    return 0


def _run_one(job):
    from .core.synthetic import run_synthetic
    cfg = job
    return run_synthetic(cfg)


def cmd_paper(args) -> int:
    """Figs. 3, 5, 7, 8, 9, 10 of the paper from the synthetic loop, with a table."""
    from .core.synthetic import SynthConfig, run_synthetic
    from .tools.plots import plot_overlay, plot_run, plot_sweep
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfgs = load_configs(args.params)
    base = dict(controller=cfgs['controller'], estimator=cfgs['estimator'], seed=args.seed)
    pol = cfgs['policy']

    def pose(s):
        return Pose2D(s[0], s[1], math.radians(s[2]))

    jobs = []  # (figure, label, SynthConfig)
    for s in PAPER_STARTS:
        jobs.append(('fig3', str(s), SynthConfig(start=pose(s), scene='mixed',
                     policy=dataclasses.replace(pol, name='epipolar'),
                     stop_on_converged=False, duration=100.0, **base)))
        jobs.append(('fig5', str(s), SynthConfig(start=pose(s), scene='planar',
                     policy=dataclasses.replace(pol, name='homography'), **base)))
        jobs.append(('fig8', str(s), SynthConfig(
            start=pose(s), scene='mixed', policy=dataclasses.replace(
                pol, name='schedule', schedule_s=(10.0, 20.0, 35.0, 50.0)), **base)))
    jobs.append(('fig7_planar', '(-2,-10,-20) planar', SynthConfig(
        start=pose(PAPER_STARTS[0]), scene='planar', policy=pol, **base)))
    jobs.append(('fig7_general', '(-2,-10,-20) general', SynthConfig(
        start=pose(PAPER_STARTS[0]), scene='general', policy=pol, **base)))
    jobs.append(('fig9_clean', 'sigma 0', SynthConfig(start=pose(PAPER_STARTS[0]),
                                                      scene='mixed', policy=pol, **base)))
    jobs.append(('fig9_noise', 'sigma 1 px', SynthConfig(start=pose(PAPER_STARTS[0]),
                 scene='mixed', policy=pol, noise_px=1.0, **base)))
    focal = [0.5, 0.75, 0.9, 1.0, 1.1, 1.25, 1.5]
    offs = [-20.0, -10.0, -5.0, 0.0, 5.0, 10.0, 20.0]
    hom = dataclasses.replace(pol, name='homography')
    for f in focal:
        jobs.append(('fig10a', f'f x{f}', SynthConfig(start=pose(PAPER_STARTS[0]),
                     scene='planar', policy=hom, focal_scale=f, **base)))
    for o in offs:
        jobs.append(('fig10b', f'x0 {o:+g}px', SynthConfig(
            start=pose(PAPER_STARTS[0]), scene='planar', policy=hom,
            principal_offset_px=o, **base)))
    results = []
    for i, (fig, label, cfg) in enumerate(jobs):
        progress(i, len(jobs), f'{fig} {label}')
        results.append((fig, label, run_synthetic(cfg)))
    progress(len(jobs), len(jobs), 'done')

    def group(name):
        return [(lab, r.rows) for f, lab, r in results if f == name]

    plot_overlay(group('fig3'), str(out / 'fig3_epipolar.png'), ['e_cx', 'e_tx'],
                 'Fig. 3: epipolar-based control')
    plot_overlay(group('fig5'), str(out / 'fig5_homography.png'), ['h13', 'h33'],
                 'Fig. 5: homography-based control (planar scene)')
    plot_overlay(group('fig8'), str(out / 'fig8_switches.png'), ['delta', 'v', 'w'],
                 'Fig. 8: arbitrary switches (schedule 10, 20, 35, 50 s)')
    for f, lab, r in results:
        if f.startswith('fig7') or f.startswith('fig9'):
            plot_run(r.rows, str(out / f'{f}.png'), f'{f}: {lab}')
    plot_sweep(focal, [r.summary['final_error'] for f, _, r in results if f == 'fig10a'],
               str(out / 'fig10a_focal.png'), 'true focal / assumed', 'Fig. 10(a)')
    plot_sweep(offs, [r.summary['final_error'] for f, _, r in results if f == 'fig10b'],
               str(out / 'fig10b_principal.png'), 'principal point error (px)', 'Fig. 10(b)')
    print(f'{"experiment":<14}{"run":<22}{"pos cm":>8}{"x cm":>8}{"z cm":>8}{"phi deg":>9}'
          f'{"conv":>6}')
    for f, lab, r in results:
        e = r.summary['final_error']
        print(f'{f:<14}{lab:<22}{e["position_m"] * 100:8.2f}{e["x_m"] * 100:8.2f}'
              f'{e["z_m"] * 100:8.2f}{e["phi_deg"]:9.3f}{str(r.summary["converged"]):>6}')
    print(f'figures in {out}')
    return 0


def cmd_sweep(args) -> int:
    """Robustness benchmark: N random starts, success rate and error distribution."""
    from .core.synthetic import SynthConfig
    cfgs = load_configs(args.params)
    rng = np.random.default_rng(args.seed)
    jobs = []
    for i in range(args.n):
        z = rng.uniform(-20.0, -3.0)
        x = rng.uniform(-0.35, 0.35) * abs(z)     # keep the target scene in view
        phi = rng.uniform(-20.0, 20.0)
        jobs.append(SynthConfig(start=Pose2D(x, z, math.radians(phi)), scene=args.scene,
                                noise_px=args.noise_px, seed=args.seed + i,
                                controller=cfgs['controller'], policy=cfgs['policy'],
                                estimator=cfgs['estimator']))
    t0 = time.time()
    results = []
    workers = max(1, min(args.workers, os.cpu_count() or 1))
    if workers > 1:
        import multiprocessing as mp
        one_blas_thread()  # the spawned workers inherit it before they import numpy
        with mp.get_context('spawn').Pool(workers) as pool:
            for i, r in enumerate(pool.imap(_run_one, jobs)):
                results.append(r.summary)
                progress(i + 1, len(jobs))
    else:
        for i, job in enumerate(jobs):
            results.append(_run_one(job).summary)
            progress(i + 1, len(jobs))
    ok = [success(s) for s in results]
    pos = np.array([s['final_error']['position_m'] for s in results])
    ph = np.array([s['final_error']['phi_deg'] for s in results])
    report = {
        'n': len(results), 'scene': args.scene, 'noise_px': args.noise_px,
        'success_rate': float(np.mean(ok)),
        'position_m': {q: float(np.percentile(pos, p)) for q, p in
                       (('p50', 50), ('p90', 90), ('p99', 99), ('max', 100))},
        'phi_deg': {q: float(np.percentile(ph, p)) for q, p in
                    (('p50', 50), ('p90', 90), ('p99', 99), ('max', 100))},
        'converged_rate': float(np.mean([s['converged'] for s in results])),
        'wall_s': time.time() - t0,
    }
    print(json.dumps(report, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps({'report': report, 'runs': results}, indent=1))
    return 0


def add_synth_args(p: argparse.ArgumentParser) -> None:
    p.add_argument('--start', nargs=3, type=float, metavar=('X', 'Z', 'PHI_DEG'),
                   default=list(PAPER_STARTS[0]))
    p.add_argument('--scene', choices=('general', 'planar', 'mixed'), default='mixed')
    p.add_argument('--controller', choices=tuple(CONTROLLERS), default='switching')
    p.add_argument('--policy', choices=('inliers', 'parallax', 'epipole_jump', 'schedule'))
    p.add_argument('--noise-px', type=float, default=0.0)
    p.add_argument('--focal-scale', type=float, default=1.0)
    p.add_argument('--principal-offset-px', type=float, default=0.0)
    p.add_argument('--rho', type=float, default=None)
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--duration', type=float, default=120.0)
    p.add_argument('--json')
    p.add_argument('--plot')
    p.add_argument('--params', help='ROS 2 params YAML (default: the package config)')


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='twoview-servo', description=__doc__)
    sub = ap.add_subparsers(dest='cmd', required=True)
    p = sub.add_parser('synth', help='synthetic closed loop (paper section 7.1)')
    add_synth_args(p)
    p.set_defaults(func=cmd_synth)
    p = sub.add_parser('paper', help="regenerate the paper's Figs. 3, 5, 7, 8, 9, 10")
    p.add_argument('--out', default='out/paper')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--params')
    p.set_defaults(func=cmd_paper)
    p = sub.add_parser('sweep', help='robustness benchmark over random starts')
    p.add_argument('--n', type=int, default=200)
    p.add_argument('--scene', choices=('general', 'planar', 'mixed'), default='mixed')
    p.add_argument('--noise-px', type=float, default=1.0)
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--workers', type=int, default=2)
    p.add_argument('--json')
    p.add_argument('--params')
    p.set_defaults(func=cmd_sweep)
    # subcommands that need ROS or the simulator live in tools/ and are optional here
    for mod in ('sim_run', 'bench', 'replay'):
        try:
            m = importlib.import_module(f'.tools.{mod}', __package__)
        except ImportError:
            continue
        if hasattr(m, 'add_parser'):
            m.add_parser(sub)
    return ap


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ValueError as exc:
        print(f'twoview-servo: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
