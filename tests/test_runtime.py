"""The Taichi runtime's set-up (rti_taichi/sph/runtime.py): the memoised source snippets
give Taichi's own strings, a compile error still points at the line, the version check
does not run, and a state loads and exports unchanged through its one-kernel copies."""
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import taichi as ti

from rti_taichi.sph import runtime
from rti_taichi.sph.particles import ParticleState

SAMPLES = [
    "",
    "    x = st.x[i] + st.v[i] * dt",
    "        ^^^^^^^^^^^^^^^^^^^^^^",
    "            acc += rbar * rbar / (r * r * r) * xij   # a comment that makes the line longer"
    " than eighty columns, so that it wraps",
    " " * 30 + "^" * 70,
    "\tif tangential and st.interface[i]:",
    "a" * 200,
]


@pytest.mark.parametrize("width", [80, 20])
def test_memoised_wrapper_wraps_as_textwrap(width):
    for text in SAMPLES:
        for _ in range(2):       # the second call is answered from the cache
            assert runtime.MemoisedWrapper(width=width).wrap(text) == \
                textwrap.TextWrapper(width=width).wrap(text)


def test_memoised_wrapper_with_other_options_is_a_plain_textwrapper():
    text = "\tif tangential and st.interface[i]:  " * 4
    for args, options in (((30,), dict(expand_tabs=False, break_long_words=False)),
                          ((30, "  "), {})):                  # initial_indent, positional
        ours = runtime.MemoisedWrapper(*args, **options)
        assert ours.wrap(text) == textwrap.TextWrapper(*args, **options).wrap(text)
        assert ours.wrap(text) != runtime.MemoisedWrapper(width=30).wrap(text)


def test_without_taichis_module_nothing_is_replaced(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_utils(name, *args, **kwargs):
        if name == "taichi.lang.ast" and "ast_transformer_utils" in (args[2] or ()):
            raise ImportError("moved in another Taichi")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_utils)
    assert runtime.memoise_source_snippets() is False


def test_taichi_formats_its_snippets_with_the_memoised_wrapper():
    from taichi.lang.ast import ast_transformer_utils as utils

    runtime.init_taichi()
    assert utils.TextWrapper is runtime.MemoisedWrapper
    assert runtime.memoise_source_snippets()     # idempotent


def test_a_compile_error_still_shows_the_line_and_the_carets():
    runtime.init_taichi()

    @ti.kernel
    def broken(a: ti.types.ndarray()):
        for i in range(a.shape[0]):
            a[i] = ti.static_assert(a.shape[0] < 0, "not static: an error") + 1.0

    with pytest.raises(ti.TaichiCompilationError) as err:
        broken(np.zeros(3))
    text = str(err.value)
    # the line as Taichi shows it, wrapped at 80 columns, with the carets under it
    assert '    a[i] = ti.static_assert(a.shape[0] < 0, "' in text
    assert "^^^^" in text and "test_runtime.py" in text and "non-static condition" in text


CHECK = """
import threading
import taichi._version_check as vc
gate = threading.Event()

def fake_check():          # stays alive, so that a started check is seen below
    gate.wait()

vc.try_check_version = fake_check
from rti_taichi.sph.runtime import init_taichi
init_taichi()
print(int(any(getattr(t, "_target", None) is fake_check for t in threading.enumerate())))
"""


@pytest.mark.parametrize("env_value, started", [(None, "0"), ("OFF", "1")])
def test_taichis_version_check_runs_only_when_the_user_asks(env_value, started):
    """Whether ti.init started Taichi's version-check thread (its target replaced by one
    that waits, so the thread is still there to be seen: no timing involved)."""
    env = {k: v for k, v in os.environ.items() if k != runtime.VERSION_CHECK_ENV}
    if env_value is not None:
        env[runtime.VERSION_CHECK_ENV] = env_value
    out = subprocess.run([sys.executable, "-c", CHECK], env=env, capture_output=True,
                         text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == started


@pytest.mark.parametrize("counts", [(6, 7), (4, 3, 5)])
def test_a_state_loads_and_exports_unchanged(counts):
    """ParticleState.load writes every field it fills as the padded from_numpy copies did
    (fluid slots from the arrays, whatever their dtype and layout; ghost slots zero; src
    the identity), and fluid_xv reads x and v back as to_numpy does."""
    runtime.init_taichi()
    rng = np.random.default_rng(7)
    n, dim = 37, len(counts)
    st = ParticleState(n, counts, 1.3)
    x = np.asfortranarray(rng.random((n, dim)))                  # not C-contiguous
    v = rng.standard_normal((2 * n, dim))[::2].astype(np.float32)  # strided, float32
    colour = (rng.random(n) > 0.5).astype(np.int8)               # cast to int32
    rho, mu, p = rng.random(n), rng.random(n), rng.standard_normal(n)
    for name in ("x", "v", "colour", "rho", "mu", "p", "src"):   # dirty every slot
        getattr(st, name).fill(9)
    st.load(x, v, colour, rho, mu, p)
    expect = {"x": x, "v": v.astype(np.float64), "colour": colour.astype(np.int32),
              "rho": rho, "mu": mu, "p": p}
    for name, a in expect.items():
        field = getattr(st, name).to_numpy()
        assert field.dtype == (np.int32 if name == "colour" else np.float64)
        assert np.array_equal(field[:n], a), name
        assert not field[n:].any(), f"ghost slots of {name} not zeroed"
    assert np.array_equal(st.src.to_numpy(), np.arange(st.cap))
    xe, ve = st.fluid_xv()
    assert np.array_equal(xe, st.x.to_numpy()[:n]) and np.array_equal(ve, st.v.to_numpy()[:n])
    st.load(x, v, colour, rho, mu)                          # no pressure: zero
    assert not st.p.to_numpy().any()
    with pytest.raises(ValueError, match="shape"):
        st.load(x[:-1], v, colour, rho, mu, p)
    st.close()


FROZEN = r"""
import importlib._bootstrap, inspect, sys
frame = importlib._bootstrap._call_with_frames_removed(lambda: sys._getframe(1))
name = frame.f_code.co_filename
before = (inspect.getmodule(frame, name), inspect.getframeinfo(frame).code_context)
assert name not in inspect.modulesbyfile
import rti_taichi
after = (inspect.getmodule(frame, name), inspect.getframeinfo(frame).code_context)
print(name, name in inspect.modulesbyfile, before == after, before, sep="|")
"""


def test_inspect_gives_the_same_answer_for_the_import_frame_without_the_walk():
    """rti_taichi/__init__.py tells inspect that importlib's frozen frame has no module:
    what inspect would find after walking sys.modules (None, no source), without it."""
    out = subprocess.run([sys.executable, "-c", FROZEN], capture_output=True, text=True,
                         check=True).stdout.strip().split("|")
    assert out[0].startswith("<frozen") and out[1:] == ["True", "True", "(None, None)"]


KERNELS = r"""
import taichi as ti


@ti.func
def twice(x):
    return 2 * x


@ti.kernel
def f() -> ti.i32:
    return twice(3)


@ti.data_oriented
class A:
    def __init__(self):
        self.k = 5

    @ti.kernel
    def g(self) -> ti.i32:
        return twice(self.k)
"""
CLASS_KERNEL = r"""
import importlib._bootstrap, inspect, sys
sys.path.insert(0, sys.argv[1])
import rti_taichi
frozen = importlib._bootstrap._call_with_frames_removed.__code__.co_filename
if sys.argv[2] == "unseeded":
    del inspect.modulesbyfile[frozen]
import taichi.lang.kernel_impl as ki
answers, frames = [], []
real = ki._inside_class
def watched(level_of_class_stackframe):
    frames.append(sys._getframe(level_of_class_stackframe + 1).f_code.co_filename == frozen)
    answers.append(real(level_of_class_stackframe + 1))
    return answers[-1]
ki._inside_class = watched
from rti_taichi.sph.runtime import init_taichi
init_taichi()
import kernels_of_a_module as m
print(answers, any(frames), m.f(), m.A().g())
"""


def test_taichi_still_tells_class_kernels_from_module_kernels(tmp_path):
    """Taichi reads a decorator's frames to tell a kernel of a @ti.data_oriented class
    (a method: self bound) from a module's.  Imported from a module -- where Taichi's
    look lands in importlib's frozen frame -- its answers are the same with the frozen
    frame known to inspect and without (and a class kernel taken for a module kernel
    would fail to compile)."""
    (tmp_path / "kernels_of_a_module.py").write_text(KERNELS)
    out = {}
    for mode in ("seeded", "unseeded"):
        out[mode] = subprocess.run([sys.executable, "-c", CLASS_KERNEL, str(tmp_path), mode],
                                   capture_output=True, text=True, check=True,
                                   cwd=tmp_path).stdout.strip().splitlines()[-1]
    assert out["seeded"] == out["unseeded"]
    answers, rest = out["seeded"].split("] ")
    assert "True" in answers and "False" in answers   # a class kernel and module ones
    assert rest.split() == ["True", "6", "10"]        # the frozen frame was looked at


QUICK_EXIT = r"""
import atexit, sys
from pathlib import Path
mark = Path(sys.argv[1])
atexit.register(lambda: mark.write_text("atexit ran"))
sys.argv = ["rti-taichi", *sys.argv[2:]]
print("before the exit", end="")      # no newline: the flush must still write it
from rti_taichi.app.cli import console_main
console_main()
"""
TINY = ["run", "--quiet", "--no-render", "--set", "time.t_end=0.05",
        "--set", "resolution.nx=20"]


def test_the_quick_exit_keeps_the_cache_the_exit_code_the_output_and_atexit(tmp_path):
    """console_main ends the process with os._exit after ending Taichi's program, which
    is when Taichi writes the offline cache: a first run into an empty cache writes every
    kernel it compiled (a second run finds them all: it adds no file); the exit code,
    the unterminated line on stdout and the atexit functions survive the quick exit."""
    cache = tmp_path / "cache"
    env = dict(os.environ, TI_OFFLINE_CACHE_FILE_PATH=str(cache))

    def run(name, *args):
        mark = tmp_path / f"{name}.atexit"
        out = subprocess.run([sys.executable, "-c", QUICK_EXIT, str(mark), *args],
                             env=env, cwd=tmp_path, capture_output=True, text=True)
        return out, mark.exists()

    first, ran = run("a", *TINY, "-o", str(tmp_path / "a"))
    assert first.returncode == 0, first.stderr
    assert ran and first.stdout.startswith("before the exit")
    assert (tmp_path / "a" / "diagnostics.csv").exists()
    kernels = {p.name: p.stat().st_mtime_ns for p in cache.rglob("*.tic")}
    assert len(kernels) >= 20          # the step's kernels, compiled into an empty cache
    assert list(cache.rglob("ticache.tcb"))                    # and the cache's index
    second, _ = run("b", *TINY, "-o", str(tmp_path / "b"))
    assert second.returncode == 0, second.stderr
    # every kernel found in the cache: none added, none compiled and written again
    assert {p.name: p.stat().st_mtime_ns for p in cache.rglob("*.tic")} == kernels
    bad, ran = run("c", *TINY, "-o", str(tmp_path / "c"), "--set", "solver.cfl=-1")
    assert bad.returncode == 2 and "solver.cfl" in bad.stderr and ran


def test_with_another_thread_alive_the_usual_exit_waits_for_it(monkeypatch):
    """A thread still running is left to the interpreter's usual exit (which waits for
    it), not cut short by os._exit."""
    import threading

    from rti_taichi.app import cli

    import atexit

    from rti_taichi.sph import runtime as rt

    def wrong(*_a):
        pytest.fail("the quick exit was taken with a thread alive")

    monkeypatch.setattr(cli, "main", lambda: 3)
    for owner, name in ((os, "_exit"), (atexit, "_run_exitfuncs"), (rt, "shutdown_taichi")):
        monkeypatch.setattr(owner, name, wrong)
    stop = threading.Event()
    worker = threading.Thread(target=stop.wait)
    worker.start()
    try:
        with pytest.raises(SystemExit) as exc:
            cli.console_main()
        assert exc.value.code == 3
    finally:
        stop.set()
        worker.join()
