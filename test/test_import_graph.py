"""Every module of the package imports, and the package's own import graph has no cycle.

The graph is read from the source with ``ast``, not from ``sys.modules``: an edge for each
``from .x import y`` / ``import twoview_servo_ros.x`` to the module it names (``y`` when that
is a submodule, else ``x``), at module level and inside functions alike. A function-level
import breaks no import at run time, but a cycle through one is still two layers that lean
on each other, and the next module-level import along it makes it a circular import.
Second, the run-time view: the module-level imports only, each also reaching the packages
that Python initialises on the way (``a.b.c`` runs ``a/__init__`` and ``a/b/__init__``
first, except those the importer is inside of, which are already initialising). A cycle
there is an ImportError on some import order.

Dynamic imports (``importlib.import_module`` of a computed name, as the CLI registers its
optional subcommands) are not in the graph.
"""
from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = 'twoview_servo_ros'


def package_modules() -> dict[str, tuple[Path, bool]]:
    """Dotted name -> (file, is a package) of every module under the package."""
    out = {}
    for path in sorted((ROOT / PKG).rglob('*.py')):
        parts = list(path.relative_to(ROOT).with_suffix('').parts)
        is_pkg = parts[-1] == '__init__'
        out['.'.join(parts[:-1] if is_pkg else parts)] = (path, is_pkg)
    return out


MODULES = package_modules()


def _module_level(tree: ast.Module) -> list[ast.AST]:
    """The nodes run when the module is imported: all but the bodies of functions (a class
    body runs at import, so it counts)."""
    out, stack = [], list(tree.body)
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        out.append(node)
        stack.extend(ast.iter_child_nodes(node))
    return out


def imports_of(name: str, module_level_only: bool = False) -> set[str]:
    """The package's modules that ``name`` imports (see the module docstring)."""
    path, is_pkg = MODULES[name]
    tree = ast.parse(path.read_text(), str(path))
    package = name if is_pkg else name.rpartition('.')[0]
    out: set[str] = set()
    for node in _module_level(tree) if module_level_only else ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split('.')
                base = base[:len(base) - (node.level - 1)]
                target = '.'.join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ''
            if target == PKG or target.startswith(PKG + '.'):
                for alias in node.names:
                    sub = f'{target}.{alias.name}'
                    out.add(sub if sub in MODULES else target)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names
                       if a.name == PKG or a.name.startswith(PKG + '.'))
    out.discard(name)
    unknown = out - set(MODULES)
    assert not unknown, f'{name} imports modules that do not exist: {sorted(unknown)}'
    return out


def with_packages(name: str, targets: set[str]) -> set[str]:
    """``targets`` and the packages an import of each initialises first, less those that
    ``name`` is inside of (they are initialising already when it runs)."""
    out = set(targets)
    for t in targets:
        parts = t.split('.')
        for i in range(1, len(parts)):
            anc = '.'.join(parts[:i])
            if not (name == anc or name.startswith(anc + '.')):
                out.add(anc)
    return out


def find_cycle(graph: dict[str, set[str]]) -> list[str]:
    """A cycle of ``graph`` as the list of its modules, first repeated at the end; [] if none
    (depth-first search, iterative: the graph is a few hundred edges)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    for root in sorted(graph):
        if state.get(root):
            continue
        path, iters = [root], [iter(sorted(graph[root]))]
        state[root] = 1
        while path:
            nxt = next(iters[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                iters.pop()
            elif state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            elif not state.get(nxt):
                state[nxt] = 1
                path.append(nxt)
                iters.append(iter(sorted(graph.get(nxt, ()))))
    return []


def test_find_cycle_finds_one_and_only_one():
    assert find_cycle({'a': {'b'}, 'b': {'c'}, 'c': set()}) == []
    assert find_cycle({'a': {'b'}, 'b': {'c'}, 'c': {'a'}}) == ['a', 'b', 'c', 'a']
    assert find_cycle({'a': {'b', 'c'}, 'b': {'c'}, 'c': set()}) == []


def test_the_parser_sees_both_kinds_of_import():
    """Known edges, so that an empty graph cannot pass: a module-level relative import, a
    function-level one, and a submodule named in ``from .pkg import module``."""
    e = f'{PKG}.experiments'
    assert f'{e}.evaluator' in imports_of(f'{e}.sim_run', module_level_only=True)
    assert f'{e}.record' in imports_of(f'{e}.sim_run')  # inside _run
    assert f'{e}.record' not in imports_of(f'{e}.sim_run', module_level_only=True)
    assert f'{PKG}.processes.launcher' in imports_of(f'{e}.sim_run')
    assert f'{e}.sweep' in imports_of(f'{PKG}.cli')  # inside the sweep's command


def test_the_package_import_graph_has_no_cycle():
    graph = {m: imports_of(m) for m in MODULES}
    assert sum(map(len, graph.values())) > 2 * len(MODULES)
    cycle = find_cycle(graph)
    assert not cycle, 'import cycle (module or function level): ' + ' -> '.join(cycle)


def test_module_level_imports_have_no_cycle_through_the_packages():
    graph = {m: with_packages(m, imports_of(m, module_level_only=True)) for m in MODULES}
    cycle = find_cycle(graph)
    assert not cycle, 'circular import at module level: ' + ' -> '.join(cycle)


@pytest.mark.parametrize('name', sorted(m for m in MODULES if not m.endswith('__main__')))
def test_every_module_imports(name):
    """Each module imports (in one process, in name order). One that needs a package of an
    optional extra (``OPTIONAL``: ROS 2, Dask) that is not installed here is skipped; any
    other missing package fails: it would be a missing install requirement."""
    try:
        importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if not optional(exc.name or ''):
            raise
        pytest.skip(f'{name} needs {exc.name} (an optional extra), not installed')


#: top-level packages of setup.py's optional extras (``ros``: rclpy and the message
#: packages; ``dask``) and of a ROS install (launch); nothing else may be missing
OPTIONAL = ('rclpy', 'dask', 'distributed', 'launch', 'launch_ros', 'ament_index_python')


def optional(module: str) -> bool:
    root = module.split('.')[0]
    return root in OPTIONAL or root.endswith(('_msgs', '_srvs', '_interfaces'))


def test_only_the_optional_extras_may_be_missing():
    assert optional('rclpy.node') and optional('sensor_msgs.msg') and optional('dask')
    assert not optional('numpy') and not optional('cv2') and not optional(PKG + '.core')
