"""One BLAS thread per process (no imports of its own: the ``varload`` command calls it before numpy's).

OpenBLAS's default thread pools spin: with as many busy processes as cores they slow the small
matrix work of a run or a design down many times (docs/performance.md, "Batch throughput"; a
multimodel design took 92 s instead of 10 s). OpenBLAS reads the variables when numpy first loads
it, so they must be set before that import, in this process or in the parent of a spawned one.
"""

import os

BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread() -> None:
    """Set each variable to 1 unless the environment sets it (a user's choice is kept)."""
    for var in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(var, "1")
