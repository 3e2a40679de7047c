"""The NumPy twins of rti_taichi.sph.twins equal their Taichi functions.

Each twin is evaluated on the same inputs as the Taichi function (through a small kernel,
or the solver's own operator kernels on a jittered particle set with walls, corners and
periodic sides) and must agree to 1e-14 of the largest value (measured: <= 2e-15; the
remaining differences are the summation order of the neighbour sums and NumPy's pow()
against Taichi's repeated multiplication in W).
"""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import taichi as ti

from rti_taichi.sph import boundary, kernel, operators, twins
from rti_taichi.sph.runtime import init_taichi
from tests.helpers import all_positions, jitter, make_sim, set_scalar

RTOL = 1e-14   # of the largest |value| of the compared field


def _close(ours, ref, rtol=RTOL):
    ours, ref = np.asarray(ours), np.asarray(ref)
    assert ours.shape == ref.shape
    scale = np.abs(ref).max()
    err = np.abs(ours - ref).max()
    assert err <= rtol * scale, f"max difference {err:.3e} = {err / scale:.2e} of max"


@ti.kernel
def _kernel_values(r: ti.types.ndarray(), h: ti.f64, w: ti.types.ndarray(),
                   f: ti.types.ndarray(), a: ti.types.ndarray(), dim: ti.template()):
    for i in range(r.shape[0]):
        w[i] = kernel.kernel_w(r[i], h, dim)
        f[i] = kernel.kernel_f(r[i], h, dim)
        a[i] = kernel._alpha(h, dim)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("h", [0.01, 0.37, 1.0, 2.5])
def test_kernel_twins_equal_taichi(h, dim):
    """w_numpy = kernel_w, f_numpy = kernel_f (coincident pairs below R_COINCIDENT h
    included), dwdr_numpy = r kernel_f and alpha, on 0 <= r <= 3.3 h, in 2-D and 3-D."""
    init_taichi()
    eps = twins.R_COINCIDENT * h
    r = np.concatenate([[0.0, 0.1 * eps, eps, 2.0 * eps], np.linspace(0, 3.3 * h, 20001)[1:]])
    w, f, a = np.zeros_like(r), np.zeros_like(r), np.zeros_like(r)
    _kernel_values(r, h, w, f, a, dim)
    _close(twins.w_numpy(r, h, dim), w)
    _close(twins.f_numpy(r, h, dim), f)
    _close(twins.dwdr_numpy(r, h, dim), f * r)
    assert abs(twins.alpha(h, dim) - a[0]) <= RTOL * a[0]
    pos = w > 0                                            # elementwise where W > 0
    assert np.max(np.abs(twins.w_numpy(r, h, dim)[pos] / w[pos] - 1.0)) < RTOL
    assert np.all(w[r >= twins.SUPPORT * h] == 0.0)
    # the coincident-pair limit: F -> -120 alpha / h^2, in both
    limit = -120.0 * twins.alpha(h, dim) / h ** 2
    assert np.allclose(f[:3], limit, rtol=RTOL, atol=0)
    assert np.allclose(twins.f_numpy(r[:3], h, dim), limit, rtol=RTOL, atol=0)


@pytest.mark.parametrize("periodic", [False, True])
def test_operator_twins_equal_taichi(periodic):
    """number_density_numpy, correction_numpy, corrective_gradient_numpy and
    velocity_gradient_noslip reproduce operators.number_density, correction_tensor,
    gradient_field and vorticity_field (no-slip ghosts), walls and corners included."""
    sim = make_sim("resolution.nx=24", *(["case.sides=periodic"] if periodic else []))
    jitter(sim, 0.2)
    st, n = sim.st, sim.st.n_fluid
    x = st.fluid("x")
    nb = twins.host_neighbours(x[:, 0], x[:, 1], sim.width, sim.height, sim.h, periodic)
    # the same images as the solver's ghosts, and the same pairs
    assert len(nb.src) - n == st.n_ghost[None]
    assert len(nb.i) == int(st.n_nbr.to_numpy().sum())
    ghosts = all_positions(sim)[n:]
    ours = np.stack([nb.px[n:], nb.py[n:]], axis=1)
    assert np.array_equal(ours[np.lexsort(ours.T)], ghosts[np.lexsort(ghosts.T)])

    psi = twins.number_density_numpy(nb)
    _close(psi, st.fluid("psi"))
    corr, lap_norm = twins.correction_numpy(nb, psi)
    _close(corr, st.corr.to_numpy())
    _close(lap_norm, st.lap_norm.to_numpy())
    assert not np.allclose(corr, np.eye(2))                # a real correction, not identity

    def field(px, py):
        return np.sin(3.0 * px) * np.cos(2.0 * py) + px * py

    pos = all_positions(sim)
    set_scalar(st.p, field(pos[:, 0], pos[:, 1]), st.cap)
    grad = ti.Vector.field(2, ti.f64, n)
    operators.gradient_field(st, st.p, grad, sim.h)
    _close(twins.corrective_gradient_numpy(nb, psi, corr, field(nb.px, nb.py)),
           grad.to_numpy())

    v = np.random.default_rng(2).standard_normal((n, 2))
    buf = np.zeros((st.cap, 2))
    buf[:n] = v
    st.v.from_numpy(buf)
    boundary.fill_ghost_velocity_noslip(st, st.v)
    omega = ti.field(ti.f64, n)
    operators.vorticity_field(st, omega, sim.h)
    g = twins.velocity_gradient_noslip(x[:, 0], x[:, 1], v[:, 0], v[:, 1], sim.width,
                                       sim.height, sim.h, periodic)
    _close(g[:, 1, 0] - g[:, 0, 1], omega.to_numpy())

    from rti_taichi.app.figures import vorticity_estimate   # the figures' host copy is it
    assert np.array_equal(vorticity_estimate(x[:, 0], x[:, 1], v[:, 0], v[:, 1], sim.width,
                                             sim.height, sim.h, periodic),
                          g[:, 1, 0] - g[:, 0, 1])


def test_the_kernel_constant_has_one_home():
    """The normalisations 7/(478 pi) and 1/(120 pi) are written once in the package
    (sph/twins.py); the Taichi kernel and the support radius come from there."""
    root = Path(twins.__file__).resolve().parents[1]
    for constant in ("478", "120.0 * math.pi"):
        homes = sorted(str(p.relative_to(root)) for p in root.rglob("*.py")
                       if constant in p.read_text(encoding="utf-8"))
        assert homes == ["sph/twins.py"], (constant, homes)
    assert kernel.SUPPORT is twins.SUPPORT
    from rti_taichi import config
    assert config.SUPPORT_OVER_H == twins.SUPPORT


def test_twins_import_without_taichi():
    code = ("import sys; import rti_taichi.sph.twins, rti_taichi.analysis.interface; "
            "assert 'taichi' not in sys.modules, 'taichi imported'")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
