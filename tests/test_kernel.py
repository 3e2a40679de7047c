"""Quintic spline of eq. (8): normalisation, shape, partition of unity."""
import numpy as np
import taichi as ti
from scipy.integrate import quad

from rti_taichi.sph.kernel import kernel_w
from rti_taichi.sph.twins import dwdr_numpy, w_numpy
from tests.helpers import make_sim


def test_integral_is_one():
    for h in (0.01, 0.3, 1.0):
        val, _ = quad(lambda r: 2 * np.pi * r * w_numpy(r, h), 0, 3 * h, limit=200,
                      points=[h, 2 * h])
        assert abs(val - 1.0) < 1e-12      # measured 2.2e-16 (quadrature rounding)


def test_positive_monotone_compact():
    h = 0.5
    r = np.linspace(0, 3 * h, 3001)
    w = w_numpy(r, h)
    assert np.all(w >= -1e-15)
    assert np.all(np.diff(w) <= 1e-15)
    assert w_numpy(3 * h, h) == 0.0 and w_numpy(3.5 * h, h) == 0.0
    # derivative matches a finite difference
    fd = (w_numpy(r[1:], h) - w_numpy(r[:-1], h)) / (r[1] - r[0])
    mid = 0.5 * (r[1:] + r[:-1])
    assert np.max(np.abs(fd - dwdr_numpy(mid, h))) < 1e-4 * np.abs(dwdr_numpy(mid, h)).max()


@ti.kernel
def _shepard(st: ti.template(), h: ti.f64, out: ti.types.ndarray()):
    for i in range(st.n_fluid):
        s = kernel_w(0.0, h, st.dim) / st.psi[i]
        for k in range(st.n_nbr[i]):
            j = st.nbr[i, k]
            s += kernel_w((st.x[i] - st.x[j]).norm(), h, st.dim) / st.psi[j]
        out[i] = s


def test_partition_of_unity_on_lattice():
    """sum_j W_ij / psi_j reproduces a constant (with mirror ghosts at the walls)."""
    for h_over_dx in (1.0, 1.3):
        sim = make_sim("resolution.nx=20", f"solver.h_over_dx={h_over_dx}")
        sim.refresh_geometry()
        out = np.zeros(sim.st.n_fluid)
        _shepard(sim.st, sim.h, out)
        # exact by construction (psi is the same sum, mirrors included): 1.3e-15 measured
        assert np.max(np.abs(out - 1.0)) < 1e-12
        # psi is 1/dx^2 (the lattice number density) to the lattice sum's error of the
        # kernel's integral: 6.3e-5 (h = dx) and 4.5e-5 (1.3 dx) measured, bound 1e-4
        psi = sim.st.fluid("psi")
        assert np.max(np.abs(psi * sim.d.dx ** 2 - 1.0)) < 1e-4


def test_the_support_radius_has_one_value():
    """config.py (no Taichi) sizes neighbour tables with the kernel's support radius."""
    from rti_taichi import config
    from rti_taichi.sph import kernel
    from rti_taichi.sph.particles import neighbour_capacity
    assert config.SUPPORT_OVER_H == kernel.SUPPORT
    assert neighbour_capacity is config.auto_neighbour_slots
    assert config.resource_estimate(config.default_config())["neighbour_slots"] == \
        neighbour_capacity(1.0)
