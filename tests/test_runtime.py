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
