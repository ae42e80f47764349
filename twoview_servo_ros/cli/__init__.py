"""`twoview-servo`: experiments outside ROS (synth, paper, sweep) and the simulator loop."""
from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import logging
import math
import os
import sys
import time
from pathlib import Path
from typing import Callable, Optional, Sequence

from .. import one_blas_thread

# Before numpy: the runs of synth, paper and an in-process sweep are small-matrix work, and
# a BLAS thread pool made one synthetic run cost 8x the CPU of a sweep worker's.
one_blas_thread()

import numpy as np  # noqa: E402

from . import types as T  # noqa: E402
from ..processes import engines, stopping  # noqa: E402
from . import report, settings  # noqa: E402
from ..core.frames import Pose2D  # noqa: E402
from ..core.metrics import success  # noqa: E402
from ..core.outcome import (EXIT_BAD_INPUT, EXIT_CODES_HELP, EXIT_INTERRUPTED,  # noqa: E402
                            exit_code)
from ..core.params import RANGES, default_params_path, node_configs  # noqa: E402

log = logging.getLogger('twoview_servo_ros.cli')  # also when run as __main__

PAPER_STARTS = ((-2.0, -10.0, -20.0), (-8.0, -20.0, -10.0), (5.0, -15.0, 5.0))
REAL_START = (1.0, -3.0, 0.0)
CONTROLLERS = {'switching': None, 'epipolar': 'epipolar', 'homography': 'homography'}


def load_configs(path: Optional[str]) -> dict:
    """The section configs of the package defaults with ``path`` (an overlay) on top.

    Strict: an unknown section, node or key, or a wrong type, is a ``ParamsError`` (a
    ValueError: exit 2) naming it and the nearest valid name. ``'limits'`` holds the robot's
    velocity limits (``limits.*`` of switching_controller), so they bind in synth and sweep
    as in the nodes.
    """
    configs, limits = node_configs(path)
    return {**configs, 'limits': limits}


def with_give_up(args, controller):
    """``--give-up-s`` over the params file's ``controller.give_up_s``."""
    if getattr(args, 'give_up_s', None) is None:
        return controller
    return dataclasses.replace(controller, give_up_s=args.give_up_s)


def synth_config(args, configs: dict, **over):
    from ..core.synthetic import SynthConfig
    policy = configs['policy']
    name = CONTROLLERS[args.controller]
    if name:
        policy = dataclasses.replace(policy, name=name)
    elif getattr(args, 'policy', None):
        policy = dataclasses.replace(policy, name=args.policy)
    controller = with_give_up(args, configs['controller'])
    if getattr(args, 'rho', None) is not None:
        controller = dataclasses.replace(controller, rho=args.rho)
    kw = dict(start=Pose2D(args.start[0], args.start[1], math.radians(args.start[2])),
              scene=args.scene, noise_px=args.noise_px, seed=args.seed,
              duration=args.duration, focal_scale=args.focal_scale,
              principal_offset_px=args.principal_offset_px, controller=controller,
              policy=policy, estimator=configs['estimator'], limits=configs['limits'])
    kw.update(over)
    return SynthConfig(**kw)


def cmd_synth(args) -> int:
    from ..core.synthetic import run_synthetic
    from ..experiments.plots import plot_run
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
          f"duration {s['duration_s']:.1f} s; end {s['end_reason']}")
    return exit_code(s['end_reason'])


def _run_one(job) -> dict:
    """One synthetic run's summary, with its ``end_reason`` (a sweep worker)."""
    from ..core.synthetic import run_synthetic
    return run_synthetic(job).summary


def cmd_paper(args) -> int:
    """Figs. 3, 5, 7, 8, 9, 10 of the paper from the synthetic loop, with a table."""
    from ..core.synthetic import SynthConfig, run_synthetic
    from ..experiments.plots import plot_overlay, plot_run, plot_sweep
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfgs = load_configs(args.params)
    base = dict(controller=cfgs['controller'], estimator=cfgs['estimator'], seed=args.seed,
                limits=cfgs['limits'])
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
    with report.bar(len(jobs), 'paper', quiet=args.quiet) as pb:
        for fig, label, cfg in jobs:
            pb.set_postfix_str(f'{fig} {label}')
            results.append((fig, label, run_synthetic(cfg)))
            pb.update()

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
    engine = sweep_engine(args)  # a missing extra: exit 2 before anything runs
    if args.world == 'sim':
        return cmd_sweep_sim(args)
    from ..core.synthetic import SCENES
    if args.scene not in SCENES:
        raise ValueError(f'--scene {args.scene} is a rendered world only: add --world sim '
                         f'(the synthetic worlds are {", ".join(SCENES)})')
    if args.image_profile is not None:
        raise ValueError('--image-profile degrades rendered images: add --world sim '
                         '(the synthetic world has --noise-px)')
    if args.front != 'ours':
        raise ValueError('--front compares matchers on rendered images: add --world sim')
    if args.rig is not None or args.belief_error:
        raise ValueError('--rig and --belief-error describe a simulated robot: add --world sim')
    jobs = synth_sweep_jobs(args, load_configs(args.params))
    t0 = time.time()
    results: dict[int, dict] = {}
    pb = report.bar(len(jobs), 'sweep', quiet=args.quiet)

    def done(i: int, summary: dict) -> None:
        results[i] = summary
        pb.update()
        pb.set_postfix(success=f'{sum(map(success, results.values()))}/{len(results)}')

    interrupted = False
    try:
        engines.run(_run_one, jobs, engine, done)
    except KeyboardInterrupt:  # the engine stopped its workers; keep the runs done
        interrupted = True
    finally:
        pb.close()
    return _sweep_output(args, [results[i] for i in sorted(results)], len(jobs), t0,
                         interrupted, world='synthetic', noise_px=args.noise_px)


def sweep_engine(args) -> engines.Engine:
    """``--engine``, ``--workers`` (at most the cores here, unless on a remote cluster) and
    ``--scheduler``; checked, so a missing extra is exit 2 before anything runs."""
    scheduler = getattr(args, 'scheduler', None)
    workers = args.workers if scheduler else max(1, min(args.workers, os.cpu_count() or 1))
    engine = engines.Engine(getattr(args, 'engine', 'local'), workers, scheduler)
    engines.check(engine)
    return engine


def synth_sweep_jobs(args, cfgs: dict) -> list:
    """The synthetic sweep's runs: ``args.n`` random starts from ``args.seed``."""
    from ..core.synthetic import SynthConfig
    rng = np.random.default_rng(args.seed)
    jobs = []
    for i in range(args.n):
        z = rng.uniform(-20.0, -3.0)
        x = rng.uniform(-0.35, 0.35) * abs(z)     # keep the target scene in view
        phi = rng.uniform(-20.0, 20.0)
        jobs.append(SynthConfig(start=Pose2D(x, z, math.radians(phi)), scene=args.scene,
                                noise_px=args.noise_px, seed=args.seed + i,
                                controller=with_give_up(args, cfgs['controller']),
                                policy=cfgs['policy'], estimator=cfgs['estimator'],
                                limits=cfgs['limits']))
    return jobs


def _sweep_output(args, runs: list[dict], n_planned: int, t0: float, interrupted: bool,
                  **info) -> int:
    """The report on stdout and in ``--json`` (``{"report", "runs"}``), the success map."""
    from ..experiments import sweep as sweep_sim
    rep = sweep_sim.report(runs, scene=args.scene, seed=args.seed, n_planned=n_planned,
                           **info)
    rep['wall_s'] = time.time() - t0
    if interrupted:
        rep['end_reason'] = 'interrupted'
        log.warning(f'interrupted after {len(runs)} of {n_planned} runs')
    print(json.dumps(rep, indent=2))
    if args.json:
        out = {'report': rep, 'runs': runs}
        if interrupted:
            out['end_reason'] = 'interrupted'
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=1))
    if getattr(args, 'plot', None) and runs:
        Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
        extras = [f'{info[k]} {k.replace("_", " ")}' for k in ('image_profile', 'front', 'rig')
                  if info.get(k) not in (None, 'clean', 'ours', 'ideal')]
        sweep_sim.plot_success_map(runs, args.plot, ', '.join(
            [f'{info.get("world")} sweep', f'{args.scene} scene', *extras,
             f'seed {args.seed}']))
    return EXIT_INTERRUPTED if interrupted else 0


def cmd_sweep_sim(args) -> int:
    """The rendered sweep (experiments/sweep.py): in-process lockstep loops in the world."""
    from ..experiments import sweep as sweep_sim
    from ..sim.rigs import load_rig
    rig = args.rig or 'ideal'
    belief = dict(args.belief_error) or None
    # bad parameters or a belief error on no believed value: exit 2 before any run
    node_configs(args.params, load_rig(rig).belief(belief))
    p = args.params or default_params_path()
    jobs = sweep_sim.jobs_for(args.n, args.seed, args.scene, args.params, args.give_up_s,
                              image_profile=args.image_profile, front=args.front, rig=rig,
                              belief_error=belief)
    profile = jobs[0].profile if jobs else (args.image_profile or 'clean')
    t0 = time.time()
    runs: list[dict] = []
    pb = report.bar(len(jobs), 'rendered sweep', quiet=args.quiet)

    def done(i: int, summary: dict) -> None:
        runs.append(summary)
        pb.update()
        pb.set_postfix(success=f'{sum(success(r) for r in runs)}/{len(runs)}')
        log.info(f"run {i}: start {tuple(round(v, 2) for v in summary['start'].values())} "
                 f"-> {100 * summary['final_error']['position_m']:.1f} cm, "
                 f"{summary['final_error']['phi_deg']:.2f} deg, {summary['end_reason']}")

    interrupted = False
    try:
        sweep_sim.run_sweep(jobs, sweep_engine(args), done)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        pb.close()
    runs.sort(key=lambda r: r['index'])
    return _sweep_output(args, runs, len(jobs), t0, interrupted, world='sim',
                         params_file=str(p),
                         through=('in-process pipeline (lockstep)' if jobs and
                                  jobs[0].delays.is_zero else
                                  'in-process pipeline (latency model)'),
                         image_profile=profile, front=args.front, rig=rig,
                         belief_error=belief or {})


def add_synth_args(p: argparse.ArgumentParser) -> None:
    p.add_argument('--start', nargs=3, type=T.finite_float, metavar=('X', 'Z', 'PHI_DEG'),
                   default=list(PAPER_STARTS[0]),
                   help='start pose, paper frame (m, m, deg; default -2 -10 -20)')
    p.add_argument('--scene', choices=('general', 'planar', 'mixed'), default='mixed',
                   help='the synthetic points: a general scene, a plane, or both (default '
                   'mixed)')
    p.add_argument('--controller', choices=tuple(CONTROLLERS), default='switching',
                   help='switching (the params file policy, or --policy), or one law alone')
    p.add_argument('--policy', choices=('inliers', 'parallax', 'epipole_jump', 'schedule'),
                   help='with --controller switching: the switching rule (default: the '
                   "params file's policy.name)")
    p.add_argument('--noise-px', type=T.non_negative_float, default=0.0,
                   help='Gaussian image noise, standard deviation in pixels (default 0)')
    p.add_argument('--focal-scale', type=T.positive_float, default=1.0,
                   help='true focal length over the one the controller assumes (default 1)')
    p.add_argument('--principal-offset-px', type=T.finite_float, default=0.0,
                   help="error of the assumed principal point's x, in pixels (default 0)")
    p.add_argument('--rho', type=T.number(*RANGES['controller.rho']), default=None,
                   help="the controller's rho (default: controller.rho of the params file)")
    p.add_argument('--seed', type=T.seed, default=0, help='seed of the scene and the noise')
    p.add_argument('--duration', type=T.positive_float, default=120.0,
                   help='simulated seconds (default 120; the run ends at convergence)')
    p.add_argument('--json', help='write the summary here')
    p.add_argument('--plot', help='write the PNG plot here')
    p.add_argument('--params', type=T.existing_path,
                   help='ROS 2 params YAML (default: the package config)')
    add_give_up_arg(p)


def add_give_up_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument('--give-up-s', type=T.positive_float, default=None,
                   help='servo seconds without a valid model after which a run ends as '
                   'no_model (none yet) or target_lost (default: controller.give_up_s of the '
                   'params file)')


def add_report_args(p: argparse.ArgumentParser) -> None:
    """``-v`` / ``-q`` on a subcommand (kept if the subcommand declares them itself)."""
    have = p._option_string_actions
    if '--verbose' not in have and '-v' not in have:
        p.add_argument('-v', '--verbose', action='count', default=0,
                       help='debug messages too')
    if '--quiet' not in have:
        p.add_argument('-q', '--quiet', action='store_true',
                       help='warnings and errors only, no progress bar')
    if p.epilog is None:
        p.epilog = EXIT_CODES_HELP + '; Ctrl-C once stops cleanly, twice at once'


def build_parser() -> argparse.ArgumentParser:
    ap = T.add_epilog(argparse.ArgumentParser(prog='twoview-servo', description=__doc__))
    sub = ap.add_subparsers(dest='cmd', required=True)
    p = T.add_epilog(sub.add_parser('synth', help='synthetic closed loop (paper section 7.1)'))
    add_synth_args(p)
    p.set_defaults(func=cmd_synth)
    p = T.add_epilog(sub.add_parser('paper',
                                    help="regenerate the paper's Figs. 3, 5, 7, 8, 9, 10"))
    p.add_argument('--out', default='out/paper',
                   help='directory of the figures (default out/paper)')
    p.add_argument('--seed', type=T.seed, default=0, help='seed of the noise')
    p.add_argument('--params', type=T.existing_path,
                   help='ROS 2 params YAML (default: the package config)')
    p.set_defaults(func=cmd_paper)
    p = T.add_epilog(sub.add_parser('sweep', help='robustness benchmark over random starts'))
    p.add_argument('--n', type=T.positive_int, default=200,
                   help='number of random starts (default 200)')
    p.add_argument('--scene', choices=T.RENDERED_SCENES, default='mixed',
                   help='the world (photo: the rendered mixed layout with photographs, '
                   '--world sim only)')
    p.add_argument('--noise-px', type=T.non_negative_float, default=1.0,
                   help='--world synthetic: image noise, standard deviation in pixels '
                   '(default 1)')
    p.add_argument('--seed', type=T.seed, default=0,
                   help='seed of the starts (run i has seed + i)')
    p.add_argument('--workers', type=T.positive_int, default=2,
                   help='worker processes (local pool or Dask LocalCluster)')
    p.add_argument('--engine', choices=engines.ENGINES, default='local',
                   help='local: this process or a process pool (default); dask: a Dask '
                   "cluster (the 'dask' extra)")
    p.add_argument('--scheduler', metavar='ADDRESS',
                   help='with --engine dask: the scheduler of an existing cluster (e.g. '
                   'tcp://10.0.0.5:8786); default: a LocalCluster of --workers processes')
    p.add_argument('--world', choices=('synthetic', 'sim'), default='synthetic',
                   help='synthetic points (paper section 7.1) or the rendered PyBullet world')
    p.add_argument('--json', help='write the report and every run here')
    p.add_argument('--plot', help='the success map (PNG)')
    p.add_argument('--image-profile', choices=T.IMAGE_PROFILES, default=None,
                   help='--world sim: camera realism of the rendered frames (default clean; '
                   'sim.image_profiles: noise, blur, JPEG, a lighting change between the '
                   'target capture and homing)')
    p.add_argument('--front', choices=T.FRONTS, default='ours',
                   help="--world sim: the matcher and estimator before the servo (default "
                   "ours; tutorial and strong: bench's baselines, for a closed-loop "
                   "comparison on the same starts)")
    p.add_argument('--rig', type=T.rig, default=None,
                   help='--world sim: the simulated robot (sim.rigs: ideal, typical, harsh, '
                   'paper, or a rig YAML file): camera mount, lens, rate, latency, base lag '
                   'and slip, image profile; the nodes believe it. Default ideal. '
                   '--image-profile and --params override what it sets')
    p.add_argument('--belief-error', type=T.belief_error, action='append', default=[],
                   metavar='KEY=DELTA',
                   help='--world sim: the nodes believe the rig off by DELTA in KEY '
                   '(mount.pitch_deg, mount.forward_m, ...; repeatable): a calibration error '
                   'on purpose')
    p.add_argument('--params', type=T.existing_path,
                   help='ROS 2 params YAML (default: the package config)')
    add_give_up_arg(p)
    p.set_defaults(func=cmd_sweep)
    # subcommands that need ROS or the simulator live in experiments/ and are optional here
    for mod in ('sim_run', 'bench', 'replay', 'plot_bag', 'video'):
        try:
            m = importlib.import_module(f'..experiments.{mod}', __package__)
        except ImportError:
            continue
        if hasattr(m, 'add_parser'):
            m.add_parser(sub)
    for p in sub.choices.values():
        add_report_args(p)
        settings.add_set_arg(p)  # every subcommand with --params
    return ap


def write_interrupted(path: str, args: argparse.Namespace) -> None:
    """The JSON of a command stopped before it wrote its own: what ran, and why it ended."""
    out: dict = {'end_reason': 'interrupted', 'command': getattr(args, 'cmd', None)}
    out.update(stopping.partial())
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(out, indent=1, default=str))


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    report.setup_logging(getattr(args, 'verbose', 0), getattr(args, 'quiet', False))
    stopping.reset()
    previous = stopping.install()
    remove_overlay: Optional[Callable[[], None]] = None  # the --set file's cleanup
    try:
        remove_overlay = settings.overlay(args)  # --set: a bad params file is exit 2 here
        rc = int(args.func(args) or 0)
        if rc == EXIT_INTERRUPTED:
            stopping.exit_message()
        return rc
    except ValueError as exc:
        print(f'twoview-servo: error: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        written = getattr(args, 'json', None)
        if written:  # the commands that keep a partial run write it themselves
            try:
                write_interrupted(written, args)
            except OSError as exc:
                log.error(f'could not write {written}: {exc}')
        stopping.exit_message()
        return EXIT_INTERRUPTED
    finally:
        stopping.restore(previous)  # cli.main called in-process (tests) leaves no trace
        if remove_overlay is not None:
            remove_overlay()
