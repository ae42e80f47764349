"""Where a sweep's runs execute: this process, a local process pool, or a Dask cluster.

Both sweeps (``twoview-servo sweep``, synthetic and rendered) hand their runs to :func:`run`:
a picklable function of one picklable job, mapped over the jobs, each result reported with
the job's index as it finishes. A run is a pure function of its job (its seed is in the job),
so every engine gives the same result per job; only the order of completion differs.

- ``local`` (the default, no extra): ``workers`` 1 runs in this process, more a pool of
  spawned processes;
- ``dask`` (the ``dask`` extra, ``pip install 'twoview_servo_ros[dask]'``): a Dask
  ``LocalCluster`` of ``workers`` processes with one thread each, or the existing cluster
  whose scheduler is at ``scheduler`` (its workers must have this package installed).

Ctrl-C (``stopping``): worker processes this module starts ignore SIGINT, which a terminal
sends to the whole process group; the parent stops them on the way out of :func:`run`, so an
interrupted sweep keeps the runs done and leaves no process behind. On an existing cluster
the sweep's queued tasks are cancelled (a task already running finishes on its worker: Dask
cannot stop a running function) and the cluster is left running.
"""
from __future__ import annotations

import logging
import os
import signal
import uuid
from dataclasses import dataclass
from typing import Any, Callable, Optional, Sequence

ENGINES = ('local', 'dask')
# engine -> (module it needs, what to install)
EXTRAS = {'dask': ('dask.distributed',
                   "pip install 'twoview_servo_ros[dask]' (or pip install 'dask[distributed]')")}
CLUSTER_START_TIMEOUT_S = 60.0
CLOSE_TIMEOUT_S = 10.0

log = logging.getLogger(__name__)


class EngineUnavailable(ValueError):
    """The engine's optional extra is not installed (a ValueError: the CLI exits with 2)."""


@dataclass(frozen=True)
class Engine:
    """Which engine, how many worker processes (local pool and LocalCluster) and, for Dask,
    the address of an existing scheduler (``None``: start a LocalCluster)."""

    name: str = 'local'
    workers: int = 1
    scheduler: Optional[str] = None

    def __post_init__(self) -> None:
        if self.name not in ENGINES:
            raise ValueError(f'unknown engine {self.name!r}; expected one of {ENGINES}')
        if self.workers < 1:
            raise ValueError(f'workers must be >= 1, got {self.workers}')
        if self.scheduler is not None and self.name != 'dask':
            raise ValueError(f'--scheduler needs --engine dask, not {self.name!r}')


def check(engine: Engine) -> None:
    """Raise :class:`EngineUnavailable`, naming the extra to install, when the engine's
    module cannot be imported (call it before anything runs)."""
    if engine.name not in EXTRAS:
        return
    module, install = EXTRAS[engine.name]
    try:
        __import__(module)
    except ImportError as exc:
        raise EngineUnavailable(f'--engine {engine.name} needs the {engine.name!r} extra, '
                                f'which is not installed ({exc}): {install}') from None


def run(fn: Callable[[Any], Any], jobs: Sequence[Any], engine: Engine,
        on_done: Callable[[int, Any], None], setup: Optional[Callable[[], None]] = None
        ) -> None:
    """``on_done(i, fn(jobs[i]))`` for every job, in the order the runs finish.

    ``fn`` and the jobs must be picklable (a module-level function, dataclass jobs).
    ``setup()`` runs once in each process before its first job (this one too when the runs
    are in-process); it may only configure the process (thread counts), never hold state
    that a run reads. An exception in a run propagates; so does ``KeyboardInterrupt``, after
    the workers were stopped.
    """
    check(engine)
    if engine.name == 'dask':
        _run_dask(fn, jobs, engine, on_done, setup)
    elif engine.workers <= 1 or len(jobs) <= 1:
        if setup is not None:
            setup()
        for i, job in enumerate(jobs):
            on_done(i, fn(job))
    else:
        _run_pool(fn, jobs, engine.workers, on_done, setup)


class _Indexed:
    """``fn`` over ``(i, job)`` pairs, with ``setup`` once per process (picklable)."""

    def __init__(self, fn: Callable[[Any], Any], setup: Optional[Callable[[], None]]):
        self.fn = fn
        self.setup = setup

    def __call__(self, item: tuple[int, Any]) -> tuple[int, Any]:
        _setup_once(self.setup)
        return item[0], self.fn(item[1])


_SETUP_DONE: set[Callable[[], None]] = set()


def _setup_once(setup: Optional[Callable[[], None]]) -> None:
    if setup is not None and setup not in _SETUP_DONE:
        setup()
        _SETUP_DONE.add(setup)


def _pool_init(setup: Optional[Callable[[], None]]) -> None:
    from .stopping import ignore_in_worker
    ignore_in_worker()
    _setup_once(setup)


def _run_pool(fn, jobs, workers, on_done, setup) -> None:
    import multiprocessing as mp

    from .. import one_blas_thread
    one_blas_thread()  # the spawned workers inherit it before they import numpy
    # the pool is terminated by its ``with`` on any exception, KeyboardInterrupt included
    with mp.get_context('spawn').Pool(workers, _pool_init, (setup,)) as pool:
        for i, result in pool.imap_unordered(_Indexed(fn, None), list(enumerate(jobs))):
            on_done(i, result)


def dask_setup(worker: Any) -> None:
    """Dask worker preload (``LocalCluster(preload=[this module])``): runs in each worker
    process this module starts, before it takes a task: SIGINT is the parent's to handle."""
    from .stopping import ignore_in_worker
    try:
        ignore_in_worker()
    except ValueError:  # not the process's main thread: a terminal's SIGINT still kills it
        log.warning('dask worker: could not ignore SIGINT outside the main thread')


class _Pid:
    """A worker process as ``stopping.register`` wants it: ``poll()`` and ``kill()``."""

    def __init__(self, pid: int):
        self.pid = pid

    def poll(self) -> Optional[int]:
        try:
            os.kill(self.pid, 0)
        except OSError:
            return 0
        return None

    def kill(self) -> None:
        os.kill(self.pid, signal.SIGKILL)


def _run_dask(fn, jobs, engine: Engine, on_done, setup) -> None:
    from dask.distributed import Client, LocalCluster, as_completed

    from .. import one_blas_thread
    from . import stopping
    cluster = None
    client = None
    kids: list[_Pid] = []
    futures: list[Any] = []
    # Dask's own INFO lines (scheduler, nanny, comms) only with -v
    dask_log = logging.getLogger('distributed')
    level = dask_log.level
    if not log.isEnabledFor(logging.DEBUG):
        dask_log.setLevel(logging.WARNING)
    try:
        if engine.scheduler:
            client = Client(engine.scheduler, timeout=CLUSTER_START_TIMEOUT_S)
        else:
            one_blas_thread()  # inherited by the worker processes (Dask sets it too)
            # A first Ctrl-C while the cluster starts waits until it is up (a few s): one
            # interrupted half-built was never assigned here, so nothing closed it, and
            # distributed's own exit hook then failed on its starting workers (a traceback:
            # "assert w.status in ...: Status.init", or "Nanny failed to start").
            with stopping.deferred():
                cluster = LocalCluster(n_workers=engine.workers, threads_per_worker=1,
                                       processes=True, host='127.0.0.1',
                                       dashboard_address=':0',  # any free port, no clash
                                       preload=[__name__])
                client = Client(cluster, timeout=CLUSTER_START_TIMEOUT_S)
                kids = [_Pid(p) for p in client.run(os.getpid).values()]
                for k in kids:  # a second Ctrl-C SIGKILLs them
                    stopping.register(k)
            stopping.check()
        log.info(f'dask: {len(client.scheduler_info()["workers"])} workers at '
                 f'{client.scheduler.address}')
        task = _Indexed(fn, setup)
        batch = uuid.uuid4().hex  # keys unique on a cluster that other clients share
        futures = [client.submit(task, (i, job), key=f'twoview-sweep-{batch}-{i}')
                   for i, job in enumerate(jobs)]
        for fut in as_completed(futures):
            i, result = fut.result()
            on_done(i, result)
    except BaseException:  # interrupted (or a run failed): its runs are abandoned
        dask_log.setLevel(logging.ERROR)  # the cluster's complaints about them are expected
        for k in kids:  # our workers stop now, not after the nanny's grace time
            k.kill()
        raise
    finally:
        if client is not None:
            pending = [f for f in futures if not f.done()]
            if pending:  # interrupted: free an existing cluster of the rest
                client.cancel(pending)
            client.close(timeout=CLOSE_TIMEOUT_S)
        if cluster is not None:
            cluster.close(timeout=CLOSE_TIMEOUT_S)
        for k in kids:
            if k.poll() is None:  # a worker that did not stop in time
                k.kill()
            stopping.unregister(k)
        dask_log.setLevel(level)
