"""One Taichi runtime per process.

Taichi must be initialised exactly once, before any field is created; the CLI, the
tests and the benchmarks all go through :func:`init_taichi`, so importing the package
never starts Taichi by itself.
"""
from __future__ import annotations

import functools
import os
import threading
import textwrap

_initialised = False
THREADS_ENV = "RTI_TAICHI_THREADS"
MAX_THREADS = 1024   # far above any machine's cores; a larger number is a typo
VERSION_CHECK_ENV = "TI_SKIP_VERSION_CHECK"   # Taichi's own switch; "ON" skips the check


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
    global _initialised, owner_thread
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
    # ti.init starts a thread that POSTs Taichi's version, the platform and a machine id
    # kept in ~/.cache/taichi to metadata.taichi.graphics, once a day -- and at every run
    # on a machine without internet, where the POST fails and is not recorded.  A
    # simulation has no business on the network: the check is off unless the user sets
    # the variable.  (Not a speed matter: start-up with and without it, ten interleaved
    # pairs, 3.01 against 3.09 s, within the noise: benchmarks/startup_ab.py, README.)
    os.environ.setdefault(VERSION_CHECK_ENV, "ON")
    memoise_source_snippets()
    ti.init(**kwargs)
    _initialised = True
    owner_thread = threading.get_ident()


# The thread that started Taichi (threading.get_ident()), or None.  Taichi's LLVM runtime
# builds new fields only on that thread (it asserts so, deep in llvm_context.cpp), and one
# runtime serves one simulation at a time.
owner_thread: int | None = None


def check_thread(what: str) -> None:
    """RuntimeError naming ``what`` if Taichi was started on another thread than this."""
    if owner_thread is not None and owner_thread != threading.get_ident():
        raise RuntimeError(f"{what}: Taichi was started on another thread of this process; "
                           f"run every simulation of a process on that thread, one at a "
                           f"time (Taichi's runtime is not thread-safe)")


def shutdown_taichi() -> bool:
    """End Taichi's program if this process started it (returns whether it did).  This is
    when Taichi writes the kernels compiled in this process to its offline cache; it
    otherwise does that in the interpreter's teardown, which a quick exit skips
    (app/cli.console_main).  Taichi cannot be used afterwards."""
    global _initialised
    if not _initialised:
        return False
    import taichi as ti

    ti.reset()
    _initialised = False
    return True


# Taichi's AST transformer (taichi/lang/ast/ast_transformer_utils.py, 1.7) formats an
# error-message snippet of the source for every statement and expression of every kernel
# it compiles -- in every process, whether or not an error comes -- and wraps each source
# line and caret line with a new textwrap.TextWrapper(width=80) each time: a line is
# wrapped once for each of its nodes and again at every call site of an inlined ti.func.
# That was 0.46-0.52 s of the command line's start-up (11 466 snippets); the wrap of a
# line is a pure function of (width, text), so it is memoised here: the same strings, the
# same messages, 0.15-0.20 s (benchmarks/startup_profile.py, quoted in
# benchmarks/HISTORY.md).  If Taichi renames the class or the module, nothing is replaced.
SNIPPET_CACHE_LINES = 1 << 16   # distinct lines and caret lines: 4 527 in a run with frames


@functools.lru_cache(maxsize=SNIPPET_CACHE_LINES)
def _wrapped(width: int, text: str) -> tuple[str, ...]:
    return tuple(textwrap.TextWrapper(width=width).wrap(text))


class MemoisedWrapper(textwrap.TextWrapper):
    """textwrap.TextWrapper whose ``wrap`` is memoised on (width, text) when width is the
    only option given (as Taichi makes it: ``TextWrapper(width=80)``, then ``wrap``);
    given any other option, positional or named, it is a plain TextWrapper, so that a
    Taichi that passes more still gets what it asks for.  (Options set as attributes
    after construction, which Taichi does not do, would be ignored by the memo.)"""

    def __init__(self, *args, **options):
        super().__init__(*args, **options)
        self._memo = len(args) <= 1 and set(options) <= {"width"}

    def wrap(self, text: str) -> list[str]:
        if not self._memo:
            return super().wrap(text)
        return list(_wrapped(self.width, text))


def memoise_source_snippets() -> bool:
    """Put :class:`MemoisedWrapper` in place of the TextWrapper that Taichi's AST
    transformer formats its source snippets with; returns whether it is in place (False
    if this Taichi has no such module or name: then nothing is replaced)."""
    try:
        from taichi.lang.ast import ast_transformer_utils as utils
    except ImportError:
        return False
    current = getattr(utils, "TextWrapper", None)
    if current is MemoisedWrapper:
        return True
    if current is not textwrap.TextWrapper:
        return False
    utils.TextWrapper = MemoisedWrapper
    return True
