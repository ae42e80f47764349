"""Shared fixtures and the markers of the test suite.

Markers, written on the tests themselves (``@pytest.mark.slow`` on a test, or a module's
``pytestmark``), so that a test keeps its markers when it is renamed or moved:

- ``ros``: starts DDS participants (an rclpy Context in the process, or node processes);
- ``sim``: renders with PyBullet or runs the simulator loop;
- ``slow``: a closed loop or a property sweep that takes many seconds;
- ``fast``: none of these, given here to every other test (never written on a test): the core
  and unit tests. ``make test-fast`` runs ``-m fast``; ``make test`` runs everything.

Fixtures: ``child_env(domain_id)`` (the environment of a node process: localhost discovery,
the domain, this tree first on PYTHONPATH) and ``ros_context(domain_id, args=None)`` (a
private, initialised rclpy Context, shut down after the test). Every module-level
``*DOMAIN_ID*`` constant must be distinct across the test modules, so that the DDS graphs
of different modules never meet; collection fails otherwise.
"""
from __future__ import annotations

from pathlib import Path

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
    for item in items:
        if item.get_closest_marker('fast') is not None:
            raise pytest.UsageError(f'{item.nodeid}: fast is given to the tests marked none '
                                    f'of {", ".join(KINDS)}; do not write it on a test')
        if not any(item.get_closest_marker(m) for m in KINDS):
            item.add_marker(pytest.mark.fast)
    _check_domain_ids(items)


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
