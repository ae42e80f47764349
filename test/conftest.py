"""Shared fixtures and the markers of the test suite.

Markers, written on the tests themselves (``@pytest.mark.slow`` on a test, or a module's
``pytestmark``), so that a test keeps its markers when it is renamed or moved:

- ``ros``: starts DDS participants (an rclpy Context in the process, or node processes);
- ``sim``: renders with PyBullet or runs the simulator loop;
- ``slow``: a closed loop or a property sweep that takes many seconds;
- ``fast``: none of these, given here to every other test (written on a test, it changes
  nothing; written beside one of the others, collection fails): the core and unit tests.
  ``make test-fast`` runs ``-m fast``; ``make test`` runs everything.

Fixtures: ``child_env(domain_id)`` (the environment of a node process: localhost discovery,
the domain, this tree first on PYTHONPATH) and ``ros_context(domain_id, args=None)`` (a
private, initialised rclpy Context, shut down after the test). Every module-level
``*DOMAIN_ID*`` constant must be distinct across the test modules, so that the DDS graphs
of different modules never meet; collection fails otherwise.

The guard: a test that starts DDS without the ``ros`` marker, or the simulator without
``sim``, fails (with the test's own outcome, whatever the code under test catches). What it
watches: ``rclpy.Context.init`` (``rclpy.init`` and every private context), ``pybullet.connect``
(every world, every rendered run in this process) and the processes started with
``subprocess.Popen`` that are node processes (``python -m twoview_servo_ros.nodes.*``, the
package's executables, the sim_teach helper, ``ros2``), the commands that start them
(``twoview-servo sim``, ``bench``, ``sweep --world sim``, ``python -m
twoview_servo_ros.experiments.sim_run``) or a ``python -c`` program that uses rclpy or
pybullet. What a child process starts in turn (a sweep's worker processes) is not
seen. A marker name that is not registered (``@pytest.mark.slwo``) fails collection: the test
would silently be ``fast``.
"""
from __future__ import annotations

import importlib.abc
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any, Callable, Optional

from twoview_servo_ros import one_blas_thread

# Before anything imports numpy: one BLAS thread in the test process, as in the nodes and
# the sweep workers. A BLAS pool of two threads spins on the cores the node processes need:
# a synthetic closed loop ran 2x slower beside them with it.
one_blas_thread()

import pytest  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

MARKERS = {
    'ros': 'starts DDS participants (rclpy Context or node processes)',
    'sim': 'renders with PyBullet or runs the simulator',
    'slow': 'takes many seconds (closed loops, sweeps)',
    'fast': 'core and unit tests: none of ros, sim, slow (make test-fast)',
}


def pytest_configure(config: pytest.Config) -> None:
    for name, doc in MARKERS.items():
        config.addinivalue_line('markers', f'{name}: {doc}')
    _install_guard()


def _registered_markers(config: pytest.Config) -> set[str]:
    return {line.split(':', 1)[0].split('(', 1)[0].strip()
            for line in config.getini('markers')}


def _check_domain_ids(items: list[pytest.Item]) -> None:
    seen: dict[int, str] = {}
    for mod in {item.module for item in items if getattr(item, 'module', None)}:
        for attr, val in vars(mod).items():
            if 'DOMAIN_ID' not in attr or not isinstance(val, int) or isinstance(val, bool):
                continue
            where = f'{Path(mod.__file__).name}:{attr}'
            if val in seen and seen[val].split(':')[0] != where.split(':')[0]:
                raise pytest.UsageError(f'ROS_DOMAIN_ID {val} is used by {seen[val]} and '
                                        f'{where}: give each test module its own')
            seen.setdefault(val, where)


#: the markers a test carries itself; ``fast`` is derived from them
KINDS = ('ros', 'sim', 'slow')


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    known = _registered_markers(config)
    errors = []
    for item in items:
        unknown = sorted({m.name for m in item.iter_markers()} - known)
        if unknown:
            errors.append(f'{item.nodeid}: unknown marker {", ".join(unknown)} (the '
                          f'markers: {", ".join(sorted(MARKERS))})')
        kinds = [m for m in KINDS if item.get_closest_marker(m) is not None]
        if kinds and item.get_closest_marker('fast') is not None:
            errors.append(f'{item.nodeid}: marked fast and {", ".join(kinds)}; fast is '
                          f'what is marked none of {", ".join(KINDS)}')
        if not kinds:
            item.add_marker(pytest.mark.fast)
    if errors:
        raise pytest.UsageError('\n'.join(errors))
    _check_domain_ids(items)


# ----------------------------------------------------------------------------------------------
# The guard: DDS only in tests marked ros, the simulator only in tests marked sim

#: the test being set up, run or torn down (None between tests: collection, session start)
_running: dict[str, Optional[pytest.Item]] = {'item': None}
_VIOLATIONS = pytest.StashKey[list]()


def _check(marker: str, what: str) -> None:
    """Fail the running test if it lacks ``marker`` (it is about to do ``what``)."""
    item = _running['item']
    if item is None or item.get_closest_marker(marker) is not None:
        return
    msg = (f'{item.nodeid} {what} but is not marked {marker}: add @pytest.mark.{marker} '
           f'(or to the module\'s pytestmark), so that make test-fast leaves it out')
    item.stash.setdefault(_VIOLATIONS, []).append(msg)
    pytest.fail(msg, pytrace=False)


NODE_MODULE = 'twoview_servo_ros.nodes.'
CLOSED_LOOP_MODULES = ('twoview_servo_ros.experiments.sim_run',)
CLI_MODULES = ('twoview_servo_ros.cli', 'twoview_servo_ros.entry')


def child_needs(args: Any) -> dict[str, str]:
    """What a child process with the command line ``args`` starts: marker -> what."""
    from twoview_servo_ros.processes import graph
    if isinstance(args, bytes):
        args = args.decode()
    if isinstance(args, str):
        argv = shlex.split(args)  # shell=True, or a program alone
    elif isinstance(args, Path):
        argv = [str(args)]
    else:
        argv = [str(a) for a in args]
    if not argv:
        return {}
    needs: dict[str, str] = {}
    exe = Path(argv[0]).name
    module = code = None
    for flag, value in zip(argv, argv[1:]):
        if flag == '-m' and module is None and code is None:
            module = value
        elif flag == '-c' and module is None and code is None:
            code = value
    helping = any(a in ('-h', '--help') for a in argv)
    nodes = {**{name: f'{NODE_MODULE}{mod}' for name, mod in graph.NODES.items()},
             **graph.HELPERS}
    if exe in nodes:
        module = nodes[exe]
    if exe == 'ros2' or (module is not None and (module.startswith(NODE_MODULE)
                                                 or module in graph.HELPERS.values())):
        needs['ros'] = f'starts a node process ({" ".join(argv[:3])})'
        if module == f'{NODE_MODULE}{graph.NODES["p3dx_sim"]}':
            needs['sim'] = 'starts the simulator node'
    rest = argv[argv.index(module) + 1:] if module in argv else argv[1:]
    command = rest[:1] if exe == 'twoview-servo' or module in CLI_MODULES else []
    if not helping and (module in CLOSED_LOOP_MODULES or command == ['sim']):
        needs['ros'] = needs['sim'] = 'starts the closed loop of twoview-servo sim'
    if not helping and command == ['bench']:  # its frames are rendered, its nodes DDS ones
        needs['sim'] = 'starts twoview-servo bench (rendered frames)'
        if '--no-ros' not in rest or '--load' in rest:
            needs['ros'] = 'starts twoview-servo bench with its node processes'
    world = next((b for a, b in zip(rest, rest[1:]) if a == '--world'), None)
    if not helping and command == ['sweep'] and (world == 'sim' or '--world=sim' in rest):
        needs['sim'] = 'starts twoview-servo sweep --world sim (rendered runs)'
    if code is not None:
        if 'rclpy' in code:
            needs['ros'] = 'starts a python -c program that uses rclpy'
        if 'pybullet' in code:
            needs['sim'] = 'starts a python -c program that uses pybullet'
    return needs


def _wrap(fn: Callable, marker: str, what: str) -> Callable:
    def guarded(*args, **kwargs):
        _check(marker, what)
        return fn(*args, **kwargs)
    guarded.__wrapped__ = fn  # type: ignore[attr-defined]
    guarded.__name__ = getattr(fn, '__name__', 'guarded')
    return guarded


def _patch_rclpy(module) -> None:
    module.Context.init = _wrap(module.Context.init, 'ros',
                                'initialises an rclpy Context (starts DDS)')


def _patch_pybullet(module) -> None:
    module.connect = _wrap(module.connect, 'sim', 'connects to pybullet (the simulator)')


#: module -> the patch applied once it is imported
_PATCHES = {'rclpy.context': _patch_rclpy, 'pybullet': _patch_pybullet}


class _PatchedLoader(importlib.abc.Loader):
    def __init__(self, inner: importlib.abc.Loader, patch: Callable) -> None:
        self.inner, self.patch = inner, patch

    def create_module(self, spec):
        return self.inner.create_module(spec)

    def exec_module(self, module) -> None:
        self.inner.exec_module(module)
        self.patch(module)


class _PatchOnImport(importlib.abc.MetaPathFinder):
    """Patches the modules of :data:`_PATCHES` as they are imported (importing rclpy and
    pybullet up front would cost every fast run a second)."""

    def find_spec(self, name, path, target=None):
        if name not in _PATCHES:
            return None
        for finder in sys.meta_path:
            if finder is self or not hasattr(finder, 'find_spec'):
                continue
            spec = finder.find_spec(name, path, target)
            if spec is not None:
                if spec.loader is not None:
                    spec.loader = _PatchedLoader(spec.loader, _PATCHES[name])
                return spec
        return None


_popen_init = subprocess.Popen.__init__


def _guarded_popen_init(self, args, *a, **kw):
    for marker, what in child_needs(args).items():
        _check(marker, what)
    _popen_init(self, args, *a, **kw)


def _install_guard() -> None:
    for name, patch in _PATCHES.items():
        if name in sys.modules:
            patch(sys.modules[name])
    if not any(isinstance(f, _PatchOnImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _PatchOnImport())
    subprocess.Popen.__init__ = _guarded_popen_init


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem):
    _running['item'] = item
    try:
        return (yield)
    finally:
        _running['item'] = None


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call):
    rep = yield
    bad = item.stash.get(_VIOLATIONS, [])
    if bad and rep.when == 'call' and rep.passed:  # the code under test swallowed the failure
        rep.outcome = 'failed'
        rep.longrepr = '\n'.join(bad)
    return rep


@pytest.fixture
def child_env():
    """``child_env(domain_id)``: the environment of a node process for this tree."""
    from twoview_servo_ros.processes import graph

    def make(domain_id: int) -> dict[str, str]:
        return graph.child_env(domain_id, one_host=False, localhost=True)
    return make


@pytest.fixture
def ros_context():
    """``ros_context(domain_id, args=None)``: an initialised private rclpy Context."""
    import rclpy
    from rclpy.context import Context
    made = []

    def make(domain_id: int, args: list[str] | None = None) -> Context:
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain_id, args=args)
        made.append(ctx)
        return ctx

    yield make
    for ctx in made:
        rclpy.try_shutdown(context=ctx)
