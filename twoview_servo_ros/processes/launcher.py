"""The node processes of one ``twoview-servo sim`` run: their command lines and their start.

The ``sim`` graph of ``graph.node_specs`` (p3dx_sim in lockstep, feature_matcher,
model_estimator, switching_controller), each node its own OS process, as sim.launch.py starts
it, with the run's own settings (scene, seed, start, clock, controller, give-up time) as
node-qualified overrides and the rig's params file between the package defaults and the
user's file. Kept apart from the evaluation (``experiments.evaluator``, ``sim_summary``) so
that what is started, and how, is one module beside ``graph`` that a test can read without
ROS; stopping the processes is ``graph.stop``.
"""
from __future__ import annotations

import argparse
import subprocess
from pathlib import Path
from typing import IO, Any, Mapping, Optional

from ..core import params as core_params
from . import graph

# --controller -> the policy the controller runs (None: the params file's switching policy)
CONTROLLERS = {'switching': None, 'epipolar': 'epipolar', 'homography': 'homography'}


def node_commands(args: argparse.Namespace, params_file: str,
                  rig_file: Optional[str] = None) -> dict[str, list[str]]:
    """The command line of each node process: the ``sim`` graph of ``graph.node_specs``, as
    sim.launch.py starts it, with this command's own settings.

    Overrides are node-qualified (``graph.command``). ``rig_file``: the rig's params
    (``sim.rigs.Rig.params_document``) between the package defaults and ``params_file``.
    """
    lockstep = getattr(args, 'clock', 'lockstep') == 'lockstep'
    profile = None
    if getattr(args, 'image_profile', None) is not None or rig_file is None:
        profile = getattr(args, 'image_profile', None) or 'clean'
    sim = graph.sim_settings(args.scene, int(args.seed), tuple(args.start), lockstep,
                             float(args.lockstep_timeout), profile)
    controller: dict[str, Any] = {'policy.name': policy_name(args.controller, params_file)}
    if getattr(args, 'give_up_s', None) is not None:
        controller['controller.give_up_s'] = float(args.give_up_s)
    files: list = core_params.overlay_files(params_file)  # the defaults, then the overlay
    if rig_file is not None:
        files.insert(1 if core_params.default_params_path() is not None else 0, rig_file)
    specs = graph.node_specs('sim', files, use_sim_time=True,
                             overrides={'sim_node': sim, 'controller_node': controller})
    return {graph.NODES[s.name]: s.command() for s in specs}


def write_rig_file(args: argparse.Namespace, log_dir: Path) -> str:
    """The rig's params file (belief and truth) in the run's log directory."""
    return graph.write_rig_params(getattr(args, 'rig', 'ideal'), log_dir)


def policy_name(controller: str, params_file: str) -> str:
    """--controller -> policy.name: one law alone, or the file's switching policy."""
    fixed = CONTROLLERS[controller]
    if fixed:
        return fixed
    name = controller_params(params_file).get('policy.name', 'inliers')
    return 'inliers' if name in ('epipolar', 'homography') else str(name)


def controller_params(params_file: str) -> dict:
    """What switching_controller reads: the package defaults, then ``params_file``."""
    return core_params.load_node_params('switching_controller',
                                        core_params.overlay_files(params_file))


def spawn_nodes(cmds: Mapping[str, list[str]], env: Mapping[str, str], log_dir: Path,
                procs: dict[str, subprocess.Popen], files: list[IO[Any]]) -> None:
    """Start each node process of ``cmds`` (``node_commands``) into ``procs``, its output in
    ``log_dir/<module>.log``. Each process is in ``procs`` as soon as it runs and each log in
    ``files``, so that a failure part way leaves the caller all it must stop and close."""
    for name, cmd in cmds.items():
        f = open(log_dir / f'{name}.log', 'w')
        files.append(f)
        procs[name] = graph.spawn(cmd, env, stdout=f)
