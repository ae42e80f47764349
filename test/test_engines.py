"""Sweeps on a distributed engine (``engines``): a Dask LocalCluster gives the local pool's
results per seed; a missing extra is exit 2 naming it; both sweeps dispatch through it.

The Dask tests need the ``dask`` extra, which ``make venv`` installs: they fail, never skip,
without it.
"""
import dataclasses
import json
import os
import sys

import pytest

from twoview_servo_ros import cli
from twoview_servo_ros.processes import engines
from twoview_servo_ros.experiments import sweep as sweep_sim

# a short servo time keeps each synthetic run about a second of CPU; the sweep's starts,
# seeds and configuration are the CLI's own
SHORT_DURATION_S = 8.0


def synth_jobs(n: int, seed: int = 3) -> list:
    args = cli.build_parser().parse_args(['sweep', '--n', str(n), '--seed', str(seed)])
    jobs = cli.synth_sweep_jobs(args, cli.load_configs(None))
    return [dataclasses.replace(j, duration=SHORT_DURATION_S) for j in jobs]


def collect(fn, jobs, engine, setup=None) -> list:
    out: dict = {}

    def done(i, result):
        assert i not in out, f'job {i} reported twice'
        out[i] = result

    engines.run(fn, jobs, engine, done, setup)
    assert sorted(out) == list(range(len(jobs)))
    return [out[i] for i in range(len(jobs))]


def canonical(summaries: list) -> list:
    # JSON text compares NaN equal to NaN and floats to the last bit (repr round-trips)
    return [json.dumps(s, sort_keys=True) for s in summaries]


@pytest.mark.slow
def test_dask_gives_the_local_pool_results_per_seed():
    """Three runs on two workers: one process runs two of them, in a different pairing in the
    pool and on the cluster, so state left by one run in a worker would show up here."""
    jobs = synth_jobs(3)
    local = collect(cli._run_one, jobs, engines.Engine('local', 2))
    dask = collect(cli._run_one, jobs, engines.Engine('dask', 2))
    assert canonical(dask) == canonical(local)
    # the runs differ from each other: equal lists would not be a trivial match
    assert len(set(canonical(local))) == len(jobs)
    assert {s['end_reason'] for s in local} <= {'converged', 'timed_out', 'no_model',
                                                'target_lost'}


def worker_pid_and_threads(job):
    """A real picklable function, as the rendered sweep's ``run_rendered`` is: where it ran
    and the OpenCV thread count its process was set up with."""
    import cv2
    return os.getpid(), cv2.getNumThreads(), job


@pytest.mark.sim
def test_the_rendered_sweep_setup_runs_in_each_dask_worker():
    """``sweep_sim.run_sweep`` maps ``run_rendered`` with ``_one_thread`` as the per-process
    setup; on the cluster the setup reaches every worker process before its first job."""
    jobs = list(range(6))
    out = collect(worker_pid_and_threads, jobs, engines.Engine('dask', 2),
                  setup=sweep_sim._one_thread)
    assert [job for _, _, job in out] == jobs
    assert {threads for _, threads, _ in out} == {1}
    assert os.getpid() not in {pid for pid, _, _ in out}


@pytest.mark.slow
def test_an_existing_cluster_is_used_and_left_running():
    """``--scheduler``: the runs go to that cluster's workers; the cluster outlives the sweep."""
    from dask.distributed import Client, LocalCluster
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host='127.0.0.1',
                      dashboard_address=':0') as cluster:
        with Client(cluster) as client:
            worker_pids = set(client.run(os.getpid).values())
            out = collect(worker_pid_and_threads, [0, 1],
                          engines.Engine('dask', 1, scheduler=cluster.scheduler_address),
                          setup=sweep_sim._one_thread)
            assert {pid for pid, _, _ in out} == worker_pids
            assert [job for _, _, job in out] == [0, 1]
            assert client.submit(abs, -2).result(timeout=30) == 2  # still serving


def test_the_rendered_sweep_goes_through_the_engine(monkeypatch):
    """``run_sweep`` hands its jobs, the rendered run and the setup to ``engines.run``."""
    seen = {}

    def record(fn, jobs, engine, on_done, setup=None):
        seen.update(fn=fn, jobs=jobs, engine=engine, setup=setup)
        for i, job in enumerate(jobs):
            on_done(i, {'index': job.index})

    monkeypatch.setattr(engines, 'run', record)
    jobs = sweep_sim.jobs_for(3, 0, 'mixed', None, None)
    eng = engines.Engine('dask', 2)
    assert sweep_sim.run_sweep(jobs, eng) == [{'index': 0}, {'index': 1}, {'index': 2}]
    assert seen == dict(fn=sweep_sim.run_rendered, jobs=jobs, engine=eng,
                        setup=sweep_sim._one_thread)


@pytest.mark.parametrize('world', ['synthetic', 'sim'])
def test_dask_without_the_extra_is_exit_2(monkeypatch, capsys, world, tmp_path):
    monkeypatch.setitem(sys.modules, 'dask.distributed', None)  # import raises ImportError
    out = tmp_path / 'sweep.json'
    rc = cli.main(['sweep', '--world', world, '--engine', 'dask', '--n', '1', '--json',
                   str(out)])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "'dask' extra" in err and "pip install 'twoview_servo_ros[dask]'" in err, err
    assert not out.exists()  # nothing ran


def test_scheduler_needs_the_dask_engine(capsys):
    rc = cli.main(['sweep', '--scheduler', 'tcp://127.0.0.1:8786', '--n', '1'])
    assert rc == 2
    assert '--scheduler needs --engine dask' in capsys.readouterr().err


def test_unknown_engine_is_refused():
    with pytest.raises(ValueError, match='unknown engine'):
        engines.Engine('spark', 2)
    with pytest.raises(SystemExit) as exc:
        cli.build_parser().parse_args(['sweep', '--engine', 'spark'])
    assert exc.value.code == 2


@pytest.mark.slow
def test_the_cli_sweep_on_dask_matches_the_local_pool(tmp_path):
    """The whole subcommand, twice: the JSON runs and report agree but for the wall time."""
    reports = {}
    for engine in ('local', 'dask'):
        out = tmp_path / f'{engine}.json'
        rc = cli.main(['sweep', '--n', '2', '--seed', '5', '--workers', '2', '--engine', engine,
                       '-q', '--json', str(out)])
        assert rc == 0
        reports[engine] = json.loads(out.read_text())
        reports[engine]['report'].pop('wall_s')
    assert canonical(reports['dask']['runs']) == canonical(reports['local']['runs'])
    assert canonical([reports['dask']['report']]) == canonical([reports['local']['report']])


@pytest.mark.sim
@pytest.mark.slow
def test_a_rendered_run_leaves_nothing_to_the_next_in_its_process():
    """A worker runs job after job in one world (building one takes seconds): a run must not
    depend on the runs before it in that process (the world's clock runs on)."""
    from test_sweep_sim import assert_the_run_is_its_jobs_alone
    assert_the_run_is_its_jobs_alone(*sweep_sim.jobs_for(2, 4, 'mixed', None, None,
                                                         duration_s=1.5))
