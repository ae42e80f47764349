"""Shared fixtures and the markers of the test suite.

Markers, set here by file (and for a few slow tests by name) so the test files need no edits:

- ``ros``: starts DDS participants (an rclpy Context in the process, or node processes);
- ``sim``: renders with PyBullet or runs the simulator loop;
- ``slow``: a closed loop or a property sweep that takes many seconds;
- ``fast``: none of these: the core and unit tests. ``make test-fast`` runs ``-m fast``;
  ``make test`` runs everything.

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

# file -> markers of all its tests (files not listed are fast unless named in SLOW)
FILE_MARKS = {
    'test_bag_nodes.py': ('ros',),
    'test_bench.py': ('ros', 'sim', 'slow'),
    'test_bench_debug_view.py': ('sim',),
    'test_colcon.py': ('ros', 'slow'),
    'test_executables.py': ('ros',),
    'test_fuzz_handlers.py': ('ros',),
    'test_interrupt.py': ('slow',),
    'test_no_ground_truth.py': ('ros',),
    'test_nodes_inprocess.py': ('ros',),
    'test_param_dump.py': ('ros', 'sim'),
    'test_photo_scene.py': ('sim',),
    'test_sim_loop.py': ('ros', 'sim', 'slow'),
    'test_sim_world.py': ('sim',),
    'test_sim_rig.py': ('sim',),
    'test_camera_info_nodes.py': ('ros',),
}

# (file, test name prefix) -> markers, for files that are mostly fast
TEST_MARKS = {
    ('test_config_strict.py', 'test_a_node_refuses'): ('ros',),
    ('test_config_strict.py', 'test_the_schema_agrees'): ('ros', 'sim'),
    ('test_replay.py', ''): ('slow',),
    ('test_engines.py', 'test_a_rendered_run'): ('sim', 'slow'),
    ('test_engines.py', 'test_the_rendered_sweep_setup'): ('sim',),
    ('test_interrupt.py', 'test_signal_stops_a_sim_run'): ('ros', 'sim'),
    ('test_interrupt.py', 'test_facing_away'): ('ros', 'sim'),
    ('test_compressed.py', 'test_matcher_compressed'): ('ros',),
    ('test_compressed.py', 'test_compressed_bag_replays'): ('sim', 'slow'),
    ('test_debug_pose.py', 'test_debug_image_only'): ('ros',),
    ('test_debug_pose.py', 'test_pose_topic'): ('ros',),
    ('test_image_profiles.py', 'test_rendered_frames'): ('sim',),
    ('test_sweep_sim.py', 'test_a_start_facing_away'): ('sim',),
    ('test_sweep_sim.py', 'test_run_rendered_feeds'): ('sim',),
    ('test_sweep_sim.py', 'test_success_map'): ('slow',),
    ('test_sweep_sim.py', 'test_the_front_end_reaches'): ('sim',),
    ('test_sweep_sim.py', 'test_no_latency_at_10_hz'): ('sim',),
    ('test_sweep_sim.py', 'test_a_rendered_run_with_latency'): ('sim',),
    ('test_sweep_sim.py', 'test_a_run_with_latency_leaves'): ('sim',),
    ('test_core_scale.py', 'test_verdict_does_not_fire'): ('slow',),
    ('test_core_scale.py', 'test_a_plane_distance_set_at_half'): ('slow',),
    ('test_core_offset.py', 'test_closed_loop'): ('slow',),
    ('test_core_offset.py', 'test_a_controller_told'): ('slow',),
    ('test_core_timeline.py', 'test_a_run_200_ms_late'): ('slow',),
    ('test_limits_bind.py', 'test_the_rendered_sweep_run'): ('sim',),
    ('test_limits_bind.py', 'test_synth_and'): ('slow',),
    ('test_limits_bind.py', 'test_the_controller_node'): ('ros',),
    ('test_launch.py', 'test_sim_teach'): ('ros',),
}

# fast files' tests that take many seconds each: closed loops of the synthetic scene (one is
# several seconds of CPU) and the longer property sweeps
SLOW: tuple[str, ...] = tuple(f'test_core_control.py::{name}' for name in (
    'test_switching_commands_respect_the_limits', 'test_switching_mixed_noise_free',
    'test_switching_mixed_with_pixel_noise', 'test_other_scenes_with_pixel_noise',
    'test_focal_length_too_long_still_converges', 'test_focal_length_25_percent_off',
    'test_focal_length_10_and_20_percent_off_under_noise',
    'test_paper_homography_law_still_available', 'test_planar_scene_is_homography',
    'test_general_scene_epipolar_then_homography', 'test_fixed_schedule_switches',
    'test_principal_point_error_still_converges', 'test_rho_changes_the_pace',
    'test_same_seed_same_run', 'test_posture_law_stabilises',
)) + ('test_core_estimation.py::test_planar_homography_is_less_noisy',
      'test_bag.py::test_random_corruption',
      # sweeps on a local pool and Dask clusters (a LocalCluster starts in seconds)
      'test_engines.py::test_dask_gives_the_local_pool_results_per_seed',
      'test_engines.py::test_the_cli_sweep_on_dask_matches_the_local_pool',
      'test_engines.py::test_an_existing_cluster_is_used_and_left_running')

MARKERS = {
    'ros': 'starts DDS participants (rclpy Context or node processes)',
    'sim': 'renders with PyBullet or runs the simulator',
    'slow': 'takes many seconds (closed loops, sweeps)',
    'fast': 'core and unit tests: none of ros, sim, slow (make test-fast)',
}


def pytest_configure(config: pytest.Config) -> None:
    for name, doc in MARKERS.items():
        config.addinivalue_line('markers', f'{name}: {doc}')


def _marks(item: pytest.Item) -> set[str]:
    fname = item.path.name
    marks = set(FILE_MARKS.get(fname, ()))
    name = item.name
    for (f, prefix), extra in TEST_MARKS.items():
        if f == fname and name.startswith(prefix):
            marks.update(extra)
    if any(f'{fname}::{name}'.startswith(s) for s in SLOW):
        marks.add('slow')
    return marks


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


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        marks = _marks(item)
        for m in sorted(marks):
            item.add_marker(getattr(pytest.mark, m))
        if not marks:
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
