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
    ours = runtime.MemoisedWrapper(width=30, expand_tabs=False, break_long_words=False)
    ref = textwrap.TextWrapper(width=30, expand_tabs=False, break_long_words=False)
    assert ours.wrap(text) == ref.wrap(text)
    assert ours.wrap(text) != runtime.MemoisedWrapper(width=30).wrap(text)   # tabs differ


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
            a[i] = not_defined_anywhere + 1.0  # noqa: F821

    with pytest.raises(ti.TaichiCompilationError) as err:
        broken(np.zeros(3))
    text = str(err.value)
    assert "a[i] = not_defined_anywhere + 1.0" in text
    assert "^^^^" in text and "test_runtime.py" in text


CHECK = """
import time
import taichi._version_check as vc
calls = []
vc.try_check_version = lambda: calls.append(1)
from rti_taichi.sph.runtime import init_taichi
init_taichi()
time.sleep(0.3)            # the check runs on a thread of its own
print(len(calls))
"""


@pytest.mark.parametrize("env_value, calls", [(None, "0"), ("OFF", "1")])
def test_taichis_version_check_runs_only_when_the_user_asks(env_value, calls):
    env = {k: v for k, v in os.environ.items() if k != runtime.VERSION_CHECK_ENV}
    if env_value is not None:
        env[runtime.VERSION_CHECK_ENV] = env_value
    out = subprocess.run([sys.executable, "-c", CHECK], env=env, capture_output=True,
                         text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == calls


def test_a_state_loads_and_exports_unchanged():
    runtime.init_taichi()
    rng = np.random.default_rng(7)
    n = 37
    st = ParticleState(n, (6, 7), 1.3)
    x, v = rng.random((n, 2)), rng.standard_normal((n, 2))
    colour = (rng.random(n) > 0.5).astype(np.int8)          # cast to int32 on the way
    rho, mu, p = rng.random(n), rng.random(n), rng.standard_normal(n)
    st.x.fill(9.0)   # the ghost slots are zeroed by a load, as by from_numpy of a padding
    st.load(x, v, colour, rho, mu, p)
    xe, ve = st.fluid_xv()
    assert np.array_equal(xe, x) and np.array_equal(ve, v)
    assert np.array_equal(st.colour.to_numpy()[:n], colour)
    for name, a in (("rho", rho), ("mu", mu), ("p", p)):
        assert np.array_equal(getattr(st, name).to_numpy()[:n], a)
    assert not st.x.to_numpy()[n:].any() and not st.p.to_numpy()[n:].any()
    assert np.array_equal(st.src.to_numpy(), np.arange(st.cap))
    st.load(x, v, colour, rho, mu)                          # no pressure: zero
    assert not st.p.to_numpy().any()
    with pytest.raises(ValueError, match="shape"):
        st.load(x[:-1], v, colour, rho, mu, p)
    st.close()
