"""Switching epipolar/homography visual control (Lopez-Nicolas, Guerrero, Sagues, 2010)."""

__version__ = '0.1.0'

BLAS_THREAD_VARS = ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')


def one_blas_thread(env=None) -> None:
    """Default the BLAS/OpenMP thread counts of ``env`` (``os.environ``) to 1; set values win.

    The package's numpy work is small matrices (the RANSAC fits), and a thread pool per process
    spins on cores the other processes need, so processes side by side slow each other down
    many times over. Takes effect in a process that has not imported numpy yet (a node, a
    spawned worker). This module imports nothing heavy, so that the nodes can call it first.
    """
    import os
    env = os.environ if env is None else env
    for var in BLAS_THREAD_VARS:
        env.setdefault(var, '1')
