"""One Taichi runtime per process.

Taichi must be initialised exactly once, before any field is created; the CLI, the
tests and the benchmarks all go through :func:`init_taichi`, so importing the package
never starts Taichi by itself.
"""
from __future__ import annotations

import os

_initialised = False
THREADS_ENV = "RTI_TAICHI_THREADS"
MAX_THREADS = 1024   # far above any machine's cores; a larger number is a typo


def threads_from_env() -> int | None:
    """The thread cap of ``RTI_TAICHI_THREADS`` (None if unset or empty); a ConfigError
    naming the variable if it is not a whole number in [1, MAX_THREADS].  Checked by the
    CLI before any folder is touched."""
    from ..config import ConfigError

    text = os.environ.get(THREADS_ENV, "").strip()
    if not text:
        return None
    try:
        n = int(text)
    except ValueError:
        n = 0
    if not 1 <= n <= MAX_THREADS:
        raise ConfigError(THREADS_ENV, f"expected a whole number of threads in "
                                       f"[1, {MAX_THREADS}], got {text[:40]!r}")
    return n


def init_taichi(threads: int | None = None) -> None:
    """Start Taichi on the CPU backend in double precision (idempotent).

    ``threads`` caps Taichi's worker threads (default: all cores, or the value of the
    environment variable ``RTI_TAICHI_THREADS``); sweeps use it so that parallel runs
    do not oversubscribe the machine.
    """
    global _initialised
    if _initialised:
        return
    import taichi as ti

    if threads is None:
        threads = threads_from_env()
    # unrolling_limit: the headroom of particles.zero_fields, which unrolls a fill for
    # every field of one shape (17 at most; Taichi warns past 32 by default); the
    # unrolled body is a store, cheap to compile
    kwargs = dict(arch=ti.cpu, default_fp=ti.f64, default_ip=ti.i32,
                  offline_cache=True, log_level=ti.WARN, unrolling_limit=64)
    if threads:
        kwargs["cpu_max_num_threads"] = int(threads)
    ti.init(**kwargs)
    _initialised = True
