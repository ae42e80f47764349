"""The process graph: the package's node processes, and how a tool starts and stops them.

One table (:data:`NODES`) names each node, its module under ``twoview_servo_ros.nodes`` and
so its ``ros2 run`` executable (the same name as the node). ``setup.py`` takes its console
scripts from :func:`entry_points`; ``twoview-servo sim``, ``bench``, the recorder of
``replay`` and the tests start their processes with :func:`command`, :func:`child_env` and
:func:`spawn`, and stop them with :func:`stop`.

The same table makes the launch files (``launch/homing.launch.py``, ``launch/sim.launch.py``):
:func:`node_specs` is each graph's list of :class:`NodeSpec` (node, executable, params files in
order, node-qualified overrides, topic remaps), :func:`launch_specs` the same from the launch
arguments of :data:`LAUNCH_ARGUMENTS` (strings, as ``ros2 launch`` gives them). A launch file
turns each spec into a ``launch_ros`` Node; ``twoview-servo sim`` runs :meth:`NodeSpec.command`.

The module's top imports only the standard library: ``setup.py`` reads it with ``runpy``
before the package's dependencies are installed, and the launch files' logic is tested here
without the ``launch`` packages.
"""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Optional

#: ROS node name (also its executable) -> module under twoview_servo_ros.nodes
NODES: dict[str, str] = {
    'p3dx_sim': 'sim_node',
    'feature_matcher': 'matcher_node',
    'model_estimator': 'estimator_node',
    'switching_controller': 'controller_node',
    'bag_record': 'bag_record_node',
    'bag_play': 'bag_play_node',
}
#: module -> ROS node name
NODE_OF_MODULE: dict[str, str] = {mod: name for name, mod in NODES.items()}

#: the servo's three nodes, images in, cmd_vel out, in data-flow order (modules)
SERVO_CHAIN = ('matcher_node', 'estimator_node', 'controller_node')
#: the closed loop of ``twoview-servo sim``: the simulator and the servo chain
CLOSED_LOOP = ('sim_node',) + SERVO_CHAIN

#: the node graphs a launch file starts (modules, in data-flow order)
GRAPHS: dict[str, tuple[str, ...]] = {'homing': SERVO_CHAIN, 'sim': CLOSED_LOOP}

#: helper executables that are not nodes of the graph: name -> module. ``sim_teach``: the
#: teach step of sim.launch.py (target pose, capture, start pose, start), then it exits.
HELPERS: dict[str, str] = {'sim_teach': 'twoview_servo_ros.processes.sim_teach'}

#: every topic name a launch argument renames -> the modules that publish or subscribe it. A
#: remap goes to each of them (a remap rule matches a whole name, so the image_transport twin
#: ``<image>/compressed`` is renamed with its base). Pinned against the nodes' sources by test.
TOPIC_USERS: dict[str, tuple[str, ...]] = {
    'camera/image_raw': ('sim_node', 'matcher_node', 'estimator_node'),  # estimator: debug view
    'camera/image_raw/compressed': ('matcher_node', 'estimator_node'),
    'camera/camera_info': ('sim_node', 'estimator_node', 'controller_node'),
    'cmd_vel': ('sim_node', 'controller_node'),
}
#: launch argument -> the topic name it sets
TOPIC_ARGUMENTS: dict[str, str] = {'image': 'camera/image_raw',
                                   'camera_info': 'camera/camera_info', 'cmd_vel': 'cmd_vel'}

#: wall seconds the simulator waits for a cmd_vel in lockstep (``twoview-servo sim``'s default)
LOCKSTEP_TIMEOUT_S = 5.0

PACKAGE_ROOT = Path(__file__).resolve().parents[2]


def entry_points() -> list[str]:
    """``console_scripts`` of setup.py: one executable per node, named as the node, then the
    :data:`HELPERS`."""
    return ([f'{name} = twoview_servo_ros.nodes.{mod}:main' for name, mod in NODES.items()]
            + [f'{name} = {mod}:main' for name, mod in HELPERS.items()])


def _ros_value(value: Any) -> str:
    """A parameter value as a ``-p name:=value`` YAML scalar (booleans lower case)."""
    return ('true' if value else 'false') if isinstance(value, bool) else str(value)


@dataclass
class NodeSpec:
    """One process of a graph, as both ``twoview-servo`` and a launch file start it.

    ``overrides`` are node-qualified (they beat the params files' node sections);
    ``remaps`` are ``(from, to)`` topic names; ``arguments`` come before ``--ros-args``.
    """

    name: str  # the ROS node name, also its executable (ros2 run twoview_servo_ros <name>)
    module: str  # python -m <module>
    params_files: tuple[str, ...] = ()
    overrides: dict[str, Any] = field(default_factory=dict)
    remaps: tuple[tuple[str, str], ...] = ()
    arguments: tuple[str, ...] = ()

    @property
    def executable(self) -> str:
        return self.name

    def command(self, log_level: Optional[str] = None) -> list[str]:
        """The process's command line with this interpreter (``python -m <module>``)."""
        cmd = [sys.executable, '-m', self.module, *self.arguments, '--ros-args']
        if log_level:
            cmd += ['--log-level', log_level]
        for path in self.params_files:
            cmd += ['--params-file', str(path)]
        for k, v in self.overrides.items():
            cmd += ['-p', f'{self.name}:{k}:={_ros_value(v)}']
        for src, dst in self.remaps:
            if src != dst:  # a no-op rule is left out
                cmd += ['-r', f'{src}:={dst}']
        return cmd


def remaps(module: str, topics: Optional[Mapping[str, str]] = None
           ) -> tuple[tuple[str, str], ...]:
    """The topic remaps of ``module``: every name of :data:`TOPIC_USERS` it uses, to the
    name ``topics`` gives it (keys of :data:`TOPIC_ARGUMENTS`; the default otherwise)."""
    topics = dict(topics or {})
    unknown = set(topics) - set(TOPIC_ARGUMENTS)
    if unknown:
        raise KeyError(f'not a topic argument: {sorted(unknown)}')
    to = {name: topics.get(arg, name) or name for arg, name in TOPIC_ARGUMENTS.items()}
    to['camera/image_raw/compressed'] = to['camera/image_raw'] + '/compressed'
    return tuple((name, to[name]) for name, users in TOPIC_USERS.items() if module in users)


def node_specs(graph: str, params_files: Iterable[os.PathLike | str] = (), *,
               use_sim_time: bool = False, topics: Optional[Mapping[str, str]] = None,
               overrides: Optional[Mapping[str, Mapping[str, Any]]] = None) -> list[NodeSpec]:
    """The node processes of ``graph`` (:data:`GRAPHS`), in data-flow order.

    ``params_files`` load in order (the package defaults first: ``core.params.overlay_files``);
    ``use_sim_time`` goes to the servo chain (the simulator makes the clock, on its own
    time); ``topics``: see :func:`remaps`; ``overrides``: module -> {parameter: value}.
    """
    files = tuple(str(p) for p in params_files)
    overrides = overrides or {}
    unknown = set(overrides) - set(GRAPHS[graph])
    if unknown:
        raise KeyError(f'not a node of the {graph} graph: {sorted(unknown)}')
    specs = []
    for mod in GRAPHS[graph]:
        sets: dict[str, Any] = {'use_sim_time': bool(use_sim_time)} if mod in SERVO_CHAIN else {}
        sets.update(overrides.get(mod, {}))
        specs.append(NodeSpec(NODE_OF_MODULE[mod], f'twoview_servo_ros.nodes.{mod}', files,
                              sets, remaps(mod, topics)))
    return specs


def sim_settings(scene: str = 'mixed', seed: int = 0,
                 start: tuple[float, float, float] = (1.0, -3.0, 0.0), lockstep: bool = False,
                 lockstep_timeout_s: float = LOCKSTEP_TIMEOUT_S,
                 image_profile: Optional[str] = None) -> dict[str, Any]:
    """The simulator's overrides: the scene, the start pose (paper frame, m, m, deg), the
    clock; ``image_profile`` None leaves it to the params files (a rig's)."""
    x, z, phi = (float(v) for v in start)
    sets: dict[str, Any] = {'lockstep': bool(lockstep),
                            'lockstep_timeout_s': float(lockstep_timeout_s),
                            'scene': str(scene), 'seed': int(seed), 'start_x': x,
                            'start_z': z, 'start_phi_deg': phi}
    if image_profile is not None:
        sets['image_profile'] = str(image_profile)
    return sets


def write_rig_params(rig: str, directory: Optional[os.PathLike | str] = None) -> str:
    """The params file of ``rig`` (a name of ``sim.rigs.RIG_NAMES`` or a rig YAML file): what
    the nodes believe (``/**``) and the simulator's truth (``/p3dx_sim``), written to
    ``directory/rig_params.yaml`` (a new temporary file without one). ValueError: a bad rig."""
    import yaml

    from ..sim.rigs import load_rig
    text = yaml.safe_dump(load_rig(rig).params_document(), sort_keys=False)
    if directory is not None:
        path = Path(directory) / 'rig_params.yaml'
        path.write_text(text)
        return str(path)
    with tempfile.NamedTemporaryFile('w', prefix='twoview_servo_rig_', suffix='.yaml',
                                     delete=False) as f:
        f.write(text)
    return f.name


# ----------------------------------------------------------------------------------------------
# Launch files


@dataclass(frozen=True)
class LaunchArgument:
    """One ``DeclareLaunchArgument`` of a launch file (``choices``: the values it takes)."""

    name: str
    default: str
    description: str
    choices: tuple[str, ...] = ()


_BOOL = ('true', 'false')
_COMMON = (
    LaunchArgument('params_file', '', 'ROS 2 params YAML laid over the package defaults '
                   '(config/twoview_servo.yaml); it holds only what it changes'),
    LaunchArgument('one_host_dds', 'true', 'give the nodes the one-host Fast DDS profile '
                   '(config/fastdds_one_host.xml: shared memory for images, UDP on loopback '
                   'only) unless FASTRTPS_DEFAULT_PROFILES_FILE or FASTDDS_DEFAULT_PROFILES_FILE '
                   'is set (empty: opted out) or another RMW is chosen; false for nodes on '
                   'several machines', _BOOL),
    LaunchArgument('log_level', 'info', 'the nodes\' log level',
                   ('debug', 'info', 'warn', 'error', 'fatal')),
)
_TOPICS = (
    LaunchArgument('image', TOPIC_ARGUMENTS['image'], 'the camera image topic (sensor_msgs/'
                   'Image); its image_transport twin <image>/compressed is renamed with it'),
    LaunchArgument('camera_info', TOPIC_ARGUMENTS['camera_info'],
                   'the camera_info topic (intrinsics and lens of the estimator and controller)'),
    LaunchArgument('cmd_vel', TOPIC_ARGUMENTS['cmd_vel'], 'the velocity command topic'),
)
#: the arguments of each launch file (launch/<graph>.launch.py)
LAUNCH_ARGUMENTS: dict[str, tuple[LaunchArgument, ...]] = {
    'homing': _TOPICS + (
        LaunchArgument('use_stamped', '', "cmd_vel as TwistStamped (true) or Twist (false); "
                       "empty: the params file's (false)", ('',) + _BOOL),
        LaunchArgument('image_transport', '', "raw (sensor_msgs/Image) or compressed "
                       "(sensor_msgs/CompressedImage on <image>/compressed) for the matcher "
                       "and the debug view; empty: the params file's (raw)",
                       ('', 'raw', 'compressed')),
        LaunchArgument('use_sim_time', 'false', 'the nodes on /clock (a bag played with '
                       '--clock, a simulator)', _BOOL),
    ) + _COMMON,
    'sim': (
        LaunchArgument('scene', 'mixed', 'the simulated world (photo: the mixed layout with '
                       'photographs)', ('planar', 'general', 'mixed', 'photo')),
        LaunchArgument('seed', '0', 'the scene seed'),
        LaunchArgument('start', '1.0 -3.0 0.0', "the start pose 'X Z PHI_DEG' (paper frame: "
                       'm lateral, m along the target axis, deg; target at 0 0 0)'),
        LaunchArgument('rig', 'ideal', 'the simulated robot: ideal, typical, harsh, paper or a '
                       'rig YAML file (camera mount, lens, rate and delay, base); the nodes '
                       'believe it, params_file overrides it'),
        LaunchArgument('teach', 'true', 'teach by showing, then home: the robot is put at the '
                       'target pose, the target image captured, the robot put at the start and '
                       'the servo started (false: call the services yourself)', _BOOL),
        LaunchArgument('teach_timeout', '60.0', 'wall seconds for the nodes to come up and the '
                       'teach step to finish'),
        LaunchArgument('lockstep', 'false', 'false: the simulator runs on the wall clock '
                       "(compute is delay, as on a robot); true: it waits for each frame's "
                       'command (repeatable runs)', _BOOL),
        LaunchArgument('use_sim_time', 'true', "the servo nodes on the simulator's /clock",
                       _BOOL),
    ) + _TOPICS + _COMMON,
}


def parse_bool(name: str, text: str) -> bool:
    """A launch argument's ``true`` / ``false`` (any case, or 1 / 0); ValueError names it."""
    t = str(text).strip().lower()
    if t in ('true', '1'):
        return True
    if t in ('false', '0'):
        return False
    raise ValueError(f'{name}:={text!r}: true or false')


def parse_start(text: str) -> tuple[float, float, float]:
    """``start:='X Z PHI_DEG'`` (spaces or commas); ValueError says what it wants."""
    parts = str(text).replace(',', ' ').split()
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        vals = ()
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"start:={text!r}: three numbers 'X Z PHI_DEG'")
    return vals  # type: ignore[return-value]


def launch_values(graph: str, given: Mapping[str, str]) -> dict[str, str]:
    """Every argument of ``graph``'s launch file: ``given`` over the defaults; KeyError names
    an unknown one, ValueError a value outside its choices."""
    args = {a.name: a for a in LAUNCH_ARGUMENTS[graph]}
    unknown = set(given) - set(args)
    if unknown:
        raise KeyError(f'not an argument of {graph}.launch.py: {sorted(unknown)}')
    values = {name: str(given.get(name, a.default)) for name, a in args.items()}
    for name, a in args.items():
        if a.choices and values[name] not in a.choices \
                and values[name].lower() not in a.choices:
            raise ValueError(f'{name}:={values[name]!r}: one of {list(a.choices)}')
    return values


def launch_specs(graph: str, given: Mapping[str, str],
                 workdir: Optional[os.PathLike | str] = None) -> list[NodeSpec]:
    """The processes of ``launch/<graph>.launch.py`` from its arguments' values (strings).

    The params files, in order: the package defaults, the rig's (sim: :func:`write_rig_params`
    into ``workdir``, a temporary file without one), ``params_file``. The sim graph ends with
    the ``sim_teach`` helper when ``teach`` is true.
    """
    from ..core.params import default_params_path, overlay_files
    v = launch_values(graph, given)
    if v['params_file'] and not Path(v['params_file']).is_file():
        raise ValueError(f"params_file:={v['params_file']!r}: no such file")
    files: list = overlay_files(v['params_file'] or None)  # the defaults, then the overlay
    topics = {arg: v[arg] for arg in TOPIC_ARGUMENTS}
    use_sim_time = parse_bool('use_sim_time', v['use_sim_time'])
    overrides: dict[str, dict[str, Any]] = {}
    if graph == 'homing':
        if v['use_stamped']:
            overrides['controller_node'] = {'use_stamped': parse_bool('use_stamped',
                                                                      v['use_stamped'])}
        if v['image_transport']:
            overrides['matcher_node'] = {'image_transport': v['image_transport']}
            overrides['estimator_node'] = {'image_transport': v['image_transport']}
    elif graph == 'sim':
        try:
            seed = int(v['seed'])
        except ValueError:
            raise ValueError(f"seed:={v['seed']!r}: an integer") from None
        overrides['sim_node'] = sim_settings(v['scene'], seed, parse_start(v['start']),
                                             parse_bool('lockstep', v['lockstep']))
        files.insert(1 if default_params_path() is not None else 0,  # under params_file
                     write_rig_params(v['rig'], workdir))
    specs = node_specs(graph, files, use_sim_time=use_sim_time, topics=topics,
                       overrides=overrides)
    if graph == 'sim' and parse_bool('teach', v['teach']):
        try:
            timeout = float(v['teach_timeout'])
        except ValueError:
            raise ValueError(f"teach_timeout:={v['teach_timeout']!r}: seconds") from None
        specs.append(NodeSpec('sim_teach', HELPERS['sim_teach'],
                              arguments=('--timeout', f'{timeout:g}')))
    return specs


def dds_environment(env: Mapping[str, str], one_host: bool = True) -> dict[str, str]:
    """The variables a launch file sets for its nodes: the one-host Fast DDS profile
    (``dds.apply_one_host_profile``) unless ``env`` already chose one, or another RMW."""
    if not one_host:
        return {}
    from .dds import apply_one_host_profile
    probe = dict(env)
    apply_one_host_profile(probe)
    return {k: v for k, v in probe.items() if env.get(k) != v}


def command(module: str, params_files: Iterable[os.PathLike | str] = (),
            overrides: Optional[Mapping[str, Any]] = None, log_level: Optional[str] = None,
            ) -> list[str]:
    """The command line of one node process (``module`` of :data:`NODE_OF_MODULE`).

    ``params_files`` load in order (a later one beats an earlier one). ``overrides`` are
    node-qualified (``-p node:name:=value``): rclpy lets a params file's node section beat a
    plain ``-p`` (a ``/**`` value), whatever the order on the line.
    """
    node = NODE_OF_MODULE[module]  # KeyError: not a node of this package
    return NodeSpec(node, f'twoview_servo_ros.nodes.{module}',
                    tuple(str(p) for p in params_files),
                    dict(overrides or {})).command(log_level)


def child_env(domain_id: Optional[int] = None, one_host: bool = True,
              localhost: bool = False) -> dict[str, str]:
    """The environment of a node process: this checkout first on ``PYTHONPATH``, unbuffered
    output, localhost discovery unless the caller's environment chose another range.

    - ``domain_id``: its ``ROS_DOMAIN_ID`` (default: this process's);
    - ``one_host``: the one-host Fast DDS profile (shared memory large enough for an image,
      ``dds.apply_one_host_profile``), which this process takes too, before its own first
      participant (tools that talk to their children over DDS);
    - ``localhost``: force ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (the tests).
    """
    if one_host:
        from .dds import apply_one_host_profile
        apply_one_host_profile(os.environ)
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(int(domain_id))
    if localhost:
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    else:
        env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(PACKAGE_ROOT),
                                                      env.get('PYTHONPATH', '')]))
    return env


def spawn(cmd: list[str], env: Mapping[str, str], stdout: Any = subprocess.DEVNULL,
          stderr: Any = subprocess.STDOUT, **popen: Any) -> subprocess.Popen:
    """Start one process, registered with ``stopping`` (a second Ctrl-C SIGKILLs it)."""
    from . import stopping
    return stopping.register(subprocess.Popen(cmd, env=dict(env), stdout=stdout,
                                              stderr=stderr, **popen))


def stop(procs: Mapping[str, subprocess.Popen], grace_s: float = 5.0,
         settle_s: float = 0.0) -> dict[str, int]:
    """SIGINT every child, wait up to ``grace_s``, then SIGKILL the rest; their exit codes.

    ``settle_s``: first let the children exit on their own for up to that long (after a
    terminal's Ctrl-C they got the SIGINT already; a second one could land in the
    interpreter's teardown and kill the process by the signal).
    """
    from . import stopping
    settle_end = time.monotonic() + settle_s
    for p in procs.values():
        try:
            p.wait(timeout=max(settle_end - time.monotonic(), 0.0) if settle_s > 0 else 0.0)
        except subprocess.TimeoutExpired:
            pass
    for p in procs.values():
        if p.poll() is None:
            try:
                p.send_signal(signal.SIGINT)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + grace_s
    codes = {}
    for name, p in procs.items():
        try:
            codes[name] = p.wait(timeout=max(deadline - time.monotonic(), 0.1))
        except subprocess.TimeoutExpired:
            p.kill()
            codes[name] = p.wait()
        stopping.unregister(p)
    return codes
