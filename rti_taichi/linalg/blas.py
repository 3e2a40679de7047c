"""One BLAS thread while a run goes (NumPy/SciPy's OpenBLAS; no Taichi).

OpenBLAS keeps a worker thread per core that spins for a while after each threaded call.
The PPE's Krylov solver makes a dot product or a norm of 1e4-1e5 entries every few
microseconds, which OpenBLAS splits across threads; its spinning workers then take the
core that Taichi's kernels run on.  The command line (``app/cli.py``) sets
OPENBLAS_NUM_THREADS=1 before NumPy loads; ``import rti_taichi`` does not (a library
should not change its importer's BLAS), so a script or a notebook has OpenBLAS with a
thread per core, whatever it imported first.  Measured with the Python API, 100x200 to t* = 5 (benchmarks/api_blas_threads.py,
two interleaved rounds): NumPy imported first, without this cap, 43.3 / 42.2 s wall and
79 / 77 s CPU; with it 37.1 / 31.9 s and 50 / 43 s; rti_taichi imported first 32.5 /
33.2 s and 43 / 44 s.  :func:`one_blas_thread` caps the loaded BLAS libraries at
one thread for the duration of a run and restores the caller's setting afterwards, so
a notebook's own NumPy work keeps its threads.  threadpoolctl does this for every BLAS
NumPy and SciPy may load (OpenBLAS, MKL, BLIS) through each library's own call.
"""
from __future__ import annotations

import contextlib


@contextlib.contextmanager
def one_blas_thread():
    """``with one_blas_thread(): ...``: the BLAS libraries loaded in this process use one
    thread inside the block (threadpoolctl.threadpool_limits), their previous limits
    after it.  Process-wide and not re-entrant, as a run is (one Taichi runtime, one run
    at a time in a process)."""
    from threadpoolctl import threadpool_limits

    # threadpool_limits caps the libraries loaded when it is entered; SciPy brings its
    # own OpenBLAS (scipy.linalg, which the PPE's setup uses), loaded here first so that
    # the cap covers it too (loaded later, in the run, it kept a thread per core)
    import scipy.linalg  # noqa: F401

    with threadpool_limits(limits=1, user_api="blas"):
        yield
